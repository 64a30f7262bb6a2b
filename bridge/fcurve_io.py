"""Bulk reads and writes of f-curve keys with foreach_get / foreach_set (no per-key Python loops).

Enum fields go through foreach_* as their DNA integers; these are stored in .blend files and
identical in Blender 4.5 and 5.0 (the bridge tests check them against the RNA names).
"""
from __future__ import annotations

import bpy
import numpy as np

from . import action_compat

KEY_TYPE_KEYFRAME = 0
KEY_TYPE_GENERATED = 5
INTERPOLATION_BEZIER = 2
HANDLE_AUTO_CLAMPED = 4

# Every per-key field worth copying: (name, numpy dtype, values per key).
_KEY_FIELDS = (
    ("co", np.float32, 2),
    ("handle_left", np.float32, 2),
    ("handle_right", np.float32, 2),
    ("interpolation", np.int32, 1),
    ("type", np.int32, 1),
    ("handle_left_type", np.int32, 1),
    ("handle_right_type", np.int32, 1),
    ("easing", np.int32, 1),
    ("back", np.float32, 1),
    ("amplitude", np.float32, 1),
    ("period", np.float32, 1),
)
_CURVE_FIELDS = ("extrapolation", "mute", "hide", "lock", "color_mode", "color", "auto_smoothing")


def shape_key_data_path(key_name: str) -> str:
    return f'key_blocks["{bpy.utils.escape_identifier(key_name)}"].value'


def pose_bone_data_path(bone_name: str, prop: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].{prop}'


def key_field(fcurve: bpy.types.FCurve, name: str, dtype=np.float32, width: int = 1) -> np.ndarray:
    """One per-key field of all keys, shape (n,) or (n, width)."""
    n = len(fcurve.keyframe_points)
    out = np.empty(n * width, dtype)
    fcurve.keyframe_points.foreach_get(name, out)
    return out.reshape(n, width) if width > 1 else out


def write_keys(fcurve: bpy.types.FCurve, frames: np.ndarray, values: np.ndarray, key_types: np.ndarray) -> None:
    """Fill an empty f-curve with Bezier keys (auto-clamped handles) of the given types."""
    n = len(frames)
    points = fcurve.keyframe_points
    points.add(n)
    co = np.empty((n, 2), np.float32)
    co[:, 0], co[:, 1] = frames, values
    points.foreach_set("co", co.ravel())
    points.foreach_set("interpolation", np.full(n, INTERPOLATION_BEZIER, np.int32))
    points.foreach_set("handle_left_type", np.full(n, HANDLE_AUTO_CLAMPED, np.int32))
    points.foreach_set("handle_right_type", np.full(n, HANDLE_AUTO_CLAMPED, np.int32))
    points.foreach_set("type", np.asarray(key_types, np.int32))
    fcurve.update()  # computes the auto-clamped handles


def copy_fcurve(source: bpy.types.FCurve, channelbag) -> bpy.types.FCurve:
    """A copy of `source` (keys, curve settings, modifiers) in another channelbag."""
    group_name = source.group.name if source.group else None
    target = action_compat.new_fcurve(channelbag, source.data_path, source.array_index, group_name)
    n = len(source.keyframe_points)
    target.keyframe_points.add(n)
    for name, dtype, width in _KEY_FIELDS:
        target.keyframe_points.foreach_set(name, key_field(source, name, dtype, width).ravel())
    for name in _CURVE_FIELDS:
        setattr(target, name, getattr(source, name))
    for modifier in source.modifiers:
        _copy_rna_values(modifier, target.modifiers.new(modifier.type))
    return target


def _copy_rna_values(source, target) -> None:
    """Copy the editable plain properties (and an Envelope's control points) between modifiers.

    RNA lists properties in declaration order, which sets a Generator's order before its
    coefficients, as the coefficient array's length requires.
    """
    for prop in source.bl_rna.properties:
        if not prop.is_readonly and prop.type not in {"POINTER", "COLLECTION"} and prop.identifier != "rna_type":
            setattr(target, prop.identifier, getattr(source, prop.identifier))
    if source.type == "ENVELOPE":
        for point in source.control_points:
            copied = target.control_points.add(point.frame)
            copied.min, copied.max = point.min, point.max


def sample_fcurve(fcurve: bpy.types.FCurve | None, frames: np.ndarray, static_value: float) -> np.ndarray:
    """The curve's value at each integer scene frame in `frames`, as Blender evaluates it.

    Frames that carry a key read the key value directly (a curve without modifiers passes
    through its keys); only the remaining frames call fcurve.evaluate. A missing, muted or
    empty curve leaves the property at `static_value`.
    """
    out = np.full(len(frames), static_value, np.float64)
    if fcurve is None or fcurve.mute or len(fcurve.keyframe_points) == 0:
        return out
    unresolved = np.ones(len(frames), bool)
    if len(fcurve.modifiers) == 0:
        co = key_field(fcurve, "co", np.float32, 2)
        position = np.clip(np.searchsorted(co[:, 0], frames), 0, len(co) - 1)
        on_key = co[position, 0] == frames
        out[on_key] = co[position[on_key], 1]
        unresolved = ~on_key
    evaluate = fcurve.evaluate
    for i in np.flatnonzero(unresolved):
        out[i] = evaluate(float(frames[i]))
    return out


def nearest_frame(frames: np.ndarray) -> np.ndarray:
    """Round key frames to the nearest scene frame, halves upwards (frame 10.5 -> 11)."""
    return np.floor(np.asarray(frames, np.float64) + 0.5).astype(np.int64)
