"""Retargeting the model's ARKit channels to a viseme-only character (no ARKit keys).

Each viseme of a set (engine.rigs.conventions: Oculus / Ready Player Me, VRM, Rhubarb) gets an
ARKit-space definition: the mean of the viseme targets (engine.speech.phonemes.viseme_target) of the
phones it shows, e.g. PP = mean(P, B, M): jawOpen 0.06, mouthClose 0.06, mouthPress 0.37;
aa = AA: jawOpen 0.62, mouthLowerDown 0.3. `viseme_definitions(set)` returns them.

Per frame, the weights w >= 0 (at most 1 each) of the speaking visemes are fitted so that their
definitions reproduce the model's lip shape:
    minimise  sum_c weight_c (sum_v w_v D[c, v] - y[c])^2 + APERTURE_WEIGHT (sum_v w_v a_v - a)^2
              + sum_v ridge_v w_v^2
over the mouth channels c (FIT_CHANNELS), with a = the lip-aperture proxy of the frame
(engine.speech.phonemes.lip_aperture_proxy, mm) and a_v that of each viseme: the aperture term keeps
open visemes out of closed frames. The ridge is small (RIDGE), larger for the visemes of
consonants that leave the lips free (DD kk nn TH, Rhubarb B and H): at full weight those can
mimic a half-open vowel, which should show as aa at part weight. The fit is one box-constrained least-squares problem per
frame, solved exactly for all frames at once (`box_least_squares`: an active-set method whose
linear solves are shared by the frames with the same active sets).

Closures still close. A closure is where the frame's aperture is near zero and the lips are
held shut: mouthPress (relative to PP's own), or mouthClose close to jawOpen with the jaw
dropped (ARKit's mouthClose closes the lips against an open jaw). Its strength k in [0, 1]
raises the closed viseme (PP, Rhubarb A) to at least k and scales every other speaking viseme
by (1 - k); a set with no closed viseme (VRM) just scales them down, back to its closed neutral.
The rest viseme (sil, neutral, X) takes what the others leave: max(0, 1 - their sum).
"""
from __future__ import annotations

import numpy as np

from ..core.channels import ARKIT_SPEECH_CHANNELS
from ..speech.phonemes import lip_aperture_proxy, viseme_target
from .conventions import OCULUS, VisemeSet

FIT_CHANNELS: tuple[str, ...] = tuple(c for c in ARKIT_SPEECH_CHANNELS if not c.startswith(("brow", "eye")))
_CHANNEL_WEIGHT = {"mouthClose": 4.0, "mouthPress_L": 3.0, "mouthPress_R": 3.0, "mouthRollLower": 2.0,
                   "mouthRollUpper": 2.0, "jawOpen": 2.0, "mouthPucker": 2.0, "mouthFunnel": 2.0}
APERTURE_WEIGHT = 4.0  # per (APERTURE_SCALE_MM)^2
APERTURE_SCALE_MM = 4.0
RIDGE = 1e-3
# Visemes of consonants that leave the lips free (T D K G N L TH ...) look like a slightly open
# neutral mouth; at full weight they can mimic a half-open vowel, so each unit of them costs more.
LIPS_FREE_PHONES = frozenset({"T", "D", "K", "G", "N", "NG", "L", "TH", "DH", "HH"})
LIPS_FREE_RIDGE = 0.05
ACTIVE_SET_ITERATIONS = 30
FALLBACK_ITERATIONS = 500
CLOSED_VISEMES = {"oculus": "PP", "rhubarb": "A"}


def viseme_definitions(viseme_set: VisemeSet, channels=FIT_CHANNELS) -> dict[str, np.ndarray]:
    """viseme -> its ARKit-space pose on `channels` (the mean of its phones' targets)."""
    return {v: np.mean([viseme_target(p, channels) for p in viseme_set.phones[v]], axis=0).astype(np.float32)
            for v in viseme_set.visemes}


def _speaking(viseme_set: VisemeSet) -> list[str]:
    return [v for v in viseme_set.visemes if v != viseme_set.rest]


def viseme_ridge(viseme_set: VisemeSet) -> np.ndarray:
    """Per speaking viseme: LIPS_FREE_RIDGE when at least half its phones leave the lips free."""
    phones = viseme_set.phones
    return np.array([RIDGE + (LIPS_FREE_RIDGE if 2 * sum(p in LIPS_FREE_PHONES for p in phones[v]) >= len(phones[v])
                              else 0.0) for v in _speaking(viseme_set)])


def _design(viseme_set: VisemeSet) -> tuple[np.ndarray, np.ndarray, list[str]]:
    speaking = _speaking(viseme_set)
    definitions = viseme_definitions(viseme_set)
    d = np.stack([definitions[v] for v in speaking], axis=1).astype(np.float64)  # (C, V)
    apertures = lip_aperture_proxy(d.T, FIT_CHANNELS).astype(np.float64)  # (V,)
    scale = np.sqrt([_CHANNEL_WEIGHT.get(c, 1.0) for c in FIT_CHANNELS])
    design = np.vstack([d * scale[:, None], np.sqrt(APERTURE_WEIGHT) * apertures[None] / APERTURE_SCALE_MM])
    return design, scale, speaking


def _features(face: np.ndarray, channels, scale: np.ndarray) -> np.ndarray:
    index = {c: i for i, c in enumerate(channels)}
    y = np.zeros((face.shape[0], len(FIT_CHANNELS)), np.float64)
    for k, c in enumerate(FIT_CHANNELS):
        if c in index:
            y[:, k] = face[:, index[c]]
    aperture = lip_aperture_proxy(y, FIT_CHANNELS).astype(np.float64)
    return np.hstack([y * scale, np.sqrt(APERTURE_WEIGHT) * aperture[:, None] / APERTURE_SCALE_MM]), y, aperture


def box_least_squares(design: np.ndarray, targets: np.ndarray, ridge=RIDGE,
                      iterations: int = ACTIVE_SET_ITERATIONS) -> np.ndarray:
    """argmin_w |design w - f|^2 + sum_v ridge_v w_v^2 with 0 <= w <= 1, for every row f of
    `targets` (ridge: one number, or one per column of `design`).

    design (M, V), targets (T, M) -> (T, V). A primal-dual active-set method (each weight at
    0, at 1 or free; the free ones solve their linear system exactly), vectorised over frames
    with one batched solve per round. A frame is done when its sets stop changing; frames still
    changing after `iterations` rounds (rare) are finished by projected gradient steps (FISTA).
    """
    gram = design.T @ design + np.diag(np.broadcast_to(np.asarray(ridge, np.float64), design.shape[1]))
    rhs = targets @ design  # (T, V): the problem is min 1/2 w G w - rhs w
    n = rhs.shape[1]
    scale = 1.0 / np.diag(gram)
    w = np.clip(rhs @ np.linalg.inv(gram), 0.0, 1.0)
    lower = np.zeros(w.shape, bool)
    upper = np.zeros(w.shape, bool)
    todo = np.arange(len(w))
    eye = np.eye(n, dtype=bool)
    for _ in range(iterations):
        trial = w[todo] - scale * (w[todo] @ gram - rhs[todo])
        new_lower, new_upper = trial < 0.0, trial > 1.0
        changed = (new_lower != lower[todo]).any(axis=1) | (new_upper != upper[todo]).any(axis=1)
        todo = todo[changed]
        if todo.size == 0:
            break
        lower[todo], upper[todo] = new_lower[changed], new_upper[changed]
        free = ~(lower[todo] | upper[todo])
        fixed = upper[todo].astype(np.float64)
        pair = free[:, :, None] & free[:, None, :]
        matrices = np.where(pair, gram[None], eye[None].astype(np.float64))
        right = np.where(free, rhs[todo] - fixed @ gram, fixed)
        w[todo] = np.linalg.solve(matrices, right[:, :, None])[:, :, 0]
    else:
        w[todo] = _projected_gradient(gram, rhs[todo], np.clip(w[todo], 0.0, 1.0), FALLBACK_ITERATIONS)
    return np.clip(w, 0.0, 1.0)


def _projected_gradient(gram: np.ndarray, rhs: np.ndarray, w: np.ndarray, iterations: int) -> np.ndarray:
    """FISTA for min 1/2 w G w - rhs w on the box [0, 1]."""
    step = 1.0 / np.linalg.eigvalsh(gram).max()
    z, t = w.copy(), 1.0
    for _ in range(iterations):
        w_next = np.clip(z - step * (z @ gram - rhs), 0.0, 1.0)
        t_next = (1.0 + np.sqrt(1.0 + 4.0 * t * t)) / 2.0
        z = w_next + ((t - 1.0) / t_next) * (w_next - w)
        w, t = w_next, t_next
    return w


def closure_strength(y: np.ndarray, aperture: np.ndarray, press_of_closure: float) -> np.ndarray:
    """(T,) in [0, 1]: how firmly each frame holds the lips shut (module docstring)."""
    col = {c: i for i, c in enumerate(FIT_CHANNELS)}
    jaw, close = y[:, col["jawOpen"]], y[:, col["mouthClose"]]
    press = (y[:, col["mouthPress_L"]] + y[:, col["mouthPress_R"]]) / 2
    sealed = np.clip((close / np.maximum(jaw, 1e-3) - 0.5) / 0.4, 0, 1) * np.clip((jaw - 0.03) / 0.04, 0, 1)
    pressed = np.clip(press / (0.5 * press_of_closure), 0, 1)
    shut = 1.0 - np.clip((aperture - 0.5) / 1.5, 0, 1)
    # A lower lip rolled under the teeth without pressing is a labiodental (F, V), not a closure.
    labiodental = np.clip((y[:, col["mouthRollLower"]] - press) / 0.3, 0, 1)
    return np.maximum(sealed, pressed) * shut * (1.0 - labiodental)


def retarget_to_visemes(face: np.ndarray, channels, viseme_set: VisemeSet) -> dict[str, np.ndarray]:
    """(T, C) model channel values -> viseme -> (T,) weights in [0, 1] (module docstring)."""
    face = np.asarray(face, np.float64).reshape(len(face), -1)
    design, scale, speaking = _design(viseme_set)
    features, y, aperture = _features(face, channels, scale)
    w = box_least_squares(design, features, viseme_ridge(viseme_set))
    closed = CLOSED_VISEMES.get(viseme_set.name)
    press_set = viseme_set if closed is not None else OCULUS
    press = viseme_definitions(press_set)[closed or "PP"][FIT_CHANNELS.index("mouthPress_L")]
    k = closure_strength(y, aperture, float(press))
    fitted_closed = w[:, speaking.index(closed)].copy() if closed is not None else None
    w *= (1.0 - k)[:, None]
    if closed is not None:
        w[:, speaking.index(closed)] = np.maximum(fitted_closed, k)
    out = {v: np.clip(w[:, i], 0.0, 1.0).astype(np.float32) for i, v in enumerate(speaking)}
    out[viseme_set.rest] = np.clip(1.0 - w.sum(axis=1), 0.0, 1.0).astype(np.float32)
    return {v: out[v] for v in viseme_set.visemes}


def visemes_to_arkit(weights: dict[str, np.ndarray], viseme_set: VisemeSet, channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    """Viseme weights -> the ARKit pose their definitions add up to, (T, len(channels)).

    What a viseme-rigged head whose keys were sculpted from these definitions shows: used to
    measure the retarget on the demo head (and by tests)."""
    definitions = viseme_definitions(viseme_set, channels)
    n = len(next(iter(weights.values())))
    out = np.zeros((n, len(channels)), np.float64)
    for v, w in weights.items():
        if v != viseme_set.rest:
            out += np.asarray(w, np.float64)[:, None] * definitions[v][None]
    return out.astype(np.float32)

