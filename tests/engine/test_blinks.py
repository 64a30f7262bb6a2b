"""Blink Rate: blinks added or removed on generated frames only, shaped like the take's own."""
import numpy as np

from engine.generation.blinks import EYES, blink_peaks, set_blink_rate

CHANNELS = ("jawOpen",) + EYES
FPS = 30.0


def _take(seconds=60, blink_frames=()):
    n = int(seconds * FPS)
    face = np.full((n, 3), 0.05, np.float32)
    shape = np.array([0.1, 0.5, 0.95, 0.6, 0.3, 0.1], np.float32)
    for f in blink_frames:
        face[f - 2:f + 4, 1:] = np.maximum(face[f - 2:f + 4, 1:], shape[:, None])
    return face


def test_blinks_are_added_to_the_rate_shaped_like_the_takes_own():
    face = _take(blink_frames=(300, 1200))
    known = np.zeros(face.shape, bool)
    out = set_blink_rate(face, known, CHANNELS, 18.0, FPS, seed=3)
    peaks = blink_peaks(out[:, 1])
    assert peaks.size == 18 and {300, 1200} <= set(peaks.tolist())
    assert np.diff(peaks).min() >= 1.2 * FPS  # never two blinks within 1.2 s
    added = [p for p in peaks if p not in (300, 1200)][0]
    # The added blink follows the take's own: its peak above the lid level matches theirs.
    assert abs(out[added, 1] - out[300, 1]) < 0.05
    assert np.array_equal(out[:, 0], face[:, 0]) and out.min() >= 0 and out.max() <= 1


def test_a_take_without_blinks_gets_the_models_blink_and_keyed_frames_stay():
    face = _take(seconds=20)
    known = np.zeros(face.shape, bool)
    known[100:400, 2] = True  # eyeBlink_R keyed over 10 s: no blink may land there
    out = set_blink_rate(face, known, CHANNELS, 30.0, FPS)
    assert np.array_equal(out[known], face[known])
    peaks = blink_peaks(out[:, 1])
    assert peaks.size == 5 and not ((peaks >= 95) & (peaks < 405)).any()  # 30 a minute over the free 10 s


def test_a_lower_rate_removes_blinks_and_none_changes_nothing_without_eyes():
    face = _take(blink_frames=range(60, 1800, 90))  # 20 blinks a minute
    out = set_blink_rate(face, np.zeros(face.shape, bool), CHANNELS, 10.0, FPS)
    assert blink_peaks(out[:, 1]).size == 10 and out[:, 1].max() > 0.9
    assert blink_peaks(set_blink_rate(face, np.zeros(face.shape, bool), CHANNELS, 0.0, FPS)[:, 1]).size == 0
    jaw_only = face[:, :1]
    assert np.array_equal(set_blink_rate(jaw_only, np.zeros(jaw_only.shape, bool), ("jawOpen",), 20, FPS), jaw_only)


def test_a_short_range_keeps_the_models_blink_and_gets_none_added():
    face = _take(seconds=6, blink_frames=(90,))
    known = np.ones(face.shape, bool)
    known[60:120] = False  # two seconds regenerated: 0.67 blinks at 20 a minute
    out = set_blink_rate(face, known, CHANNELS, 20.0, FPS)
    assert np.array_equal(out, face)
