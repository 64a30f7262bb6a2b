import numpy as np
import pytest

from engine.core.motion import Constraints, Motion
from engine.core.timing import constraints_to_grid, impose, resample_frames, resample_motion


@pytest.mark.parametrize("fps", [24.0, 25.0, 30000 / 1001, 50.0, 60.0])
def test_round_trip_through_a_scene_rate_keeps_smooth_motion(fps):
    t = np.arange(300) / 30.0
    face = np.stack([np.sin(2 * np.pi * 0.7 * t), np.cos(2 * np.pi * 0.3 * t)], 1).astype(np.float32)
    m = Motion(30.0, face, np.zeros((300, 3), np.float32))
    scene = resample_motion(m, fps)
    assert abs(scene.n_frames - round(10.0 * fps)) <= 1
    back = resample_frames(scene.face, fps, 30.0, 300)
    assert np.abs(back[:-3] - face[:-3]).max() < 0.01


def test_isolated_scene_key_survives_a_coarser_grid():
    c = Constraints.empty(61, 2)  # 60 fps scene, one second
    c.face_mask[31, 1] = True
    c.face_values[31, 1] = 0.75
    m = constraints_to_grid(c, 60.0, 30.0, 31)
    assert m.face_mask.sum() == 1 and m.face_mask[15:17, 1].any()
    assert np.isclose(m.face_values[m.face_mask][0], 0.75)


def test_known_block_is_interpolated_onto_the_model_grid():
    c = Constraints.empty(48, 1)  # 24 fps, two seconds
    c.face_mask[:24, 0] = True
    c.face_values[:24, 0] = np.arange(24) / 24.0  # value = time in seconds
    c.head_mask[:24] = True
    m = constraints_to_grid(c, 24.0, 30.0, 60)
    known = np.nonzero(m.face_mask[:, 0])[0]
    assert known.min() == 0 and 27 <= known.max() <= 29
    assert np.allclose(m.face_values[known, 0], known / 30.0, atol=1e-6)
    assert m.head_mask[:28].all() and not m.head_mask[30:].any()


def test_impose_is_bit_exact():
    rng = np.random.default_rng(0)
    m = Motion(24.0, rng.random((10, 3), dtype=np.float32), rng.random((10, 3), dtype=np.float32))
    c = Constraints.empty(10, 3)
    c.face_mask[2, 1] = True
    c.face_values[2, 1] = np.float32(0.123456789)
    c.head_mask[5] = True
    c.head_values[5] = [0.1, -0.2, 0.3]
    out = impose(m, c)
    assert out.face[2, 1] == c.face_values[2, 1]
    assert (out.head[5] == c.head_values[5]).all()
    assert (out.face[~c.face_mask] == m.face[~c.face_mask]).all()
