"""From the scene's 3DiFACE settings to what the bridge and the engine need.

Shared by the operators, the panels and the batch command, so all of them resolve the
character, the audio and the frame ranges by the same rules:

- Character: Scene.threediface.character, else the active object when it is a mesh with shape
  keys (or an active armature's first such child mesh). A vertex-space model binds to a FLAME
  head through the head's FLAME layout (bridge.binding.binding_layout).
- Audio: a sound strip plays sample 0 of its file at scene frame
  `strip.frame_start + strip.sound_offset * fps` (bridge/audio_strip.py) and only on the frames
  the strip plays; a plain file starts at the scene's start frame (frame_start).
- The clip: the scene frames whose time lies inside the audio, frame f at audio time
  (f - audio_start_frame) / fps. Generate covers the whole clip, or its part inside the scene's
  preview range when that is on. Regenerate Range works on the active take's frames and remakes
  the preview range when on, else the Range Start/End fields.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import bpy
import numpy as np

from . import models_registry
from .bridge import audio_strip
from .bridge.binding import Binding, bind_character, binding_layout
from .bridge.takes import TAKE_PROPERTY, activate_take, active_take, is_take, take_metadata
from .engine.channels import ChannelLayout
from .engine.errors import UserError

_EPS = 1e-6


def settings_of(scene: bpy.types.Scene):
    return scene.threediface


def _child_character(armature: bpy.types.Object) -> bpy.types.Object | None:
    meshes = [child for child in armature.children if child.type == 'MESH' and child.data.shape_keys is not None]
    return min(meshes, key=lambda obj: obj.name) if meshes else None


def character_object(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer | None = None,
                     *, required: bool = True) -> bpy.types.Object | None:
    """The mesh the settings name, else the active one (see the module docstring)."""
    chosen = settings_of(scene).character
    if chosen is not None:
        return chosen
    if view_layer is None:
        view_layer = bpy.context.view_layer if bpy.context.scene == scene else scene.view_layers[0]
    active = view_layer.objects.active
    if active is not None and active.type == 'MESH' and active.data.shape_keys is not None:
        return active
    if active is not None and active.type == 'ARMATURE' and _child_character(active) is not None:
        return _child_character(active)
    if required:
        raise UserError("Choose the character in the Character panel (a mesh with shape keys), or make it the active object.")
    return None


def chosen_model(scene: bpy.types.Scene) -> models_registry.InstalledModel:
    return models_registry.find_model(settings_of(scene).model_id)


def character_binding(scene: bpy.types.Scene, layout: ChannelLayout,
                      view_layer: bpy.types.ViewLayer | None = None) -> Binding:
    """A fresh binding of `layout` to the character (bindings go stale on undo and file loads); a
    vertex-space model's binds the FLAME head it drives through the fit (binding_layout)."""
    mesh = character_object(scene, view_layer)
    return bind_character(mesh, binding_layout(mesh, layout), settings_of(scene).armature)


# --- Audio --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AudioPlacement:
    path: str
    start_frame: float  # scene frame where the file's first sample plays
    play_first: int | None  # a strip plays frames play_first..play_last only
    play_last: int | None
    label: str  # for messages and take metadata


def audio_placement(scene: bpy.types.Scene) -> AudioPlacement:
    """Where the speech comes from and where it sits on the scene's frames."""
    settings = settings_of(scene)
    if settings.audio_source == 'FILE':
        if not settings.audio_file:
            raise UserError("Choose an audio file in the Audio panel.")
        path = audio_strip.checked_audio_file(settings.audio_file)
        return AudioPlacement(path, float(scene.frame_start), None, None, os.path.basename(path))
    strips = audio_strip.sound_strips(scene)
    if settings.sound_strip:
        info = next((strip for strip in strips if strip.name == settings.sound_strip), None)
        if info is None:
            raise UserError(f"The scene has no sound strip named '{settings.sound_strip}'.")
    else:
        info = audio_strip.pick_sound_strip(scene)
        if info is None:
            raise UserError("The scene has no unmuted sound strip: add the audio file as a strip in the Audio panel.")
    if not os.path.isfile(info.filepath):
        if info.is_packed:
            raise UserError(f"The audio of strip '{info.name}' is packed into the .blend: unpack it "
                            "(File > External Data > Unpack Resources) so it can be read.")
        raise UserError(f"The audio file of strip '{info.name}' ({info.filepath}) does not exist.")
    return AudioPlacement(info.filepath, info.audio_start_frame, info.frame_final_start,
                          info.frame_final_end - 1, f"strip '{info.name}'")


def audio_frames(placement: AudioPlacement, n_samples: int, sample_rate: float, fps: float) -> tuple[int, int]:
    """First and last scene frame (inclusive) that the audio covers and plays on."""
    first = math.ceil(placement.start_frame - _EPS)
    end = placement.start_frame + n_samples / sample_rate * fps  # time of the end, in frames
    last = max(first, math.ceil(end - _EPS) - 1)
    if placement.play_first is not None:
        first, last = max(first, placement.play_first), min(last, placement.play_last)
    if last < first:
        raise UserError(f"The audio of {placement.label} plays on no scene frame.")
    return first, last


def clip_samples(samples: np.ndarray, sample_rate: float, placement: AudioPlacement, clip_first: int,
                 fps: float) -> np.ndarray:
    """The samples from the time of scene frame `clip_first` on (silence before the audio starts)."""
    offset = round((clip_first - placement.start_frame) / fps * sample_rate)
    if offset >= 0:
        return samples[offset:]
    return np.concatenate([np.zeros(-offset, samples.dtype), samples])


# --- Frame ranges -------------------------------------------------------------------------------


def preview_range(scene: bpy.types.Scene) -> tuple[int, int] | None:
    if not scene.use_preview_range:
        return None
    return scene.frame_preview_start, scene.frame_preview_end


def regenerate_range(scene: bpy.types.Scene) -> tuple[int, int]:
    """The preview range when it is on, else the Range Start/End fields."""
    chosen = preview_range(scene)
    if chosen is None:
        settings = settings_of(scene)
        chosen = settings.range_start, settings.range_end
    if chosen[1] < chosen[0]:
        raise UserError(f"The range {chosen[0]}-{chosen[1]} ends before it starts.")
    return chosen


def intersect(span: tuple[int, int], window: tuple[int, int] | None, what: str) -> tuple[int, int]:
    if window is None:
        return span
    first, last = max(span[0], window[0]), min(span[1], window[1])
    if last < first:
        raise UserError(f"The {what} {window[0]}-{window[1]} does not overlap the clip's frames {span[0]}-{span[1]}.")
    return first, last


# --- Takes --------------------------------------------------------------------------------------


def takes_of_key(key: bpy.types.Key) -> list[bpy.types.Action]:
    """The takes animating `key`, oldest first (the same order as bridge.takes.list_takes)."""
    found = [action for action in bpy.data.actions if is_take(action) and action[TAKE_PROPERTY].get("key") == key]
    return sorted(found, key=lambda action: action[TAKE_PROPERTY].get("serial", 0))


def take_span(action: bpy.types.Action) -> tuple[int, int]:
    """The scene frames a take covers (first, last)."""
    info = take_metadata(action)
    first = round(info["start_frame"])
    return first, first + int(info["frames"]) - 1


def take_binding(action: bpy.types.Action, scene: bpy.types.Scene) -> Binding:
    """A binding made from what the take recorded: its shape keys, armature and channel layout."""
    record = action[TAKE_PROPERTY]
    key = record.get("key")
    if key is None:
        raise UserError(f"The character of take '{action.name}' no longer exists.")
    preferred = settings_of(scene).character
    candidates = ([preferred] if preferred is not None else []) + list(bpy.data.objects)
    mesh = next((obj for obj in candidates if obj.type == 'MESH' and obj.data.shape_keys == key), None)
    if mesh is None:
        raise UserError(f"No object uses the shape keys of take '{action.name}' any more.")
    layout = ChannelLayout(str(record.get("layout_kind", "arkit")), tuple(record["layout"]))
    return bind_character(mesh, layout, record.get("armature"))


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
