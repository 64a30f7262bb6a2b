"""Training-time audio augmentation (engine/learning/augment.py)."""
import numpy as np
import pytest
from scipy.signal import freqz

from engine.learning.augment import _biquad, augment_audio

SR = 16000


def speechlike(seconds=1.0, seed=0):
    """A harmonic tone with a syllable-rate envelope: loud and quiet parts like speech."""
    t = np.arange(int(seconds * SR)) / SR
    tone = sum(np.sin(2 * np.pi * 140 * k * t) / k for k in range(1, 20))
    envelope = 0.5 + 0.5 * np.sin(2 * np.pi * 4 * t)
    return (0.2 * tone * envelope / np.abs(tone).max()).astype(np.float32)


@pytest.mark.parametrize("seed", range(12))
def test_same_length_finite_bounded_float32(seed):
    x = speechlike()
    y = augment_audio(x, SR, np.random.default_rng(seed), strength=1.0)
    assert y.shape == x.shape and y.dtype == np.float32
    assert np.all(np.isfinite(y)) and np.abs(y).max() <= 1.0


def test_strength_zero_is_identity_and_strength_changes_the_audio():
    x = speechlike()
    assert np.array_equal(augment_audio(x, SR, np.random.default_rng(0), strength=0.0), x)
    changed = [np.abs(augment_audio(x, SR, np.random.default_rng(s)) - x).mean() for s in range(8)]
    assert min(changed) > 1e-4


def test_deterministic_for_a_seed_and_different_across_seeds():
    x = speechlike()
    a = augment_audio(x, SR, np.random.default_rng(7))
    b = augment_audio(x, SR, np.random.default_rng(7))
    c = augment_audio(x, SR, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_stronger_augmentation_lowers_the_correlation_with_the_clean_signal():
    x = speechlike(2.0)
    def mean_corr(strength):
        return np.mean([np.corrcoef(x, augment_audio(x, SR, np.random.default_rng(s), strength))[0, 1]
                        for s in range(16)])
    assert mean_corr(1.0) < mean_corr(0.2) < 1.0


def test_loud_input_is_kept_below_full_scale():
    x = np.clip(speechlike() * 6, -1, 1)
    for seed in range(6):
        assert np.abs(augment_audio(x, SR, np.random.default_rng(seed), 1.0)).max() <= 1.0


def test_other_sample_rates_and_stereo_shaped_input():
    x = speechlike()
    y = augment_audio(np.stack([x, x], 0).reshape(-1), 44100, np.random.default_rng(1))
    assert y.shape == (2 * len(x),) and np.all(np.isfinite(y))


@pytest.mark.parametrize("kind, boosted_end", [("low_shelf", "low"), ("high_shelf", "high")])
def test_shelf_filters_boost_their_own_end(kind, boosted_end):
    b, a = _biquad(kind, 1000, 6.0, SR)
    w, h = freqz(b, a, worN=[10, SR / 2 - 10], fs=SR)
    low_db, high_db = 20 * np.log10(np.abs(h))
    boosted, other = (low_db, high_db) if boosted_end == "low" else (high_db, low_db)
    assert boosted == pytest.approx(6.0, abs=0.3) and other == pytest.approx(0.0, abs=0.3)


def test_peak_filter_boosts_its_centre_only():
    b, a = _biquad("peak", 1000, 6.0, SR)
    _, h = freqz(b, a, worN=[20, 1000, 7000], fs=SR)
    db = 20 * np.log10(np.abs(h))
    assert db[1] == pytest.approx(6.0, abs=0.2) and abs(db[0]) < 0.5 and abs(db[2]) < 0.5
