"""Loudness, pitch and accents of an utterance on the 30 fps frame grid.

Frame i describes time i / fps. Loudness drives jaw and lip intensity (JALI); accents (peaks of
loudness and pitch on vowels) drive brow raises and head nods.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from engine.speech.phonemes import VOWELS

from .synthesis import Phone


def frame_count(n_samples: int, sr: int, fps: float) -> int:
    return max(1, int(round(n_samples / sr * fps)))


def _windows(audio: np.ndarray, sr: int, fps: float, n_frames: int, window_s: float) -> np.ndarray:
    """(n_frames, window) slices of audio centred on each frame time (zero padded)."""
    half = int(window_s * sr / 2)
    padded = np.pad(audio, (half, half + 1))
    centres = (np.arange(n_frames) / fps * sr).astype(int) + half
    return padded[centres[:, None] + np.arange(-half, half)[None, :]]


def loudness_db(audio: np.ndarray, sr: int, fps: float, n_frames: int) -> np.ndarray:
    """RMS level in dB over a 40 ms window at each frame time."""
    frames = _windows(audio, sr, fps, n_frames, 0.04)
    return 10 * np.log10(np.mean(frames.astype(np.float64) ** 2, axis=1) + 1e-10)


def relative_loudness(level_db: np.ndarray) -> np.ndarray:
    """0 at 30 dB below the utterance's loud frames (95th percentile), 1 at them, up to 1.2."""
    loud = np.percentile(level_db, 95)
    return np.clip((level_db - loud + 30.0) / 30.0, 0.0, 1.2).astype(np.float32)


def pitch_hz(audio: np.ndarray, sr: int, fps: float, n_frames: int,
             fmin=70.0, fmax=400.0) -> np.ndarray:
    """F0 by normalised autocorrelation on 40 ms windows; 0 where unvoiced."""
    frames = _windows(audio, sr, fps, n_frames, 0.04).astype(np.float64)
    frames -= frames.mean(axis=1, keepdims=True)
    frames *= np.hanning(frames.shape[1])[None, :]
    size = 2 ** int(np.ceil(np.log2(2 * frames.shape[1])))
    spectrum = np.fft.rfft(frames, size, axis=1)
    acf = np.fft.irfft(np.abs(spectrum) ** 2, size, axis=1)[:, : frames.shape[1]]
    energy = acf[:, :1] + 1e-12
    acf = acf / energy
    lo, hi = int(sr / fmax), min(int(sr / fmin), acf.shape[1] - 1)
    lag = lo + np.argmax(acf[:, lo:hi], axis=1)
    strength = acf[np.arange(len(lag)), lag]
    loud_enough = energy[:, 0] > np.percentile(energy[:, 0], 95) * 1e-3
    return np.where((strength > 0.45) & loud_enough, sr / lag, 0.0).astype(np.float32)


def vowel_mask(phones: list[Phone], fps: float, n_frames: int) -> np.ndarray:
    times = np.arange(n_frames) / fps
    mask = np.zeros(n_frames, bool)
    for p in phones:
        if p.label in VOWELS:
            mask |= (times >= p.start) & (times < p.end)
    return mask


def accents(level_db: np.ndarray, f0: np.ndarray, phones: list[Phone], fps: float) -> tuple[np.ndarray, np.ndarray]:
    """(frame indices, strengths in 0..1) of pitch/energy accents on vowels, >= 0.45 s apart."""
    n = len(level_db)
    voiced = f0 > 0
    semitones = np.zeros(n)
    if voiced.sum() > 3:
        st = 12 * np.log2(np.maximum(f0, 1.0) / np.median(f0[voiced]))
        semitones = np.where(voiced, st, 0.0)
    def zscore(x, mask):
        sel = x[mask] if mask.sum() > 3 else x
        return (x - sel.mean()) / (sel.std() + 1e-6)
    vowels = vowel_mask(phones, fps, n)
    score = zscore(gaussian_filter1d(level_db, 1.5), vowels) + 0.7 * zscore(gaussian_filter1d(semitones, 1.5), voiced)
    score = np.where(vowels, score, -10.0)
    peaks, props = find_peaks(score, height=0.6, distance=max(1, int(0.45 * fps)))
    strength = np.clip((props["peak_heights"] - 0.6) / 1.5 + 0.4, 0.0, 1.0)
    return peaks, strength.astype(np.float32)


def plosive_releases(phones: list[Phone], audio: np.ndarray, sr: int) -> dict[int, float]:
    """Release (burst) time of each P and B, by index into `phones`, found in the audio.

    The burst is where the level climbs out of the closure's low point, halfway to the
    loudest level just after it. Segments without a clear dip (under 10 dB) are left out;
    the targets then assume a release at 80 % of the segment.
    """
    hop_s = 0.005
    hop = int(sr * hop_s)
    n = len(audio) // hop
    level = 10 * np.log10(np.mean(audio[: n * hop].reshape(n, hop).astype(np.float64) ** 2, axis=1) + 1e-10)
    out: dict[int, float] = {}
    for i, p in enumerate(phones):
        if p.label not in ("P", "B"):
            continue
        a, b = int(p.start / hop_s), min(int(p.end / hop_s) + 6, n)
        if b - a < 4:
            continue
        search_end = a + max(1, int(0.85 * (int(p.end / hop_s) - a)))
        low = a + int(np.argmin(level[a:search_end]))
        peak = level[low:b].max()
        if peak - level[low] < 10.0:
            continue
        above = np.nonzero(level[low:b] > level[low] + 0.5 * (peak - level[low]))[0]
        release = (low + above[0]) * hop_s
        duration = p.end - p.start
        out[i] = float(np.clip(release, p.start + 0.3 * duration, p.end))
    return out
