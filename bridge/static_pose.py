"""The values a take's curves hide where the character had no animation (no action, or one that
does not animate that key or bone): recorded when the take is written, put back when the active
take is deleted, so the animator's slider settings and the neck's rest rotation return instead of
the take's last evaluated frame (Blender keeps the last values animation gave a property).

The record is JSON in the take's "threediface" property: slot identifier -> [[data path, index,
value], ...]. It comes from a .blend, so only well-formed entries are used, and only for curves
the take itself has in that slot (what its animation already set while it was active).
"""
from __future__ import annotations

import json
import math

from . import action_compat


def recorded_pose(action, blocks_and_slots) -> str:
    """JSON of the current values under the take's curves that the blocks' own actions do not animate."""
    pose = {}
    for block, slot in blocks_and_slots:
        animated = set(action_compat.fcurves_by_target(action_compat.assigned_channelbag(block)))
        entries = []
        for target in action_compat.fcurves_by_target(action_compat.channelbag_for_slot(action, slot)):
            value = _value(block, *target)
            if target not in animated and value is not None:
                entries.append([*target, value])
        pose[slot.identifier] = entries
    return json.dumps(pose)


def put_back(block, action, slot, recorded: str | None) -> None:
    """Set the values recorded for `slot` of the take `action` on `block` again."""
    own = set(action_compat.fcurves_by_target(action_compat.channelbag_for_slot(action, slot)))
    for (path, index), value in _parsed(recorded).get(slot.identifier, {}).items():
        if (path, index) in own:
            _set(block, path, index, value)


def _parsed(recorded: str | None) -> dict[str, dict[tuple[str, int], float]]:
    try:
        pose = json.loads(recorded or "{}")
        return {str(slot): {(path, index): float(value) for path, index, value in entries
                            if isinstance(path, str) and type(index) is int and math.isfinite(float(value))}
                for slot, entries in pose.items()}
    except (TypeError, ValueError, AttributeError):  # a damaged or hand-made record: nothing to put back
        return {}


def _owner(block, path: str):
    owner_path, _, name = path.rpartition(".")
    return (block.path_resolve(owner_path) if owner_path else block), name


def _value(block, path: str, index: int) -> float | None:
    try:
        owner, name = _owner(block, path)
        value = getattr(owner, name)
        return float(value[index] if hasattr(value, "__len__") else value)
    except (AttributeError, ValueError, TypeError, IndexError, KeyError):  # a curve for a path the block lacks
        return None


def _set(block, path: str, index: int, value: float) -> None:
    try:
        owner, name = _owner(block, path)
        current = getattr(owner, name)
        if hasattr(current, "__len__"):
            current[index] = value  # a bone rotation: writes through to the pose bone
        else:
            setattr(owner, name, value)
    except (AttributeError, ValueError, TypeError, IndexError, KeyError):  # the block no longer has it
        pass
