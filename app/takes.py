"""The scene's takes as the Takes list and the take operators see them: find one by name, the
one a character plays, make one active, and what Regenerate Range starts from."""
from __future__ import annotations

import bpy

from ..bridge.binding import Binding, bind_character
from ..bridge.takes import TAKE_PROPERTY, activate_take, active_take, check_local, delete_take, is_take
from ..bridge.takes import list_takes, rename_take, take_metadata, take_record
from ..engine.core.channels import ChannelLayout
from ..engine.core.errors import UserError
from ..engine.core.frame_range import FrameRange
from .scene import character_object, settings_of

__all__ = ["activate_take_named", "assigned_take", "delete_take_of_scene", "find_take", "list_takes",
           "rename_take", "source_take", "take_binding", "take_metadata", "take_named_or_active", "take_record",
           "take_span"]

def take_span(action: bpy.types.Action) -> FrameRange:
    """The scene frames a take covers."""
    return take_record(action).span()


def take_binding(action: bpy.types.Action, scene: bpy.types.Scene) -> Binding:
    """A binding made from what the take recorded: its shape keys, armature and channel layout."""
    pointers = action[TAKE_PROPERTY]  # the shape keys and armature themselves (a record holds their names)
    key = pointers.get("key")
    if key is None:
        raise UserError(f"The character of take '{action.name}' no longer exists.")
    preferred = settings_of(scene).character
    candidates = ([preferred] if preferred is not None else []) + list(bpy.data.objects)
    mesh = next((obj for obj in candidates if obj.type == 'MESH' and obj.data.shape_keys == key), None)
    if mesh is None:
        raise UserError(f"No object uses the shape keys of take '{action.name}' any more.")
    record = take_record(action)
    return bind_character(mesh, ChannelLayout(record.layout_kind, record.layout), pointers.get("armature"))


def assigned_take(mesh: bpy.types.Object | None) -> bpy.types.Action | None:
    """The take assigned to the mesh's shape keys, or None (no take, or an action of the animator's)."""
    key = mesh.data.shape_keys if mesh is not None and mesh.type == 'MESH' else None
    action = key.animation_data.action if key is not None and key.animation_data is not None else None
    return action if is_take(action) else None


def find_take(name: str) -> bpy.types.Action:
    action = bpy.data.actions.get(name)
    if action is None or not is_take(action):
        raise UserError(f"There is no 3DiFACE take named '{name}'.")
    return action


def activate_take_named(scene: bpy.types.Scene, name: str) -> bpy.types.Action:
    action = find_take(name)
    activate_take(take_binding(action, scene), action)
    return action


def source_take(scene: bpy.types.Scene, binding: Binding) -> bpy.types.Action:
    """The take that Regenerate Range starts from: the character's active take."""
    action = active_take(binding)
    if action is None:
        raise UserError(f"'{binding.mesh_obj.name}' has no active take: generate one first (or activate one in the Takes list).")
    return action


def take_named_or_active(context: bpy.types.Context, name: str) -> bpy.types.Action:
    """The take called `name`; with no name, the one the character plays."""
    if name:
        return find_take(name)
    mesh = character_object(context.scene, context.view_layer)
    action = assigned_take(mesh)
    if action is None:
        raise UserError(f"'{mesh.name}' has no active take.")
    return action


def delete_take_of_scene(scene: bpy.types.Scene, action: bpy.types.Action) -> None:
    """Delete a take; the character gets back what it played before when the take was active."""
    check_local(action, "deleted")  # before the binding: a linked take's character is not in this file
    delete_take(take_binding(action, scene), action)
