"""Evaluation metrics of 3DiFACE and its peers (numpy only).

Conventions: motion arrays are frame-major, (T, ...). Frame t shows the pose at time t / fps.
Lip apertures (distance between the inner upper- and lower-lip midpoints, in mm) and template
subtraction are computed by the callers; the functions here only apply the formulas.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

BILABIALS = frozenset({"P", "B", "M"})
OPEN_VOWELS = frozenset({"AA", "AE", "AH", "AO", "AW", "AY"})


# --- lip sync ---------------------------------------------------------------------------------

def dtw_l1(gt, pred) -> float:
    """Dynamic time warping cost with L1 local cost and no window, divided by len(gt).

    c(i, j) = sum_d |gt[i, d] - pred[j, d]|
    D(0, 0) = c(0, 0);  D(i, j) = c(i, j) + min(D(i-1, j), D(i, j-1), D(i-1, j-1))
    result  = D(n-1, m-1) / n,  n = len(gt), m = len(pred).

    Series are (T,) or (T, dims). The table is filled one anti-diagonal at a time: the cells of
    a diagonal depend only on the two previous ones, so each diagonal is one exact numpy step
    (same additions and minima as the textbook loop) and memory stays O(n).
    """
    gt, pred = _as_series(gt, "gt"), _as_series(pred, "pred")
    if gt.shape[1] != pred.shape[1]:
        raise ValueError(f"gt and pred have different dimensions ({gt.shape[1]} and {pred.shape[1]})")
    n, m = len(gt), len(pred)
    # Index r + 1 holds row r of a diagonal; index 0 stands for row -1 and stays infinite.
    before_last = np.full(n + 1, np.inf)
    last = np.full(n + 1, np.inf)
    for diagonal in range(n + m - 1):
        lo, hi = max(0, diagonal - m + 1), min(diagonal, n - 1)
        cost = np.abs(gt[lo : hi + 1] - pred[diagonal - hi : diagonal - lo + 1][::-1]).sum(axis=1)
        current = np.full(n + 1, np.inf)
        if diagonal == 0:
            current[1] = cost[0]
        else:
            up, left, corner = last[lo : hi + 1], last[lo + 1 : hi + 2], before_last[lo : hi + 1]
            current[lo + 1 : hi + 2] = cost + np.minimum(np.minimum(up, left), corner)
        before_last, last = last, current
    return float(last[n] / n)


def lip_sync_dtw(gt_aperture_mm, pred_aperture_mm) -> float:
    """Lip-sync error of 3DiFACE/Imitator: dtw_l1 between the GT and predicted lip-aperture
    series (mm per frame), i.e. the warped mean absolute aperture difference in mm. Lower is better."""
    gt, pred = np.asarray(gt_aperture_mm, np.float64), np.asarray(pred_aperture_mm, np.float64)
    if gt.ndim != 1 or pred.ndim != 1:
        raise ValueError("lip apertures must be 1-D series (one value per frame)")
    return dtw_l1(gt, pred)


def lip_max_error(gt_verts, pred_verts, lip_idx, squared: bool = True) -> float:
    """Lip vertex error (LVE, FaceFormer/CodeTalker):

    LVE = mean_t max_{v in lip_idx} e(t, v),  e = ||gt[t, v] - pred[t, v]||^2 (squared=True, the
    common variant) or ||gt[t, v] - pred[t, v]|| (squared=False), in the input's units (squared).
    Vertices are (T, V, 3) or (T, 3V). For several sequences, concatenate their frames along T.
    """
    gt, pred = _as_vertices(gt_verts), _as_vertices(pred_verts)
    if gt.shape != pred.shape:
        raise ValueError(f"gt and pred vertices differ in shape ({gt.shape} and {pred.shape})")
    lip_idx = np.asarray(lip_idx, np.int64)
    per_frame = np.square(gt[:, lip_idx] - pred[:, lip_idx]).sum(axis=-1).max(axis=1)
    return float(np.mean(per_frame if squared else np.sqrt(per_frame)))


def lve_squared(gt_verts, pred_verts, lip_idx) -> float:
    """LVE with the squared per-vertex error (the variant FaceFormer and CodeTalker report)."""
    return lip_max_error(gt_verts, pred_verts, lip_idx, squared=True)


def lve_plain(gt_verts, pred_verts, lip_idx) -> float:
    """LVE with the plain (unsquared) per-vertex L2 error."""
    return lip_max_error(gt_verts, pred_verts, lip_idx, squared=False)


def fdd(gt_seqs, pred_seqs, upper_idx) -> float:
    """Upper-face dynamics deviation (FDD, CodeTalker):

    dyn(X) = mean_{v in upper_idx} std_t(||X[t, v]||^2),  X = displacements from the template
    FDD = mean over sequences s of (dyn(GT_s) - dyn(pred_s)).

    Sequences are (T_s, V, 3) or (T_s, 3V) displacement arrays (vertices minus the neutral
    template); GT and prediction of a sequence may differ in length. Signed: > 0 means the
    prediction moves the upper face less than the ground truth.
    """
    gt_seqs, pred_seqs = list(gt_seqs), list(pred_seqs)
    if len(gt_seqs) != len(pred_seqs) or not gt_seqs:
        raise ValueError("fdd needs the same positive number of GT and predicted sequences")
    upper_idx = np.asarray(upper_idx, np.int64)

    def dynamics(sequence):
        squared_norm = np.square(_as_vertices(sequence)[:, upper_idx]).sum(axis=-1)  # (T, V_upper)
        return squared_norm.std(axis=0).mean()

    return float(np.mean([dynamics(g) - dynamics(p) for g, p in zip(gt_seqs, pred_seqs)]))


def diversity(samples) -> float:
    """Sample diversity (Div^L on lip vertices or apertures, Div^H on head rotations):

    Div = mean over pairs i < j of mean_t ||s_i[t] - s_j[t]||_2

    `samples` is (K, T, ...) for K >= 2 samples of the same audio; everything after the time
    axis is flattened, so the per-frame distance is the L2 norm over all of a frame's values.
    """
    samples = np.asarray(samples, np.float64)
    if samples.ndim < 2 or samples.shape[0] < 2:
        raise ValueError("diversity needs samples shaped (K >= 2, T, ...)")
    flat = samples.reshape(samples.shape[0], samples.shape[1], -1)
    pair_means = [
        np.linalg.norm(flat[i + 1 :] - flat[i], axis=-1).mean(axis=1) for i in range(len(flat) - 1)
    ]
    return float(np.concatenate(pair_means).mean())


# --- head motion and audio beats --------------------------------------------------------------

def head_angular_speed(head_rot) -> np.ndarray:
    """Angular speed per frame (rad/frame) of axis-angle rotations (T, 3).

    speed[t] = angle(R_{t-1}^T R_{t+1}) / 2 (central difference), one-sided at the two ends;
    angle(M) = atan2(||vee(M - M^T)|| / 2, (trace(M) - 1) / 2). A single frame has speed 0.
    """
    rotations = axis_angle_to_matrix(head_rot)
    if len(rotations) < 2:
        return np.zeros(len(rotations))
    padded = np.concatenate([rotations[:1], rotations, rotations[-1:]])
    steps = np.full(len(rotations), 2.0)
    steps[0] = steps[-1] = 1.0
    return _relative_angle(padded[:-2], padded[2:]) / steps


def gaussian_smooth(values, sigma: float) -> np.ndarray:
    """1-D Gaussian smoothing, mirrored edges (scipy.ndimage.gaussian_filter1d's 'reflect'),
    kernel truncated at 4 sigma; sigma 0 returns the input."""
    values = np.asarray(values, np.float64)
    if sigma <= 0 or len(values) == 0:
        return values.copy()
    radius = int(4.0 * sigma + 0.5)
    offsets = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel /= kernel.sum()
    # Mirror indices with period 2n, so series shorter than the kernel are mirrored repeatedly.
    n = len(values)
    index = np.arange(-radius, n + radius) % (2 * n)
    index = np.where(index >= n, 2 * n - 1 - index, index)
    return np.convolve(values[index], kernel, mode="valid")


def motion_beats(head_rot, smooth_sigma: float = 5.0) -> np.ndarray:
    """Motion beats (Bailando): frames where the Gaussian-smoothed head angular speed has a strict
    local minimum (speed[t] < speed[t-1] and speed[t] < speed[t+1]); ends are never beats."""
    speed = gaussian_smooth(head_angular_speed(head_rot), smooth_sigma)
    interior = np.flatnonzero((speed[1:-1] < speed[:-2]) & (speed[1:-1] < speed[2:]))
    return interior + 1


def beat_alignment_score(motion_beat_frames, audio_beat_frames, sigma: float = 3.0) -> float:
    """BA = mean over audio beats a of exp(-min_m (m - a)^2 / (2 sigma^2)), frames.

    NaN when there are no audio beats (nothing to align to); 0 when there are no motion beats.
    """
    audio = np.asarray(audio_beat_frames, np.float64).reshape(-1)
    motion = np.asarray(motion_beat_frames, np.float64).reshape(-1)
    if audio.size == 0:
        return float("nan")
    if motion.size == 0:
        return 0.0
    nearest_squared = np.min(np.square(audio[:, None] - motion[None, :]), axis=1)
    return float(np.mean(np.exp(-nearest_squared / (2.0 * sigma**2))))


def beat_alignment(head_rot, audio_beat_frames, sigma: float = 3.0, smooth_sigma: float = 5.0) -> float:
    """Beat alignment of head motion to speech (Bailando style, as adapted for talking heads):
    beat_alignment_score(motion_beats(head_rot, smooth_sigma), audio beats, sigma), sigma = 3
    frames. Audio beats are frame indices, e.g. from `speech_onsets`."""
    return beat_alignment_score(motion_beats(head_rot, smooth_sigma), audio_beat_frames, sigma)


def speech_onsets(samples, sample_rate: float, fps: float = 30.0, min_rise_db: float = 3.0,
                  gate_db: float = 30.0, min_gap_s: float = 0.1) -> np.ndarray:
    """Onset frames of the speech envelope (the audio beats of beat alignment).

    level[t] = 10 log10(mean square of the samples in [t / fps, (t + 1) / fps))
    env = Gaussian smoothing (sigma 1 frame) of max(level, P95(level) - gate_db): levels more than
          `gate_db` below the speech level are clipped, so pauses and their noise are flat
    rise[t] = env[t] - env[t-1]
    Onsets are frames where rise has a local maximum of at least `min_rise_db` and no stronger
    onset lies within `min_gap_s`.
    """
    samples = np.asarray(samples, np.float64).reshape(-1)
    n_frames = max(1, math.floor(len(samples) * fps / sample_rate + 0.5))
    edges = np.minimum(np.round(np.arange(n_frames + 1) * sample_rate / fps).astype(np.int64), len(samples))
    energy = np.add.reduceat(np.square(samples), edges[:-1]) if len(samples) else np.zeros(n_frames)
    counts = np.diff(edges)
    energy = np.where(counts > 0, energy, 0.0) / np.maximum(counts, 1)
    level = 10.0 * np.log10(energy + 1e-12)
    envelope = gaussian_smooth(np.maximum(level, np.percentile(level, 95) - gate_db), 1.0)
    rise = np.diff(envelope, prepend=envelope[:1])
    peak = np.zeros(len(rise), bool)
    peak[1:-1] = (rise[1:-1] >= rise[:-2]) & (rise[1:-1] > rise[2:])
    if len(rise) >= 2:
        peak[-1] = rise[-1] > rise[-2]
    candidates = np.flatnonzero(peak & (rise >= min_rise_db))
    min_gap = min_gap_s * fps
    chosen: list[int] = []
    for frame in candidates[np.argsort(-rise[candidates], kind="stable")]:
        if all(abs(frame - other) >= min_gap for other in chosen):
            chosen.append(int(frame))
    return np.array(sorted(chosen), dtype=np.int64)


# --- editing ----------------------------------------------------------------------------------

def constraint_error(motion, values, mask) -> float:
    """Largest error at constrained entries: max over mask of |motion - values| (0 if none).

    motion and values are (T, F); mask is (T, F) per entry or (T,) per frame."""
    motion, values = np.asarray(motion, np.float64), np.asarray(values, np.float64)
    mask = np.asarray(mask, bool)
    if mask.ndim == 1 and motion.ndim == 2:
        mask = np.broadcast_to(mask[:, None], motion.shape)
    if not mask.any():
        return 0.0
    return float(np.max(np.abs(motion - values)[mask]))


class EdgeJump(NamedTuple):
    """Velocity across the edges of a regenerated range against the clip's typical velocity."""

    jump: float  # max over the range's inner edges of ||x[k] - x[k-1]||, k in {a, b}
    typical: float  # median over the clip of ||x[t+1] - x[t]||
    ratio: float  # jump / typical (0 when both are 0, inf when only typical is 0)


def edge_velocity_jump(x, a: int, b: int) -> EdgeJump:
    """How visible the seams of a regenerated range [a, b) are.

    jump    = max_{k in {a, b}, 0 < k < T} ||x[k] - x[k-1]||_2  (the frame-to-frame motion across
              the edge between known frame a-1 and generated frame a, and between generated frame
              b-1 and known frame b)
    typical = median_t ||x[t+1] - x[t]||_2 over the whole clip
    ratio   = jump / typical; a seam without a step has ratio about 1 or less.
    x is (T,) or (T, channels); edges at 0 or T are not seams and are skipped.
    """
    x = np.asarray(x, np.float64)
    x = x.reshape(len(x), -1)
    if not 0 <= a < b <= len(x):
        raise ValueError(f"range [{a}, {b}) is not inside [0, {len(x)}]")
    velocity = np.linalg.norm(np.diff(x, axis=0), axis=1)
    seams = [k for k in (a, b) if 0 < k < len(x)]
    jump = float(max((velocity[k - 1] for k in seams), default=0.0))
    typical = float(np.median(velocity)) if velocity.size else 0.0
    if typical > 0:
        ratio = jump / typical
    else:
        ratio = 0.0 if jump == 0 else math.inf
    return EdgeJump(jump, typical, ratio)


# --- lip-sync shares of the default model's quality table ---------------------------------------

def bilabial_closure_share(aperture, phones, bilabials=BILABIALS, threshold: float = 0.15,
                           fps: float = 30.0) -> float:
    """Share of bilabial phones (P, B, M) during which the lips close.

    A phone closes when min over its frames of aperture < threshold * P95(aperture), P95 being
    the clip's 95th-percentile aperture. Phones are (label, start_s, end_s); ARPAbet stress
    digits are ignored ("M0" is "M"); see `phone_frames` for which frames a phone covers.
    NaN when the clip has no such phone.
    """
    return _phone_share(aperture, phones, bilabials, fps, lambda values, limit: values.min() < limit, threshold)


def open_vowel_share(aperture, phones, vowels=OPEN_VOWELS, threshold: float = 0.40, fps: float = 30.0) -> float:
    """Share of open-vowel phones (AA AE AH AO AW AY) during which the mouth opens: max over the
    phone's frames of aperture > threshold * P95(aperture). Otherwise as bilabial_closure_share."""
    return _phone_share(aperture, phones, vowels, fps, lambda values, limit: values.max() > limit, threshold)


def phone_frames(start_s: float, end_s: float, fps: float, n_frames: int) -> np.ndarray:
    """Frames t of a clip of n_frames whose time t / fps lies in [start_s, end_s); a phone too
    short to contain such a time gets the frame nearest its middle. Empty if outside the clip."""
    first = math.ceil(start_s * fps - 1e-9)
    stop = math.ceil(end_s * fps - 1e-9)
    if stop <= first:
        first = math.floor((start_s + end_s) / 2 * fps + 0.5)
        stop = first + 1
    return np.arange(max(first, 0), min(stop, n_frames))


def _phone_share(aperture, phones, labels, fps, hits, threshold) -> float:
    outcomes = [hit for _label, hit in _phone_outcomes(aperture, phones, labels, fps, hits, threshold)]
    return float(np.mean(outcomes)) if outcomes else float("nan")


def _phone_outcomes(aperture, phones, labels, fps, hits, threshold, reference=None) -> list[tuple[str, bool]]:
    aperture = np.asarray(aperture, np.float64).reshape(-1)
    limit = threshold * np.percentile(aperture if reference is None else np.asarray(reference, np.float64), 95)
    wanted = {label.upper() for label in labels}
    outcomes = []
    for label, start_s, end_s in phones:
        base = str(label).upper().rstrip("012")
        if base not in wanted:
            continue
        frames = phone_frames(start_s, end_s, fps, len(aperture))
        if frames.size:
            outcomes.append((base, bool(hits(aperture[frames], limit))))
    return outcomes


def bilabial_closures(aperture, phones, bilabials=BILABIALS, threshold: float = 0.15,
                      fps: float = 30.0, reference=None) -> list[tuple[str, bool]]:
    """(label, closed) for every bilabial phone, closed as in bilabial_closure_share; with a
    `reference` aperture, its P95 sets the limit instead (another take of the clip, so that a
    take that moves its jaw less is held to the same gap)."""
    return _phone_outcomes(aperture, phones, bilabials, fps, lambda values, limit: values.min() < limit, threshold,
                           reference)


def vowel_openings(aperture, phones, vowels=OPEN_VOWELS, threshold: float = 0.40,
                   fps: float = 30.0, reference=None) -> list[tuple[str, bool]]:
    """(label, opened) for every open-vowel phone, opened as in open_vowel_share (`reference`: as
    in bilabial_closures)."""
    return _phone_outcomes(aperture, phones, vowels, fps, lambda values, limit: values.max() > limit, threshold,
                           reference)


def false_closure_frames(aperture, phones, threshold: float = 0.15, fps: float = 30.0,
                         excluded=BILABIALS | {"SIL"}) -> tuple[int, int]:
    """(shut frames, frames) inside phones that are neither bilabial nor silence.

    A frame is shut when aperture < threshold * P95(aperture), the closure test of
    bilabial_closure_share; a frame is counted once even where two phones' frames meet. The
    false-closure rate is shut / frames: closing at the wrong time, which closing more could hide.
    """
    aperture = np.asarray(aperture, np.float64).reshape(-1)
    limit = threshold * np.percentile(aperture, 95)
    inside = np.zeros(len(aperture), bool)
    for label, start_s, end_s in phones:
        if str(label).upper().rstrip("012") not in excluded:
            inside[phone_frames(start_s, end_s, fps, len(aperture))] = True
    return int(np.sum(inside & (aperture < limit))), int(np.sum(inside))


def bootstrap_ratio(numerators, denominators, n_resamples: int = 2000, level: float = 0.95,
                    seed: int = 0) -> tuple[float, float, float]:
    """sum(numerators) / sum(denominators) with a percentile bootstrap interval over units.

    Each unit (a clip) contributes one numerator (events hit) and one denominator (events); units
    are resampled with replacement, so clips with many events weigh as in the pooled figure and
    the interval reflects how much the figure depends on which clips were drawn. Resamples with
    no events are left out. NaNs when there are no events at all.
    """
    num, den = np.asarray(numerators, np.float64), np.asarray(denominators, np.float64)
    if num.shape != den.shape or num.ndim != 1:
        raise ValueError("numerators and denominators must be 1-D and of one length")
    if den.sum() <= 0:
        return float("nan"), float("nan"), float("nan")
    draws = np.random.default_rng(seed).integers(0, len(num), size=(n_resamples, len(num)))
    totals = den[draws].sum(axis=1)
    ratios = num[draws].sum(axis=1)[totals > 0] / totals[totals > 0]
    tail = 100 * (1 - level) / 2
    return float(num.sum() / den.sum()), float(np.percentile(ratios, tail)), float(np.percentile(ratios, 100 - tail))


def bootstrap_paired_change(numerators_a, denominators_a, numerators_b, denominators_b, n_resamples: int = 2000,
                            level: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """Pooled ratio of B minus pooled ratio of A on the same units (clips), with a percentile
    bootstrap interval that resamples the units once for both: the change a lever makes, without
    the spread between clips that both conditions share."""
    a_num, a_den, b_num, b_den = (np.asarray(x, np.float64) for x in
                                  (numerators_a, denominators_a, numerators_b, denominators_b))
    if not (a_num.shape == a_den.shape == b_num.shape == b_den.shape) or a_num.ndim != 1:
        raise ValueError("all four series must be 1-D and of one length")
    if a_den.sum() <= 0 or b_den.sum() <= 0:
        return float("nan"), float("nan"), float("nan")
    draws = np.random.default_rng(seed).integers(0, len(a_num), size=(n_resamples, len(a_num)))
    a_tot, b_tot = a_den[draws].sum(axis=1), b_den[draws].sum(axis=1)
    ok = (a_tot > 0) & (b_tot > 0)
    changes = b_num[draws].sum(axis=1)[ok] / b_tot[ok] - a_num[draws].sum(axis=1)[ok] / a_tot[ok]
    tail = 100 * (1 - level) / 2
    return (float(b_num.sum() / b_den.sum() - a_num.sum() / a_den.sum()),
            float(np.percentile(changes, tail)), float(np.percentile(changes, 100 - tail)))


# --- shared helpers ---------------------------------------------------------------------------

def axis_angle_to_matrix(rotvec) -> np.ndarray:
    """(T, 3) axis-angle vectors -> (T, 3, 3) rotation matrices (Rodrigues, stable near 0)."""
    rotvec = np.asarray(rotvec, np.float64).reshape(-1, 3)
    angle = np.linalg.norm(rotvec, axis=1)
    sin_term = np.sinc(angle / np.pi)  # sin(angle) / angle
    cos_term = 0.5 * np.sinc(angle / (2.0 * np.pi)) ** 2  # (1 - cos(angle)) / angle^2
    cross = np.zeros((len(rotvec), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -rotvec[:, 2], rotvec[:, 1], -rotvec[:, 0]
    cross -= cross.transpose(0, 2, 1)
    return np.eye(3) + sin_term[:, None, None] * cross + cos_term[:, None, None] * (cross @ cross)


def _relative_angle(first, second) -> np.ndarray:
    relative = first.transpose(0, 2, 1) @ second
    skew = relative - relative.transpose(0, 2, 1)
    sine = 0.5 * np.linalg.norm(np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1), axis=1)
    cosine = 0.5 * (np.trace(relative, axis1=1, axis2=2) - 1.0)
    return np.arctan2(sine, cosine)


def _as_series(values, name: str) -> np.ndarray:
    values = np.asarray(values, np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or len(values) == 0:
        raise ValueError(f"{name} must be a non-empty (T,) or (T, dims) series")
    return values


def _as_vertices(values) -> np.ndarray:
    values = np.asarray(values, np.float64)
    return values.reshape(values.shape[0], -1, 3)
