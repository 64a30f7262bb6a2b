"""Motion that speech does not dictate: blinks, brow raises on accents, and the head.

Head rotation is the neck's axis-angle vector in radians: [0] pitch (nod, positive = chin
down), [1] yaw (turn), [2] roll (tilt). Angles stay within a few degrees, so the three
components behave like independent Euler angles.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from engine.core.channels import ARKIT_SPEECH_CHANNELS

from .voices import SpeakerStyle

BLINK_CLOSE_S, BLINK_HOLD_S, BLINK_OPEN_S = 0.07, 0.03, 0.12
MAX_ANGLE_DEG = 8.0


def blink_times(duration: float, mean_interval: float, rng: np.random.Generator) -> list[float]:
    """Blink onsets every 2-6 s (scaled by the speaker's mean interval); some come doubled."""
    times, t = [], rng.uniform(0.2, min(3.0, mean_interval))
    while t < duration:
        times.append(t)
        if rng.random() < 0.1:
            times.append(t + 0.35)
        t += float(np.clip(rng.gamma(4.0, mean_interval / 4.0), 2.0, 6.0))
    return times


def blink_curve(times: np.ndarray, onsets: list[float], rng: np.random.Generator) -> np.ndarray:
    """Eyelid closure in [0, 1]: ~150 ms to close and hold, a little longer to open."""
    curve = np.zeros_like(times)
    for onset in onsets:
        depth = rng.uniform(0.85, 1.0)
        t = times - onset
        closing = np.clip(t / BLINK_CLOSE_S, 0, 1)
        opening = np.clip((t - BLINK_CLOSE_S - BLINK_HOLD_S) / BLINK_OPEN_S, 0, 1)
        shape = np.where(t < 0, 0.0, np.sin(0.5 * np.pi * closing) ** 2 * (1 - opening**2))
        curve = np.maximum(curve, depth * shape)
    return curve


def _bump(times: np.ndarray, peak_time: float, rise: float, decay: float) -> np.ndarray:
    """1 at peak_time, a raised-cosine rise before it and an exponential decay after it."""
    t = times - peak_time
    rising = np.where((t < 0) & (t > -rise), 0.5 * (1 + np.cos(np.pi * t / rise)), 0.0)
    return np.where(t >= 0, np.exp(-t / decay), rising)


def face_extras(n_frames: int, fps: float, accent_frames: np.ndarray, accent_strength: np.ndarray,
                is_question: bool, style: SpeakerStyle, rng: np.random.Generator,
                channels=ARKIT_SPEECH_CHANNELS) -> np.ndarray:
    """(n_frames, len(channels)) with blinks and brows filled in, every other channel 0."""
    times = np.arange(n_frames) / fps
    out = np.zeros((n_frames, len(channels)), np.float32)
    index = {n: i for i, n in enumerate(channels)}
    blink = blink_curve(times, blink_times(n_frames / fps, style.blink_interval_s, rng), rng)
    for side, scale in (("eyeBlink_L", 1.0), ("eyeBlink_R", rng.uniform(0.95, 1.0))):
        if side in index:
            out[:, index[side]] = blink * scale
    raise_, frown = np.zeros(n_frames), np.zeros(n_frames)
    for k, (frame, strength) in enumerate(zip(accent_frames, accent_strength)):
        peak = frame / fps
        final = k == len(accent_frames) - 1
        if is_question and final:
            raise_ += 1.3 * _bump(times, peak, 0.2, 0.6)
        elif rng.random() < 0.65:
            raise_ += strength * rng.uniform(0.6, 1.0) * _bump(times, peak, 0.15, 0.4)
        elif rng.random() < 0.5:
            frown += strength * rng.uniform(0.5, 1.0) * _bump(times, peak, 0.15, 0.45)
    if "browInnerUp" in index:
        out[:, index["browInnerUp"]] = np.clip(0.45 * style.brow_activity * raise_, 0, 1)
    for side in ("browDown_L", "browDown_R"):
        if side in index:
            out[:, index[side]] = np.clip(0.25 * style.brow_activity * frown, 0, 1)
    return out


def _drift(times: np.ndarray, amplitude_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Slow wandering: three sinusoids of 0.05-0.3 Hz with random phases."""
    freqs = rng.uniform(0.05, 0.3, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    weights = rng.dirichlet(np.ones(3))
    return amplitude_deg * (weights[:, None] * np.sin(2 * np.pi * freqs[:, None] * times + phases[:, None])).sum(0)


def head_motion(n_frames: int, fps: float, accent_frames: np.ndarray, accent_strength: np.ndarray,
                pause_spans: list[tuple[float, float]], style: SpeakerStyle,
                rng: np.random.Generator) -> np.ndarray:
    """(n_frames, 3) neck rotation in radians: drift, nods and tilts on accents, turns at pauses."""
    times = np.arange(n_frames) / fps
    pitch = _drift(times, style.drift_deg, rng)
    yaw = _drift(times, 1.3 * style.drift_deg, rng)
    roll = style.tilt_bias_deg + _drift(times, 0.6 * style.drift_deg, rng)
    for frame, strength in zip(accent_frames, accent_strength):
        peak = frame / fps + rng.uniform(-0.03, 0.05)  # nods land on or just after the accent
        pitch += style.nod_deg * strength * rng.uniform(0.6, 1.2) * _bump(times, peak, 0.15, 0.3)
        if rng.random() < 0.4:
            roll += style.tilt_deg * strength * rng.choice([-1.0, 1.0]) * _bump(times, peak, 0.2, 0.5)
    for start, end in pause_spans:  # a new phrase often starts with the head turned a little
        if rng.random() < 0.5:
            step = rng.uniform(-1.5, 1.5) * style.drift_deg
            yaw += step * np.clip((times - start) / max(end - start, 1e-3), 0, 1)
    head = np.stack([pitch, yaw, roll], axis=1)
    head = gaussian_filter1d(np.clip(head, -MAX_ANGLE_DEG, MAX_ANGLE_DEG), 1.5, axis=0, mode="nearest")
    return np.deg2rad(head).astype(np.float32)
