import numpy as np

from engine.generation.seams import blend_seams
from engine.research.metrics import edge_velocity_jump


def test_a_step_at_both_borders_is_blended_out_and_known_values_stay():
    t = np.arange(100, dtype=np.float32)
    smooth = np.sin(t / 10.0)[:, None]
    values = smooth.copy()
    values[40:60] += 0.5  # a generated patch that came out offset from its surroundings
    known = np.ones((100, 1), bool)
    known[40:60] = False
    out = blend_seams(values, known, width=8)
    assert np.array_equal(out[known[:, 0]], values[known[:, 0]])
    before = edge_velocity_jump(values, 40, 60)
    after = edge_velocity_jump(out, 40, 60)
    assert before.ratio > 5 and after.ratio < 1.5
    assert np.allclose(out[48:52], values[48:52], atol=0.02)  # the middle of the patch is kept


def test_nothing_changes_without_a_step_or_without_known_frames():
    t = np.arange(50, dtype=np.float32)
    values = np.stack([t * 0.01, np.cos(t / 5)], 1)
    known = np.ones((50, 2), bool)
    known[10:30, 0] = False
    assert np.allclose(blend_seams(values, known), values, atol=1e-6)
    assert np.array_equal(blend_seams(values, np.zeros((50, 2), bool)), values)


def test_per_frame_masks_and_single_frame_runs():
    values = np.zeros((10, 3), np.float32)
    values[5] = 1.0
    known = np.ones((10, 1), bool)
    known[5] = False
    out = blend_seams(values, known)
    assert np.abs(out[5]).max() < 0.2 and np.array_equal(out[:5], values[:5])
