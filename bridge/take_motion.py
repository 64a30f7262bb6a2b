"""A take's motion read without switching the character to it (the scene is left as it was)."""
from __future__ import annotations

import bpy

from ..engine.core.motion import Motion
from . import action_compat
from .binding import Binding
from .read import read_motion
from .takes import activate_take, take_record


def read_take_motion(binding: Binding, action: bpy.types.Action, *, scene: bpy.types.Scene | None = None) -> Motion:
    """The take's face and head on every scene frame it covers (read_motion reads what is
    assigned, so the take is assigned for the read and the previous actions and slots put back)."""
    blocks = [block for block in (binding.key, binding.armature_obj) if block is not None]
    before = [(block, block.animation_data.action if block.animation_data else None,
               block.animation_data.action_slot if block.animation_data else None,
               block.animation_data is not None) for block in blocks]
    span = take_record(action).span()
    try:
        activate_take(binding, action)
        return read_motion(binding, span.first, span.last, scene=scene)
    finally:
        for block, previous, slot, had_data in before:
            if had_data:
                action_compat.assign(block, previous, slot)
            elif block.animation_data is not None:
                block.animation_data_clear()
