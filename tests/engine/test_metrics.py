"""Metrics against hand-computed values and brute-force references."""
import math
import time

import numpy as np
import pytest

from engine.research.metrics import (
    axis_angle_to_matrix, beat_alignment, beat_alignment_score, bilabial_closure_share, bilabial_closures,
    bootstrap_paired_change, bootstrap_ratio, constraint_error, diversity, false_closure_frames, vowel_openings, dtw_l1, edge_velocity_jump, fdd, gaussian_smooth, head_angular_speed, lip_max_error,
    lip_sync_dtw, lve_plain, lve_squared, motion_beats, open_vowel_share, phone_frames, speech_onsets,
)


def brute_force_dtw(gt, pred):
    n, m = len(gt), len(pred)
    table = np.full((n, m), np.inf)
    for i in range(n):
        for j in range(m):
            cost = float(np.abs(np.atleast_1d(gt[i]) - np.atleast_1d(pred[j])).sum())
            if i == 0 and j == 0:
                table[i, j] = cost
                continue
            up = table[i - 1, j] if i else np.inf
            left = table[i, j - 1] if j else np.inf
            corner = table[i - 1, j - 1] if i and j else np.inf
            table[i, j] = cost + min(up, left, corner)
    return table[-1, -1] / n


def test_dtw_hand_computed():
    # costs |g_i - p_j|: [[0, 2], [1, 1], [2, 0]] -> D = [[0, 2], [1, 1], [3, 1]]; 1 / len(gt)
    assert dtw_l1([0.0, 1.0, 2.0], [0.0, 2.0]) == pytest.approx(1 / 3)
    assert dtw_l1([0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]) == 0.0  # a time shift warps away
    assert dtw_l1([1.0, 2.0], [4.0, 4.0]) == pytest.approx((3 + 2) / 2)
    assert dtw_l1([[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0]]) == pytest.approx((1 + 1) / 2)  # L1 over dims
    assert dtw_l1([5.0], [2.0, 7.0, 5.0]) == pytest.approx(3 + 2 + 0)


@pytest.mark.parametrize("n,m", [(1, 1), (1, 6), (6, 1), (7, 3), (3, 7), (25, 40), (41, 41)])
def test_dtw_equals_brute_force(n, m):
    rng = np.random.default_rng(n * 100 + m)
    gt, pred = rng.normal(size=n), rng.normal(size=m)
    assert dtw_l1(gt, pred) == brute_force_dtw(gt, pred)  # same operations, bit-exact
    gt2, pred2 = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    assert dtw_l1(gt2, pred2) == pytest.approx(brute_force_dtw(gt2, pred2), rel=1e-12)


def test_dtw_is_fast_for_long_series():
    rng = np.random.default_rng(0)
    gt, pred = rng.random(2000), rng.random(2000)
    start = time.perf_counter()
    dtw_l1(gt, pred)
    assert time.perf_counter() - start < 1.0  # about 0.07 s on an idle core


def test_dtw_rejects_bad_input():
    with pytest.raises(ValueError):
        dtw_l1([], [1.0])
    with pytest.raises(ValueError):
        dtw_l1(np.zeros((3, 2)), np.zeros((3, 3)))


def test_lip_sync_dtw_on_apertures():
    gt = np.array([2.0, 8.0, 8.0, 2.0, 2.0])
    assert lip_sync_dtw(gt, gt) == 0.0
    assert lip_sync_dtw(gt, gt + 1.0) == pytest.approx(1.0)  # a constant 1 mm offset
    with pytest.raises(ValueError):
        lip_sync_dtw(np.zeros((5, 2)), np.zeros(5))


def lve_example():
    gt = np.zeros((2, 3, 3))
    pred = np.zeros((2, 3, 3))
    pred[0, 0], pred[0, 1], pred[0, 2] = (1, 0, 0), (5, 5, 5), (0, 2, 0)  # vertex 1 is not a lip vertex
    pred[1, 0], pred[1, 2] = (0, 0, 3), (1, 1, 1)
    return gt, pred, [0, 2]


def test_lve_both_variants_hand_computed():
    gt, pred, lips = lve_example()
    # squared errors per frame: [1, 4] -> 4 and [9, 3] -> 9; plain: 2 and 3
    assert lve_squared(gt, pred, lips) == pytest.approx(6.5)
    assert lve_plain(gt, pred, lips) == pytest.approx(2.5)
    assert lip_max_error(gt, pred, lips) == lve_squared(gt, pred, lips)
    assert lip_max_error(gt.reshape(2, 9), pred.reshape(2, 9), lips, squared=False) == pytest.approx(2.5)
    with pytest.raises(ValueError):
        lip_max_error(gt, pred[:1], lips)


def test_fdd_hand_computed():
    gt = np.zeros((3, 2, 3))
    gt[1, 0], gt[2, 0] = (1, 0, 0), (0, 2, 0)  # squared norms of vertex 0 over time: 0, 1, 4
    gt[:, 1] = np.arange(9).reshape(3, 3)  # vertex 1 is not in the upper face
    pred = np.zeros((3, 2, 3))
    pred[:, 0] = (1, 0, 0)  # constant: no dynamics
    expected = math.sqrt(((0 - 5 / 3) ** 2 + (1 - 5 / 3) ** 2 + (4 - 5 / 3) ** 2) / 3)
    assert fdd([gt], [pred], [0]) == pytest.approx(expected)
    assert fdd([gt, gt], [pred, gt], [0]) == pytest.approx(expected / 2)
    assert fdd([pred], [gt], [0]) == pytest.approx(-expected)  # signed
    assert fdd([gt.reshape(3, 6)], [pred[:2].reshape(2, 6)], [0]) == pytest.approx(expected)
    with pytest.raises(ValueError):
        fdd([gt], [], [0])


def test_diversity_hand_computed():
    samples = np.array([
        [[0, 0], [0, 0]],
        [[3, 4], [0, 1]],
        [[0, 0], [0, 3]],
    ], dtype=float)
    # pairs: (0,1) -> (5 + 1) / 2, (0,2) -> (0 + 3) / 2, (1,2) -> (5 + 2) / 2
    assert diversity(samples) == pytest.approx((3 + 1.5 + 3.5) / 3)
    assert diversity(np.repeat(samples[:1], 4, axis=0)) == 0.0
    assert diversity(samples.reshape(3, 2, 2, 1)) == pytest.approx(8 / 3)  # trailing axes flattened
    with pytest.raises(ValueError):
        diversity(samples[:1])


def test_axis_angle_to_matrix_is_rodrigues():
    rotations = axis_angle_to_matrix([[0, 0, math.pi / 2], [0, 0, 0], [1e-9, 0, 0]])
    np.testing.assert_allclose(rotations[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(rotations[1], np.eye(3))
    np.testing.assert_allclose(rotations[2] @ rotations[2].T, np.eye(3), atol=1e-12)


def test_head_angular_speed():
    t = np.arange(60)[:, None]
    axis = np.array([[1.0, 2.0, 2.0]]) / 3.0
    np.testing.assert_allclose(head_angular_speed(0.1 * t * axis), 0.1, atol=1e-9)  # also past pi
    # about z: angles 0, 0.1, 0.3 -> one-sided 0.1, central 0.15, one-sided 0.2
    rot = np.array([[0, 0, 0.0], [0, 0, 0.1], [0, 0, 0.3]])
    np.testing.assert_allclose(head_angular_speed(rot), [0.1, 0.15, 0.2], atol=1e-12)
    assert head_angular_speed(np.zeros((1, 3))).tolist() == [0.0]


def test_gaussian_smooth_matches_scipy():
    ndimage = pytest.importorskip("scipy.ndimage")
    rng = np.random.default_rng(0)
    for n in (1, 3, 12, 200):
        values = rng.normal(size=n)
        for sigma in (0.7, 2.0, 5.0):
            np.testing.assert_allclose(gaussian_smooth(values, sigma), ndimage.gaussian_filter1d(values, sigma), atol=1e-12)
    assert gaussian_smooth([1.0, 2.0], 0).tolist() == [1.0, 2.0]


def nodding(n_frames=120, period=40):
    t = np.arange(n_frames)
    return np.stack([0.2 * np.sin(2 * np.pi * t / period), 0 * t, 0 * t], axis=1)


def test_motion_beats_are_speed_minima():
    # the speed |cos| vanishes at the turning points of the nod: t = 10, 30, 50, ...
    assert motion_beats(nodding()).tolist() == [10, 30, 50, 70, 90, 110]
    assert motion_beats(np.zeros((50, 3))).size == 0  # a still head has no beats


def test_beat_alignment_score_hand_computed():
    expected = (1 + math.exp(-25 / 18) + math.exp(-100 / 18)) / 3
    assert beat_alignment_score([10, 30], [10, 25, 40]) == pytest.approx(expected)
    assert beat_alignment_score([10, 30], [10, 25, 40], sigma=1.0) == pytest.approx((1 + math.exp(-12.5) + math.exp(-50)) / 3)
    assert beat_alignment_score([], [5]) == 0.0
    assert math.isnan(beat_alignment_score([5], []))


def test_beat_alignment_of_a_nod():
    assert beat_alignment(nodding(), [10, 31]) == pytest.approx((1 + math.exp(-1 / 18)) / 2)
    assert beat_alignment(nodding(), [20, 40]) == pytest.approx(math.exp(-100 / 18))


def bursts(onsets_s, seconds=3.0, rate=16000, noise=0.0):
    rng = np.random.default_rng(0)
    samples = noise * rng.standard_normal(int(seconds * rate))
    for onset in onsets_s:
        start = int(onset * rate)
        samples[start : start + int(0.3 * rate)] += 0.3 * np.sin(2 * np.pi * 200 * np.arange(int(0.3 * rate)) / rate)
    return samples


@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_speech_onsets_find_burst_starts(noise):
    assert speech_onsets(bursts([0.5, 1.2, 2.0], noise=noise), 16000).tolist() == [15, 36, 60]
    assert speech_onsets(bursts([0.5, 1.2, 2.0], noise=noise), 16000, fps=25).tolist() == [12, 30, 50]


def test_speech_onsets_ignore_stationary_sound():
    rng = np.random.default_rng(1)
    assert speech_onsets(np.zeros(16000), 16000).size == 0
    assert speech_onsets(0.1 * rng.standard_normal(32000), 16000).size == 0
    assert speech_onsets(np.zeros(10), 16000).size == 0


def test_speech_onsets_keep_the_stronger_of_close_onsets():
    samples = bursts([0.6])
    samples[int(0.5 * 16000) : int(0.55 * 16000)] = bursts([0.0])[: int(0.05 * 16000)] / 3  # a weaker blip
    assert speech_onsets(samples, 16000, min_gap_s=0.0).tolist() == [15, 18]
    assert speech_onsets(samples, 16000, min_gap_s=0.2).tolist() == [18]


def test_constraint_error_hand_computed():
    motion = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])
    values = np.array([[0.0, 9.0], [2.5, 3.0], [0.0, 0.0]])
    mask = np.array([[True, False], [True, True], [False, False]])
    assert constraint_error(motion, values, mask) == pytest.approx(0.5)
    assert constraint_error(motion, values, np.array([True, False, True])) == pytest.approx(8.0)
    assert constraint_error(motion, values, np.zeros((3, 2), bool)) == 0.0


def test_edge_velocity_jump_hand_computed():
    x = np.array([0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.0])
    assert edge_velocity_jump(x, 4, 7) == (7.0, 1.0, 7.0)  # only the seam at 4; 7 is the clip's end
    assert edge_velocity_jump(x, 2, 4).jump == 7.0  # seams at 2 (step 1) and 4 (step 7)
    ramp = np.stack([np.arange(10.0), 2 * np.arange(10.0)], axis=1)
    jump = edge_velocity_jump(ramp, 3, 6)
    assert jump.jump == pytest.approx(math.sqrt(5)) and jump.ratio == pytest.approx(1.0)
    assert edge_velocity_jump(np.zeros(5), 1, 3) == (0.0, 0.0, 0.0)
    assert edge_velocity_jump(np.array([0, 0, 0, 0, 5, 5, 5, 5, 5.0]), 4, 6).ratio == math.inf
    assert edge_velocity_jump(x, 0, 7).jump == 0.0  # the whole clip: no seam
    with pytest.raises(ValueError):
        edge_velocity_jump(x, 5, 9)


def test_phone_frames():
    assert phone_frames(0.1, 0.2, 30, 100).tolist() == [3, 4, 5]
    assert phone_frames(0.105, 0.11, 30, 100).tolist() == [3]  # shorter than a frame: the nearest one
    assert phone_frames(-0.05, 0.05, 30, 100).tolist() == [0, 1]
    assert phone_frames(5.0, 6.0, 30, 100).size == 0
    assert phone_frames(0.0, 1.0, 25, 10).tolist() == list(range(10))


def aperture_example():
    aperture = np.full(30, 10.0)
    aperture[1] = 1.0  # below 15 % of P95 = 1.5
    aperture[17] = 1.4
    aperture[7] = 1.6  # not quite closed
    aperture[22:25] = 3.0
    aperture[23] = 4.5  # just above 40 % of P95 = 4
    return aperture


def test_bilabial_closure_share_hand_computed():
    aperture = aperture_example()
    assert np.percentile(aperture, 95) == 10.0
    phones = [("M", 0.0, 0.1), ("B", 0.2, 0.3), ("P1", 0.5, 0.6), ("AA", 0.0, 0.5), ("sil", 0.6, 0.7)]
    assert bilabial_closure_share(aperture, phones) == pytest.approx(2 / 3)
    assert bilabial_closure_share(aperture, phones, threshold=0.17) == pytest.approx(1.0)
    assert bilabial_closure_share(aperture, phones, bilabials={"m"}) == pytest.approx(1.0)
    assert math.isnan(bilabial_closure_share(aperture, [("AA", 0.0, 0.5)]))
    # at 15 fps the same times cover other frames: M -> 0, 1 (frame 1 closed); B -> 3, 4
    assert bilabial_closure_share(aperture, phones[:2], fps=15) == pytest.approx(0.5)


def test_open_vowel_share_hand_computed():
    aperture = aperture_example()
    phones = [("AA1", 0.7, 0.8), ("AE", 0.75, 0.85), ("IY", 0.0, 0.1), ("AH0", 0.0, 0.2)]
    # AA1 -> frames 21..23, AE -> 23..25, AH0 -> 0..5: each reaches 10 > 4 = 40 % of P95
    assert open_vowel_share(aperture, phones) == pytest.approx(1.0)
    low = [("AO", 0.74, 0.8), ("AW", 0.8, 0.83)]  # frames 23 (4.5) and 24 (3.0)
    assert open_vowel_share(aperture, low) == pytest.approx(0.5)
    assert open_vowel_share(aperture, low, threshold=0.5) == 0.0


def test_per_phone_outcomes_match_the_shares():
    aperture = aperture_example()
    phones = [("M", 0.0, 0.1), ("B", 0.2, 0.3), ("P1", 0.5, 0.6), ("AA", 0.0, 0.5), ("sil", 0.6, 0.7)]
    assert bilabial_closures(aperture, phones) == [("M", True), ("B", False), ("P", True)]
    assert vowel_openings(aperture, [("AO", 0.74, 0.8), ("AW", 0.8, 0.83), ("IY", 0.0, 0.1)]) == [
        ("AO", True), ("AW", False)]


def test_false_closure_frames_count_shut_frames_of_other_phones_once():
    aperture = aperture_example()  # shut (below 1.5): frames 1 and 17
    # AA covers frames 0..14 (frame 1 shut), IY 15..19 (17 shut), overlapping T 14..15 counts once;
    # the M on frame 1 and the silence on 17 do not make their frames exempt from other phones.
    phones = [("AA", 0.0, 0.5), ("T", 0.45, 0.52), ("IY1", 0.5, 0.66), ("M", 0.0, 0.1), ("SIL", 0.5, 0.7)]
    assert false_closure_frames(aperture, phones) == (2, 20)
    assert false_closure_frames(aperture, [("M", 0.0, 0.1), ("SIL", 0.5, 0.7)]) == (0, 0)
    assert false_closure_frames(aperture, [("AA", 0.0, 0.5)], threshold=0.05) == (0, 15)


def test_bootstrap_ratio_pools_events_and_brackets_the_value():
    value, low, high = bootstrap_ratio([3, 1, 0], [4, 1, 5])
    assert value == pytest.approx(0.4)
    assert 0.0 <= low < 0.4 < high <= 1.0
    # Identical clips: no spread. One clip with every event: its ratio.
    assert bootstrap_ratio([1, 1, 1], [2, 2, 2]) == pytest.approx((0.5, 0.5, 0.5))
    assert bootstrap_ratio([9, 0], [10, 0]) == pytest.approx((0.9, 0.9, 0.9))
    assert all(math.isnan(v) for v in bootstrap_ratio([0, 0], [0, 0]))
    # A known interval: 0/1 clips of one event each, p = 0.5, n = 400: about 0.5 +- 1.96 * 0.025.
    hits = np.arange(400) % 2
    _, low, high = bootstrap_ratio(hits, np.ones(400), n_resamples=4000)
    assert low == pytest.approx(0.451, abs=0.01) and high == pytest.approx(0.549, abs=0.01)
    with pytest.raises(ValueError):
        bootstrap_ratio([1, 2], [3])


def test_paired_change_removes_the_spread_the_two_conditions_share():
    # Clips differ a lot (0.2 to 0.9), the lever adds one hit of ten on every clip: a change of
    # exactly 0.1 whichever clips are drawn, while each condition alone has a wide interval.
    den = np.full(6, 10.0)
    base = np.array([2, 9, 4, 7, 3, 8], float)
    change, low, high = bootstrap_paired_change(base, den, base + 1, den)
    assert (change, low, high) == pytest.approx((0.1, 0.1, 0.1))
    _, alone_low, alone_high = bootstrap_ratio(base, den)
    assert alone_high - alone_low > 0.2
    # A lever that helps one clip only: a positive change whose interval reaches 0.
    change, low, high = bootstrap_paired_change(base, den, base + np.eye(6)[0] * 6, den)
    assert change == pytest.approx(0.1) and low == pytest.approx(0.0) and high > 0.1
    with pytest.raises(ValueError):
        bootstrap_paired_change([1], [1], [1, 2], [1, 2])
