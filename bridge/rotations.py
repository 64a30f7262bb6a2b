"""Neck rotation conversions between the engine's axis-angle vectors and a bone's rotation mode.

Pure numpy, vectorised over frames. The engine's head channels are an axis-angle vector
(direction = axis, length = angle in radians) in the bone's own rest frame: exactly the
rotation a pose bone holds in `rotation_axis_angle` mode, so `AXIS_ANGLE` needs no axis remap.
Quaternions are (w, x, y, z) as Blender stores them; Euler angles are stored per axis
(x, y, z) whatever the order, and an order "XYZ" means X is applied first (M = Rz @ Ry @ Rx).
"""
from __future__ import annotations

import numpy as np

EULER_MODES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ROTATION_MODES = ("QUATERNION", "AXIS_ANGLE") + EULER_MODES

# Below this angle the axis of a rotation is numerically meaningless; Blender's own default
# axis for a zero axis-angle rotation is +Y.
_TINY_ANGLE = 1e-12
_DEFAULT_AXIS = np.array([0.0, 1.0, 0.0])


def pose_property(mode: str) -> tuple[str, int]:
    """The pose-bone property that holds a rotation in `mode`, and its number of values."""
    if mode == "QUATERNION":
        return "rotation_quaternion", 4
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", 4
    if mode in EULER_MODES:
        return "rotation_euler", 3
    raise ValueError(f"unknown rotation mode {mode!r}")


def axis_angle_to_mode(vectors: np.ndarray, mode: str) -> np.ndarray:
    """(T, 3) axis-angle vectors -> (T, C) values of the pose property for `mode`."""
    vectors = np.asarray(vectors, np.float64).reshape(-1, 3)
    if mode == "QUATERNION":
        return axis_angle_to_quaternion(vectors)
    if mode == "AXIS_ANGLE":
        return axis_angle_to_angle_axis(vectors)
    return matrix_to_euler(quaternion_to_matrix(axis_angle_to_quaternion(vectors)), mode)


def mode_to_axis_angle(values: np.ndarray, mode: str) -> np.ndarray:
    """(T, C) values of the pose property for `mode` -> (T, 3) axis-angle vectors."""
    values = np.asarray(values, np.float64)
    if mode == "QUATERNION":
        return quaternion_to_axis_angle(values)
    if mode == "AXIS_ANGLE":
        return angle_axis_to_axis_angle(values)
    return quaternion_to_axis_angle(matrix_to_quaternion(euler_to_matrix(values, mode)))


def axis_angle_to_quaternion(vectors: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(vectors, axis=1, keepdims=True)
    # sin(angle/2)/angle tends to 1/2 as the angle vanishes.
    scale = np.where(angle > _TINY_ANGLE, np.sin(angle / 2) / np.maximum(angle, _TINY_ANGLE), 0.5)
    return np.concatenate([np.cos(angle / 2), vectors * scale], axis=1)


def quaternion_to_axis_angle(quats: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(quats, axis=1, keepdims=True)
    q = quats / np.where(norm > 0, norm, 1.0)
    # q and -q are the same rotation; w >= 0 picks the rotation angle in [0, pi].
    q = np.where(q[:, :1] < 0, -q, q)
    w, xyz = q[:, :1], q[:, 1:]
    sin_half = np.linalg.norm(xyz, axis=1, keepdims=True)
    angle = 2 * np.arctan2(sin_half, w)
    scale = np.where(sin_half > _TINY_ANGLE, angle / np.maximum(sin_half, _TINY_ANGLE), 2.0)
    return xyz * scale


def axis_angle_to_angle_axis(vectors: np.ndarray) -> np.ndarray:
    """Axis-angle vectors -> Blender's AXIS_ANGLE layout (angle, x, y, z) with a unit axis."""
    angle = np.linalg.norm(vectors, axis=1, keepdims=True)
    axis = np.where(angle > _TINY_ANGLE, vectors / np.maximum(angle, _TINY_ANGLE), _DEFAULT_AXIS)
    return np.concatenate([angle, axis], axis=1)


def angle_axis_to_axis_angle(values: np.ndarray) -> np.ndarray:
    angle, axis = values[:, :1], values[:, 1:]
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    # Blender normalises the axis and treats a zero axis as no rotation.
    return np.where(length > 0, axis / np.where(length > 0, length, 1.0) * angle, 0.0)


def quaternion_to_matrix(quats: np.ndarray) -> np.ndarray:
    q = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )


def matrix_to_quaternion(mats: np.ndarray) -> np.ndarray:
    """Rotation matrices -> unit quaternions (w >= 0), stable for every angle."""
    m = mats
    # Four candidate formulas; each is well conditioned where its component is the largest.
    t = np.stack(
        [
            1 + m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2],
            1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
            1 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
            1 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
        ],
        axis=1,
    )
    best = np.argmax(t, axis=1)
    s = 2 * np.sqrt(np.maximum(t[np.arange(len(m)), best], 1e-300))
    candidates = np.stack(
        [
            np.stack([s / 4, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 1, 0] - m[:, 0, 1]) / s], axis=1),
            np.stack([(m[:, 2, 1] - m[:, 1, 2]) / s, s / 4, (m[:, 0, 1] + m[:, 1, 0]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s], axis=1),
            np.stack([(m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s, s / 4, (m[:, 1, 2] + m[:, 2, 1]) / s], axis=1),
            np.stack([(m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s, (m[:, 1, 2] + m[:, 2, 1]) / s, s / 4], axis=1),
        ],
        axis=1,
    )
    q = candidates[np.arange(len(m)), best]
    return np.where(q[:, :1] < 0, -q, q)


def _order_axes(mode: str) -> tuple[int, int, int, float]:
    """Axis indices in application order and the permutation's parity (+1 even, -1 odd)."""
    i, j, k = ("XYZ".index(c) for c in mode)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    return i, j, k, parity


def _axis_rotation(axis: int, angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    m = np.zeros((len(angles), 3, 3))
    a, b = (axis + 1) % 3, (axis + 2) % 3  # cyclic order keeps the right-handed sign
    m[:, axis, axis] = 1
    m[:, a, a], m[:, b, b] = c, c
    m[:, b, a], m[:, a, b] = s, -s
    return m


def euler_to_matrix(angles: np.ndarray, mode: str) -> np.ndarray:
    """(T, 3) per-axis angles -> (T, 3, 3), applying the axes in `mode`'s order."""
    i, j, k, _ = _order_axes(mode)
    return _axis_rotation(k, angles[:, k]) @ _axis_rotation(j, angles[:, j]) @ _axis_rotation(i, angles[:, i])


def matrix_to_euler(mats: np.ndarray, mode: str) -> np.ndarray:
    """(T, 3, 3) -> (T, 3) per-axis angles for `mode`, middle angle within [-pi/2, pi/2]."""
    i, j, k, parity = _order_axes(mode)
    out = np.empty((len(mats), 3))
    out[:, j] = np.arcsin(np.clip(-parity * mats[:, k, i], -1.0, 1.0))
    out[:, i] = np.arctan2(parity * mats[:, k, j], mats[:, k, k])
    out[:, k] = np.arctan2(parity * mats[:, j, i], mats[:, i, i])
    return out
