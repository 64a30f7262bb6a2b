"""Audio augmentation for training: make clean synthetic speech sound like real recordings.

Real user audio comes from many microphones and rooms; synthetic TTS is clean and
full-band. Each call applies, in order and each with its own chance: band limiting
(resampling down and back up, as from a phone or an old recording), EQ (shelves and a peak,
as from microphones), reverberation (a synthetic room response), additive noise (white, pink or
brown at a random SNR) and a gain change. `strength` scales both the chances and the amounts;
0 returns the input unchanged.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import fftconvolve, lfilter, resample_poly

_BAND_LIMITED_RATES = (8000, 11025, 12000)


def _biquad(kind: str, freq: float, gain_db: float, sr: int, q: float = 0.8):
    """RBJ audio-EQ-cookbook biquad coefficients (b, a) for a shelf or peaking filter."""
    a_gain = 10 ** (gain_db / 40)
    w0 = 2 * np.pi * freq / sr
    cos_w0, alpha = np.cos(w0), np.sin(w0) / (2 * q)
    if kind == "peak":
        b = [1 + alpha * a_gain, -2 * cos_w0, 1 - alpha * a_gain]
        a = [1 + alpha / a_gain, -2 * cos_w0, 1 - alpha / a_gain]
    else:
        root = 2 * np.sqrt(a_gain) * alpha
        sign = 1 if kind == "low_shelf" else -1
        b = [a_gain * ((a_gain + 1) - sign * (a_gain - 1) * cos_w0 + root),
             sign * 2 * a_gain * ((a_gain - 1) - sign * (a_gain + 1) * cos_w0),
             a_gain * ((a_gain + 1) - sign * (a_gain - 1) * cos_w0 - root)]
        a = [(a_gain + 1) + sign * (a_gain - 1) * cos_w0 + root,
             -sign * 2 * ((a_gain - 1) + sign * (a_gain + 1) * cos_w0),
             (a_gain + 1) + sign * (a_gain - 1) * cos_w0 - root]
    return np.array(b) / a[0], np.array(a) / a[0]


def _equalise(x: np.ndarray, sr: int, rng: np.random.Generator, strength: float) -> np.ndarray:
    nyquist = sr / 2
    for kind, lo, hi in (("low_shelf", 100, 400), ("high_shelf", 2500, min(6000, 0.8 * nyquist)),
                         ("peak", 300, min(4000, 0.7 * nyquist))):
        b, a = _biquad(kind, rng.uniform(lo, hi), rng.uniform(-8, 8) * strength, sr)
        x = lfilter(b, a, x)
    return x


def _band_limit(x: np.ndarray, sr: int, rng: np.random.Generator) -> np.ndarray:
    low_rate = int(rng.choice([r for r in _BAND_LIMITED_RATES if r < sr] or [sr]))
    if low_rate >= sr:
        return x
    y = resample_poly(resample_poly(x, low_rate, sr), sr, low_rate)
    return np.pad(y, (0, max(0, len(x) - len(y))))[: len(x)]


def _reverberate(x: np.ndarray, sr: int, rng: np.random.Generator, strength: float) -> np.ndarray:
    """Convolve with exponentially decaying noise (RT60 0.15-0.7 s) after a short pre-delay."""
    rt60 = rng.uniform(0.15, 0.15 + 0.55 * strength)
    n = int(rt60 * sr)
    t = np.arange(n) / sr
    tail = rng.standard_normal(n) * np.exp(-6.9 * t / rt60)  # -60 dB at rt60
    response = np.concatenate([np.zeros(int(rng.uniform(0.002, 0.02) * sr)), tail])
    response /= np.sqrt(np.sum(response**2)) + 1e-12
    wet = fftconvolve(x, response)[: len(x)]
    mix = rng.uniform(0.1, 0.1 + 0.4 * strength)
    return (1 - mix) * x + mix * wet * (np.std(x) / (np.std(wet) + 1e-12))


def _coloured_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """White, pink (1/f) or brown (1/f^2) noise, unit RMS."""
    exponent = rng.choice([0.0, 1.0, 2.0])
    spectrum = np.fft.rfft(rng.standard_normal(n))
    freqs = np.maximum(np.fft.rfftfreq(n), 1.0 / n)
    noise = np.fft.irfft(spectrum / freqs ** (exponent / 2), n)
    return noise / (np.std(noise) + 1e-12)


def augment_audio(samples: np.ndarray, sr: int, rng: np.random.Generator,
                  strength: float = 1.0) -> np.ndarray:
    """A randomly degraded copy of mono `samples`: same length, float32, finite, |x| <= 1."""
    x = np.nan_to_num(np.asarray(samples, np.float64).reshape(-1))
    if strength <= 0 or x.size == 0:
        return x.astype(np.float32)
    chance = min(1.0, strength)
    if rng.random() < 0.3 * chance:
        x = _band_limit(x, sr, rng)
    if rng.random() < 0.7 * chance:
        x = _equalise(x, sr, rng, strength)
    if rng.random() < 0.4 * chance:
        x = _reverberate(x, sr, rng, strength)
    if rng.random() < 0.7 * chance:
        signal_rms = np.sqrt(np.mean(x**2)) + 1e-9
        snr_db = rng.uniform(45 - 35 * min(strength, 1.0), 45)
        x = x + _coloured_noise(len(x), rng) * signal_rms * 10 ** (-snr_db / 20)
    x = x * 10 ** (rng.uniform(-6, 6) * strength / 20)
    peak = np.max(np.abs(x))
    if peak > 1.0:
        x = x / peak
    return np.nan_to_num(x).astype(np.float32)
