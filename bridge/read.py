"""Reading the character's current animation and the animator's keys as plain arrays.

Everything here is on the scene frame grid frame_start..frame_end (integers, both ends
included); the engine converts to its own 30 fps grid. Values are read from the actions
assigned to the shape-key datablock and the armature (NLA tracks and drivers are not
evaluated). A channel without an f-curve holds its current property value on every frame.

Editing semantics (DESIGN.md): for a regeneration of [range_a, range_b], frames outside the
range are known; inside it, every key of the animator's is a constraint: a key not typed
GENERATED, or a generated key whose value or frame they changed (Blender keeps the GENERATED
type when a key is keyed again, see generated.py). Face constraints are per channel, head
constraints per frame (a key on any neck rotation curve constrains the whole rotation). A FLAME
layout's jaw channels are read from the jaw bone and constrained like the neck: a key on any
jaw rotation curve constrains all three jaw channels on that frame.
A key at a fractional frame constrains the nearest scene frame (halves round up), with the
value the animation has at that frame. Keys are read back into channels through the binding's
key mapping (KeyMapping.read_back): exactly where the mapping is invertible; a channel that
shares its key with others is known only where the keyed keys determine it, else generated.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..engine.core.errors import UserError
from ..engine.core.motion import Constraints, Motion
from . import action_compat, fcurve_io, generated, rotations
from .binding import Binding


def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


def frame_grid(frame_start: int, frame_end: int) -> np.ndarray:
    if frame_end < frame_start:
        raise ValueError(f"empty frame range {frame_start}..{frame_end}")
    return np.arange(int(frame_start), int(frame_end) + 1, dtype=np.int64)


def _key_curves(binding: Binding) -> dict[str, bpy.types.FCurve | None]:
    """Shape key name -> its f-curve (or None) in the face mesh's animation, for every mapped key."""
    curves = action_compat.fcurves_by_target(action_compat.assigned_channelbag(binding.key))
    names = [a for a in binding.mapping.addresses() if a in binding.key.key_blocks]
    return {name: curves.get((fcurve_io.shape_key_data_path(name), 0)) for name in names}


def _bone_target_curves(binding: Binding) -> list[tuple[str, bpy.types.FCurve | None, float]]:
    """(address, Euler curve or None, the bone's current angle) for the mapping's bone targets."""
    if not binding.bone_targets:
        return []
    curves = action_compat.fcurves_by_target(action_compat.assigned_channelbag(binding.armature_obj))
    return [(address, curves.get((fcurve_io.pose_bone_data_path(bone, "rotation_euler"), index)),
             binding.armature_obj.pose.bones[bone].rotation_euler[index])
            for bone, index, address in binding.bone_targets]


def face_curves(binding: Binding) -> list[tuple[int, bpy.types.FCurve | None]]:
    """(layout column, f-curve or None) for each bound face channel in the active animation."""
    curves = action_compat.fcurves_by_target(action_compat.assigned_channelbag(binding.key))
    return [(column, curves.get((fcurve_io.shape_key_data_path(name), 0))) for column, name in binding.mapped_face]


def bone_rotation_curves(binding: Binding, bone: str, mode: str) -> list[bpy.types.FCurve | None]:
    """A bone's rotation curves for rotation mode `mode` (None where a curve is missing)."""
    curves = action_compat.fcurves_by_target(action_compat.assigned_channelbag(binding.armature_obj))
    prop, width = rotations.pose_property(mode)
    path = fcurve_io.pose_bone_data_path(bone, prop)
    return [curves.get((path, index)) for index in range(width)]


def neck_curves(binding: Binding) -> list[bpy.types.FCurve | None]:
    """The neck bone's rotation curves for its rotation mode (None where a curve is missing)."""
    return bone_rotation_curves(binding, binding.neck_bone, binding.rotation_mode) if binding.has_head else []


def jaw_curves(binding: Binding) -> list[bpy.types.FCurve | None]:
    """The jaw bone's rotation curves for its rotation mode (empty when no jaw is bound)."""
    return bone_rotation_curves(binding, binding.jaw_bone, binding.jaw_rotation_mode) if binding.has_jaw else []


def _bone_axis_angle(binding: Binding, bone: str, mode: str, frames: np.ndarray) -> np.ndarray:
    """(T, 3) axis-angle rotation of a pose bone on every frame (its static value where unkeyed)."""
    prop, _ = rotations.pose_property(mode)
    static = getattr(binding.armature_obj.pose.bones[bone], prop)
    values = np.stack([fcurve_io.sample_fcurve(fcurve, frames, static[index])
                       for index, fcurve in enumerate(bone_rotation_curves(binding, bone, mode))], axis=1)
    return rotations.mode_to_axis_angle(values, mode)


def read_motion(binding: Binding, frame_start: int, frame_end: int, *, scene: bpy.types.Scene | None = None) -> Motion:
    """The character's current animation on every scene frame of frame_start..frame_end.

    Unbound face channels read 0; without a neck bone the head reads 0 (no rotation). A bound
    jaw fills the layout's jaw channels (axis-angle in the jaw bone's rest frame).
    """
    scene = scene or bpy.context.scene
    frames = frame_grid(frame_start, frame_end)
    values = {name: fcurve_io.sample_fcurve(fcurve, frames, binding.key.key_blocks[name].value)
              for name, fcurve in _key_curves(binding).items()}
    values.update({address: fcurve_io.sample_fcurve(fcurve, frames, static)
                   for address, fcurve, static in _bone_target_curves(binding)})
    face, _ = binding.read_face(values, {}, len(frames))  # through the mapping: exact where invertible
    if binding.has_jaw:
        face[:, list(binding.jaw_columns)] = _bone_axis_angle(binding, binding.jaw_bone, binding.jaw_rotation_mode, frames)
    head = np.zeros((len(frames), 3), np.float32)
    if binding.has_head:
        head[:] = _bone_axis_angle(binding, binding.neck_bone, binding.rotation_mode, frames)
    return Motion(fps=scene_fps(scene), face=face, head=head)


def read_constraints(
    binding: Binding,
    frame_start: int,
    frame_end: int,
    range_a: int,
    range_b: int,
    *,
    scene: bpy.types.Scene | None = None,
) -> Constraints:
    """Known values for regenerating scene frames range_a..range_b (inclusive) of the clip.

    The arrays cover frame_start..frame_end. Unbound channels are never marked known.
    """
    frames = frame_grid(frame_start, frame_end)
    inside = (frames >= range_a) & (frames <= range_b)
    if range_b < range_a or not inside.any():
        raise UserError(f"The range {range_a}-{range_b} has no frames inside the clip's frames {frame_start}-{frame_end}.")
    motion = read_motion(binding, frame_start, frame_end, scene=scene)
    constraints = Constraints.empty(len(frames), len(binding.layout.face))
    constraints.face_values[:] = motion.face
    constraints.head_values[:] = motion.head

    face_record = generated.recorded_curves(action_compat.assigned_action(binding.key))
    values, masks = {}, {}
    for name, fcurve in _key_curves(binding).items():
        values[name] = fcurve_io.sample_fcurve(fcurve, frames, binding.key.key_blocks[name].value)
        masks[name] = ~inside
        masks[name][_keyed_positions(fcurve, face_record, frames, inside)] = True
    armature_record = generated.recorded_curves(
        action_compat.assigned_action(binding.armature_obj) if binding.drives_armature else None)
    for address, fcurve, static in _bone_target_curves(binding):
        values[address] = fcurve_io.sample_fcurve(fcurve, frames, static)
        masks[address] = ~inside
        masks[address][_keyed_positions(fcurve, armature_record, frames, inside)] = True
    face, known = binding.read_face(values, masks, len(frames))
    constraints.face_values[known] = face[known]
    constraints.face_mask[:] = known
    if binding.has_head:
        constraints.head_mask[~inside] = True
        for fcurve in neck_curves(binding):
            constraints.head_mask[_keyed_positions(fcurve, armature_record, frames, inside)] = True
    if binding.has_jaw:
        jaw_known = ~inside
        for fcurve in jaw_curves(binding):
            jaw_known[_keyed_positions(fcurve, armature_record, frames, inside)] = True
        constraints.face_mask[:, list(binding.jaw_columns)] = jaw_known[:, None]
    return constraints


def _keyed_positions(fcurve, record: generated.RecordedCurves, frames: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Grid positions inside the range that hold an animator key on `fcurve`."""
    key_frames, _ = generated.animator_keys(fcurve, record)
    position = key_frames - frames[0]
    position = position[(position >= 0) & (position < len(frames))]
    return position[inside[position]]
