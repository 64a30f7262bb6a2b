"""Speech-driven face targets: coarticulated viseme curves on the ARKit speech channels.

Cohen-Massaro blending: each phone s has a target T_s and a dominance D_s(t); the value of a
control at time t is sum_s D_s(t) T_s / sum_s D_s(t). Dominance here is flat-topped: it is
a_s on the phone's core span [c0, c1] and falls off as half-Gaussians outside it
(Cohen-Massaro with exponent c = 2 and separate widths before and after). Jaw and lips have
separate dominances, which is how tongue-only phones leave the lips to their neighbours.

- Bilabials and labiodentals get a very high, flat lip dominance over their closure span, so
  the blend reaches their target (lips sealed, aperture 0) for the whole span.
- P and B close from 40-120 ms before their release (the release is found in the audio).
- Lip-heavy phones (UW OW OY W SH ZH CH JH) spread wider: they start early and end late.
- Open vowels (AA AE AH AO AW AY) hold their core too, more weakly, so short ones squeezed
  between closures still open the jaw.
- Jaw and lip intensity follow loudness (JALI): loud speech opens wider.
- Silence relaxes to the rest pose (lips closed, jaw barely open).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from engine.core.channels import ARKIT_SPEECH_CHANNELS
from engine.speech.phonemes import (
    BILABIALS, CONTROLS, DIPHTHONG_OFFGLIDE, LABIODENTALS, LIP_HEAVY, OPEN_VOWELS, SIBILANTS, SILENCE,
    TONGUE_ONLY, VOWELS, controls_to_channels, viseme_controls,
)

from .synthesis import Phone
from .voices import SpeakerStyle

_JAW = CONTROLS.index("jaw")
# Controls only closures use; they blend with the closures' weak outer dominance, so the lips
# unseal and relax as soon as a closure is over.
_CLOSING = [CONTROLS.index(n) for n in ("seal", "press", "roll_upper", "roll_lower", "puff")]
# Controls that shape the lips and scale with articulation and loudness; seal, press and roll
# are left alone because they must close whatever the style.
_SHAPE_CONTROLS = [CONTROLS.index(n) for n in (
    "funnel", "pucker", "smile", "stretch", "upper_up", "lower_down", "shrug_upper",
    "shrug_lower", "puff")]
_SMILE = CONTROLS.index("smile")
_ROUNDING = [CONTROLS.index("funnel"), CONTROLS.index("pucker")]
_REST_JAW = float(viseme_controls(SILENCE)[_JAW])

# Closures dominate their core so strongly that the blend reaches their target there, but the
# extra dominance fades within HOLD_EDGE_S of the core, so it does not seal the neighbours.
CLOSURE_HOLD_GAIN, HOLD_EDGE_S = 40.0, 0.012
MIN_CLOSURE_S = 0.045  # every closure covers at least one 30 fps frame centre
# Open vowels hold their core a little too, so short ones between closures still open.
OPEN_HOLD_GAIN, MIN_OPEN_CORE_S = 3.0, 0.035
PRE_CLOSURE_S = (0.04, 0.12)  # lips close this long before a plosive's release


@dataclass(frozen=True)
class Segment:
    target: np.ndarray  # (len(CONTROLS),)
    core: tuple[float, float]
    jaw_dominance: float
    lip_dominance: float
    width_before: float
    width_after: float
    hold_gain: float = 1.0  # dominance on the core is hold_gain times the outer dominance
    closing_dominance: float | None = None  # dominance on the _CLOSING controls; None = lip_dominance


def _core_around_middle(start: float, end: float, share: float) -> tuple[float, float]:
    middle, half = 0.5 * (start + end), 0.5 * share * (end - start)
    return middle - half, middle + half


def _widen(core: tuple[float, float], minimum: float) -> tuple[float, float]:
    c0, c1 = core
    if c1 - c0 >= minimum:
        return core
    middle = 0.5 * (c0 + c1)
    return middle - 0.5 * minimum, middle + 0.5 * minimum


def closure_span(phone: Phone, release: float | None) -> tuple[float, float]:
    """Time span during which the lips are sealed (bilabial) or tucked (labiodental)."""
    if phone.label in ("P", "B"):
        if release is None:
            release = phone.end - 0.2 * (phone.end - phone.start)
        earliest, latest = release - PRE_CLOSURE_S[1], release - PRE_CLOSURE_S[0]
        return min(max(phone.start, earliest), latest), release
    if phone.label == "M":
        return _widen((phone.start, phone.end), MIN_CLOSURE_S)
    duration = phone.end - phone.start
    return _widen((phone.start + 0.1 * duration, phone.end - 0.1 * duration), MIN_CLOSURE_S)


def segments_for(phones: list[Phone], releases: dict[int, float], articulation: float) -> list[Segment]:
    """Dominance segments of an utterance; low articulation widens coarticulation."""
    spread = 1.0 / np.sqrt(articulation)
    out: list[Segment] = []
    for i, p in enumerate(phones):
        duration = p.end - p.start
        target = viseme_controls(p.label)
        if p.label in BILABIALS or p.label in LABIODENTALS:
            # a weak outer closing dominance: lips part as soon as the closure is over
            out.append(Segment(target, closure_span(p, releases.get(i)), 0.6, 0.8,
                               0.035 * spread, 0.03 * spread, hold_gain=CLOSURE_HOLD_GAIN,
                               closing_dominance=0.3))
        elif p.label == SILENCE:
            first, last = i == 0, i == len(phones) - 1
            if duration > 0.2 or first or last:  # a real pause: the face settles to rest
                c0 = p.start - 1.0 if first else p.start + min(0.08, 0.4 * duration)
                c1 = p.end + 1.0 if last else p.end - min(0.08, 0.4 * duration)
                out.append(Segment(target, (c0, c1), 1.5, 1.5, 0.06, 0.06))
            else:
                out.append(Segment(target, _core_around_middle(p.start, p.end, 0.5), 0.4, 0.4, 0.04, 0.04))
        elif p.label in DIPHTHONG_OFFGLIDE:
            glide_at = p.start + 0.55 * duration
            out.append(Segment(target, _widen(_core_around_middle(p.start, glide_at, 0.6), MIN_OPEN_CORE_S),
                               1.6, 0.9, 0.05 * spread, 0.04 * spread,
                               hold_gain=OPEN_HOLD_GAIN if p.label in OPEN_VOWELS else 1.0))
            out.append(Segment(viseme_controls(DIPHTHONG_OFFGLIDE[p.label]),
                               _core_around_middle(glide_at, p.end, 0.5), 0.6, 0.7,
                               0.04 * spread, 0.05 * spread))
        elif p.label in LIP_HEAVY:
            out.append(Segment(target, _core_around_middle(p.start, p.end, 0.6), 0.8, 1.5,
                               0.11 * spread, 0.09 * spread))
        elif p.label in TONGUE_ONLY:
            out.append(Segment(target, _core_around_middle(p.start, p.end, 0.4), 0.5, 0.15,
                               0.04 * spread, 0.035 * spread))
        elif p.label in SIBILANTS:
            out.append(Segment(target, _core_around_middle(p.start, p.end, 0.5), 0.9, 0.5,
                               0.04 * spread, 0.035 * spread))
        elif p.label == "AX":
            out.append(Segment(target, _core_around_middle(p.start, p.end, 0.4), 0.5, 0.4,
                               0.04 * spread, 0.035 * spread))
        elif p.label in VOWELS:
            if p.label in OPEN_VOWELS:  # the jaw makes these vowels: even short ones open
                out.append(Segment(target, _widen(_core_around_middle(p.start, p.end, 0.5), MIN_OPEN_CORE_S),
                                   1.6, 0.8, 0.05 * spread, 0.045 * spread, hold_gain=OPEN_HOLD_GAIN))
            else:
                out.append(Segment(target, _core_around_middle(p.start, p.end, 0.5), 1.0, 0.8,
                                   0.05 * spread, 0.045 * spread))
        else:
            out.append(Segment(target, _core_around_middle(p.start, p.end, 0.4), 0.6, 0.5,
                               0.045 * spread, 0.04 * spread))
    return out


def _flat_top(times: np.ndarray, core: tuple[float, float], width_before: float,
              width_after: float) -> np.ndarray:
    c0, c1 = core
    before = np.exp(-0.5 * ((c0 - times) / width_before) ** 2)
    after = np.exp(-0.5 * ((times - c1) / width_after) ** 2)
    return np.where(times < c0, before, np.where(times > c1, after, 1.0))


def dominance(times: np.ndarray, segment: Segment, magnitude: float) -> np.ndarray:
    """Flat-topped Cohen-Massaro dominance: `magnitude` on the core, half-Gaussians outside,
    plus the hold gain on the core that fades within HOLD_EDGE_S."""
    shape = _flat_top(times, segment.core, segment.width_before, segment.width_after)
    if segment.hold_gain > 1.0:
        hold = _flat_top(times, segment.core, HOLD_EDGE_S, HOLD_EDGE_S)
        shape = shape + (segment.hold_gain - 1.0) * hold
    return magnitude * shape


def blend_controls(segments: list[Segment], times: np.ndarray) -> np.ndarray:
    """(T, len(CONTROLS)) dominance-weighted blend of the segment targets."""
    targets = np.stack([s.target for s in segments])  # (S, C)
    jaw_d = np.stack([dominance(times, s, s.jaw_dominance) for s in segments])  # (S, T)
    lip_d = np.stack([dominance(times, s, s.lip_dominance) for s in segments])
    closing_d = np.stack([dominance(times, s, s.lip_dominance if s.closing_dominance is None
                                    else s.closing_dominance) for s in segments])
    eps = 1e-6  # far from every segment (never happens inside an utterance) -> 0
    out = (lip_d.T @ targets) / (lip_d.sum(axis=0)[:, None] + eps)
    out[:, _JAW] = (jaw_d.T @ targets[:, _JAW]) / (jaw_d.sum(axis=0) + eps)
    out[:, _CLOSING] = (closing_d.T @ targets[:, _CLOSING]) / (closing_d.sum(axis=0)[:, None] + eps)
    return out.astype(np.float32)


def apply_intensity(controls: np.ndarray, loudness: np.ndarray, style: SpeakerStyle) -> np.ndarray:
    """JALI-style modulation: jaw (JA) and lip (LI) intensity follow loudness and the style."""
    loud = gaussian_filter1d(loudness.astype(np.float32), 1.0)
    out = controls.copy()
    jaw_intensity = (0.6 + 0.45 * loud) * style.openness
    out[:, _JAW] = _REST_JAW + (controls[:, _JAW] - _REST_JAW) * jaw_intensity
    lip_intensity = (0.75 + 0.3 * loud) * style.articulation
    out[:, _SHAPE_CONTROLS] = controls[:, _SHAPE_CONTROLS] * lip_intensity[:, None]
    rounding = np.clip(out[:, _ROUNDING].sum(axis=1), 0.0, 1.0)
    out[:, _SMILE] += style.smile_bias * (1.0 - rounding)
    return np.clip(out, 0.0, 1.0)


def apply_asymmetry(face: np.ndarray, asymmetry: float, channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    out = face.copy()
    for i, name in enumerate(channels):
        if name.endswith("_L"):
            out[:, i] *= 1.0 + asymmetry
        elif name.endswith("_R"):
            out[:, i] *= 1.0 - asymmetry
    return np.clip(out, 0.0, 1.0)


def speech_face(phones: list[Phone], n_frames: int, fps: float, loudness: np.ndarray,
                style: SpeakerStyle, releases: dict[int, float] | None = None,
                channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    """(n_frames, len(channels)) speech-driven face at times i / fps; brows and blinks are 0.

    `phones` must cover the utterance (SIL for pauses); `loudness` is relative loudness per
    frame (prosody.relative_loudness); `releases` maps a P/B phone's index to its release time.
    """
    times = np.arange(n_frames) / fps
    controls = blend_controls(segments_for(phones, releases or {}, style.articulation), times)
    controls = apply_intensity(controls, loudness, style)
    return apply_asymmetry(controls_to_channels(controls, channels), style.asymmetry, channels)
