"""The few places where Blender 4.5 and 5.0 differ in the slotted-action API.

Both versions store animation as Action -> layers -> keyframe strip -> one channelbag per slot.
Differences that matter here (checked against bpy 4.5.15 and 5.0.1):
- 4.5's `channelbag.fcurves.new()` has no `group_name` argument (5.0 added it); creating the
  group through `channelbag.groups` works in both, so this module always does that.
- 4.5 still has the legacy `Action.fcurves` proxy, 5.0 removed it: nothing here uses it.
- 4.5's bpy_extras.anim_utils lacks `animdata_get_channelbag_for_assigned_slot`.
"""
from __future__ import annotations

import bpy


def channelbag_for_slot(action: bpy.types.Action | None, slot: bpy.types.ActionSlot | None):
    """The channelbag holding `slot`'s f-curves in `action`, or None if it has none."""
    if action is None or slot is None:
        return None
    for layer in action.layers:
        for strip in layer.strips:
            if strip.type == "KEYFRAME":
                bag = strip.channelbag(slot)
                if bag is not None:
                    return bag
    return None


def assigned_action(id_block) -> bpy.types.Action | None:
    anim = id_block.animation_data
    return anim.action if anim is not None else None


def assigned_channelbag(id_block):
    """The channelbag of the action and slot assigned to `id_block`, or None."""
    anim = id_block.animation_data
    if anim is None:
        return None
    return channelbag_for_slot(anim.action, anim.action_slot)


def new_keyframe_channelbag(action: bpy.types.Action, slot: bpy.types.ActionSlot):
    """A channelbag for `slot` in the action's single keyframe strip (created when missing)."""
    if len(action.layers) == 0:
        action.layers.new("Layer").strips.new(type="KEYFRAME")
    return action.layers[0].strips[0].channelbag(slot, ensure=True)


def new_fcurve(channelbag, data_path: str, index: int, group_name: str | None):
    """A new f-curve in `channelbag`, placed in the group `group_name` (created when missing)."""
    fcurve = channelbag.fcurves.new(data_path, index=index)
    if group_name:
        fcurve.group = channelbag.groups.get(group_name) or channelbag.groups.new(group_name)
    return fcurve


def fcurves_by_target(channelbag) -> dict[tuple[str, int], bpy.types.FCurve]:
    """All f-curves of a channelbag keyed by (data_path, array_index): one scan, then O(1) look-ups."""
    if channelbag is None:
        return {}
    return {(fc.data_path, fc.array_index): fc for fc in channelbag.fcurves}


def assign(id_block, action: bpy.types.Action | None, slot: bpy.types.ActionSlot | None) -> None:
    """Make `action` (with `slot`) the active animation of `id_block`."""
    anim = id_block.animation_data or id_block.animation_data_create()
    anim.action = action
    # Without a slot Blender keeps the one it picked on assignment (by the last slot's name).
    if action is not None and slot is not None:
        anim.action_slot = slot
