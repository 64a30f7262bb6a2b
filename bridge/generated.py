"""Telling the animator's keys from generated ones, including generated keys they re-keyed.

A take has a key on every frame, typed GENERATED. Blender keeps a key's type when it is keyed
again (keyframe_insert on an existing key only moves its value: animrig's
replace_bezt_keyframe_ypos; checked in 4.5 and 5.0), and dragging a key in the Graph Editor
or Dope Sheet keeps it too. So the type alone misses most edits. Each take therefore records
the values it generated, per curve, and a key counts as the animator's when
  - its type is not GENERATED (new keys, keys set to another type with R in the Dope Sheet), or
  - its value differs from what the take generated at that frame (re-keyed or dragged), or
  - it no longer sits on one of the take's frames (moved in time).
Re-keying a generated key without changing its value leaves no trace; setting its type
(Dope Sheet > Keyframe Type) is the way to pin such a key.
"""
from __future__ import annotations

import bpy
import numpy as np

from . import fcurve_io

GENERATED_PROPERTY = "threediface_generated"
# Re-keying moves a value by old + (new - old) in float32, a rounding of at most one step of
# float32 at that size; so a change within two such steps is no edit, and anything more is one.
# (A fixed tolerance hid real edits near 0, where the sampler's range bound puts many values.)
VALUE_TOLERANCE_ULPS = 2
_FRAME_TOLERANCE = 1e-3

RecordedCurves = dict[tuple[str, int], tuple[float, np.ndarray]]


def record_generated(action: bpy.types.Action, start_frame: float, curves: list[tuple[str, int, np.ndarray]]) -> None:
    """Remember the values a take generated: (data_path, array_index, values at start_frame + i)."""
    action[GENERATED_PROPERTY] = {
        "start_frame": float(start_frame),
        "curves": {
            f"c{i}": {"data_path": path, "index": index, "values": np.ascontiguousarray(values, np.float32)}
            for i, (path, index, values) in enumerate(curves)
        },
    }


def recorded_curves(action: bpy.types.Action | None) -> RecordedCurves:
    """(data_path, index) -> (start frame, generated values) for a take; empty for other actions."""
    if action is None or GENERATED_PROPERTY not in action.keys():
        return {}
    record = action[GENERATED_PROPERTY]
    start = float(record["start_frame"])
    return {
        (curve["data_path"], int(curve["index"])): (start, np.asarray(curve["values"], np.float32))
        for curve in record["curves"].values()
    }


def animator_keys(fcurve: bpy.types.FCurve | None, recorded: RecordedCurves) -> tuple[np.ndarray, np.ndarray]:
    """(nearest scene frames, key types) of the animator's keys on `fcurve`.

    Generated keys that were edited report the type KEYFRAME.
    """
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return np.empty(0, np.int64), np.empty(0, np.int32)
    types = fcurve_io.key_field(fcurve, "type", np.int32)
    co = fcurve_io.key_field(fcurve, "co", np.float32, 2)
    generated = types == fcurve_io.KEY_TYPE_GENERATED
    record = recorded.get((fcurve.data_path, fcurve.array_index))
    if record is not None:
        start, values = record
        offset = co[:, 0] - start
        position = np.floor(offset + 0.5).astype(np.int64)
        on_take_frame = (np.abs(offset - position) < _FRAME_TOLERANCE) & (position >= 0) & (position < len(values))
        unchanged = np.zeros(len(co), bool)
        keyed, made = co[on_take_frame, 1], values[position[on_take_frame]]
        step = np.spacing(np.maximum(np.abs(keyed), np.abs(made)).astype(np.float32))
        unchanged[on_take_frame] = np.abs(keyed - made) <= VALUE_TOLERANCE_ULPS * step
        generated &= unchanged
    own = ~generated
    own_types = np.where(types[own] == fcurve_io.KEY_TYPE_GENERATED, fcurve_io.KEY_TYPE_KEYFRAME, types[own])
    return fcurve_io.nearest_frame(co[own, 0]), own_types.astype(np.int32)
