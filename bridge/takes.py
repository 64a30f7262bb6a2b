"""Takes: each generated result is a new Action, switched on by assigning it; nothing else is touched.

A take has a KEY slot per shape-key datablock it drives (the face mesh's first, then the
character's other meshes that carry mapped keys: teeth, eyes, lashes) and, when the binding has a neck
or jaw bone, an OBJECT slot (the armature), in one layer with one keyframe strip. A FLAME
layout's jaw channels become the jaw bone's rotation curves in that slot. Bound channels get
one Bezier key (auto-clamped handles) per scene frame, typed GENERATED, and the generated
values are recorded on the action (generated.py) to recognise keys the animator edits later.
When the take is made from a parent take, the parent's animator keys become keys of type
KEYFRAME (or their own type) at their frame, so they stay constraints for the next regeneration.

Curves of the previously assigned actions that the binding does not drive (other shape keys,
other bones: body animation) are copied into the take unchanged, so switching to a take
changes the face and neck only. Face values go through the binding's key mapping
(Binding.key_values), so one channel may drive several keys and several channels one key.

Ownership rules:
- Existing actions are never modified or deleted. An action that a take replaces on the
  character gets use_fake_user, so it survives saving even with no other user.
- Takes carry use_fake_user too (inactive takes have no other user) and their metadata in the
  ID property action["threediface"]: the caller's settings (seed, guidance, model, ...) plus
  "created" (UTC ISO time, unless given), "serial" (creation order), "start_frame", "fps",
  "frames", "layout" (face channel names), and ID pointers "key",
  "armature", "parent", "replaced_key_action", "replaced_armature_action" (so the list survives
  renames and can be rebuilt from bpy.data.actions alone).
- delete_take only removes actions that carry that metadata; every mesh and the armature get back
  what the active take replaced: the action, and the values its curves hid where nothing animated
  them (static_pose.py), not the take's last frame.

Head convention: the neck rotation is an axis-angle vector in the neck bone's local (rest)
frame, i.e. the pose-bone rotation relative to the rest pose, converted to the bone's
rotation mode (see rotations.py).
"""
from __future__ import annotations

from datetime import datetime, timezone

import bpy
import numpy as np

from ..engine.core.errors import UserError
from ..engine.core.motion import Motion
from ..engine.rigs.mapping import BONE_AXES
from . import action_compat, fcurve_io, generated, rotations, static_pose
from .binding import Binding
from .character_mapping import store_mapping, stored_mapping
from .read import scene_fps
from .take_record import EXTRA_REPLACED, ID_POINTER_KEYS, RESERVED_KEYS, STATIC_POSE, TAKE_PROPERTY, TakeRecord

FACE_GROUP = "3DiFACE Face"
_ROTATION_PROPERTIES = ("rotation_quaternion", "rotation_axis_angle", "rotation_euler")


def is_take(action: bpy.types.Action | None) -> bool:
    return action is not None and TAKE_PROPERTY in action.keys()


def write_take(
    binding: Binding,
    motion: Motion,
    start_frame: float,
    name: str,
    metadata: dict,
    *,
    parent: bpy.types.Action | None = None,
    scene: bpy.types.Scene | None = None,
) -> bpy.types.Action:
    """Write `motion` (already at the scene frame rate) as a new take and make it active.

    Frame i of the motion lands on scene frame start_frame + i. `parent` is the take this one
    was regenerated from (its non-GENERATED keys keep their type); `metadata` holds the
    generation settings and must not use the bridge's reserved keys.
    """
    scene = scene or bpy.context.scene
    _check_motion(binding, motion, scene)
    reserved = [key for key in RESERVED_KEYS if key in metadata]
    if reserved:
        raise ValueError(f"metadata keys {reserved} are set by write_take itself")
    frames = start_frame + np.arange(motion.n_frames, dtype=np.float64)

    action = bpy.data.actions.new(name)
    action.use_fake_user = True
    try:
        parent_record = generated.recorded_curves(parent)
        values = binding.key_values(motion.face)
        key_slots = [action.slots.new(id_type="KEY", name=key.name) for key in binding.keys]
        written = []
        for key, slot in zip(binding.keys, key_slots):
            written += _write_face(key, values, frames, action, slot, parent, parent_record)
        written = list({(path, index): (path, index, v) for path, index, v in written}.values())  # meshes repeat names
        arm_slot = None
        if binding.drives_armature:
            arm_slot = action.slots.new(id_type="OBJECT", name=binding.armature_obj.name)
            written += _write_bones(binding, motion, frames, action, arm_slot, parent, parent_record)
        generated.record_generated(action, start_frame, written)
        action[TAKE_PROPERTY] = _take_info(binding, motion, start_frame, metadata, parent)
        blocks = list(zip(binding.keys, key_slots)) + ([(binding.armature_obj, arm_slot)] if arm_slot else [])
        action[TAKE_PROPERTY][STATIC_POSE] = static_pose.recorded_pose(action, blocks)
    except Exception:
        bpy.data.actions.remove(action)  # no half-written take is left behind
        raise
    _widen_sliders(binding, values)
    for key, slot in zip(binding.keys, key_slots):
        _switch(key, action, slot)
    if arm_slot is not None:
        _switch(binding.armature_obj, action, arm_slot)
    return action


def list_takes(key: bpy.types.Key) -> list[bpy.types.Action]:
    """The takes animating the shape keys `key`, oldest first."""
    takes = [a for a in bpy.data.actions if is_take(a) and a[TAKE_PROPERTY].get("key") == key]
    return sorted(takes, key=lambda a: a[TAKE_PROPERTY].get("serial", 0))


def active_take(binding: Binding) -> bpy.types.Action | None:
    """The take assigned to the character's shape keys, or None when none (or not a take) is."""
    action = action_compat.assigned_action(binding.key)
    return action if is_take(action) else None


def take_metadata(action: bpy.types.Action) -> dict:
    """A take's metadata as plain Python values; ID pointers become names (None when deleted)."""
    if not is_take(action):
        raise ValueError(f"action {action.name!r} is not a 3DiFACE take")
    info = action[TAKE_PROPERTY].to_dict()
    for key in ID_POINTER_KEYS:
        if key in info:
            info[key] = info[key].name if info[key] is not None else None
    if EXTRA_REPLACED in info:
        info[EXTRA_REPLACED] = {name: a.name for name, a in info[EXTRA_REPLACED].items() if a is not None}
    return info


def take_record(action: bpy.types.Action) -> TakeRecord:
    """A take's record (bridge/take_record.py)."""
    return TakeRecord.from_metadata(take_metadata(action))


def activate_take(binding: Binding, action: bpy.types.Action) -> None:
    """Assign `action` to the character (any action with suitable slots, not only takes).

    The armature keeps its current action when `action` has no slot for it.
    """
    key_slot = _slot_for(action, "KEY", binding.key)
    if key_slot is None:
        raise UserError(f"Action '{action.name}' has no shape-key animation for '{binding.mesh_obj.name}'.")
    _switch(binding.key, action, key_slot)
    for key in binding.keys[1:]:  # teeth, eyes: a take written before they were bound has no slot for them
        slot = _slot_for(action, "KEY", key, only_by_name=True)
        if slot is not None:
            _switch(key, action, slot)
    if binding.armature_obj is not None:
        arm_slot = _slot_for(action, "OBJECT", binding.armature_obj)
        if arm_slot is not None:
            _switch(binding.armature_obj, action, arm_slot)


def animates_head(binding: Binding, action: bpy.types.Action) -> bool:
    """Whether `action` holds the head's animation for the binding (a slot for its armature)."""
    return binding.has_head and _slot_for(action, "OBJECT", binding.armature_obj) is not None


def check_local(action: bpy.types.Action, verb: str) -> None:
    """UserError when `action` is linked from another .blend (its name and life belong to that file)."""
    if action.library is not None:
        raise UserError(f"The take '{action.name}' is linked from '{action.library.name}' and cannot be {verb} "
                        f"here; make it local or {verb.removesuffix('d')} it in its own file.")


def rename_take(action: bpy.types.Action, new_name: str) -> str:
    """Rename a take; returns the name Blender gave it (it appends .001 on clashes)."""
    if not is_take(action):
        raise UserError(f"'{action.name}' is not a 3DiFACE take, so it is not renamed here.")
    check_local(action, "renamed")
    action.name = new_name
    return action.name


def delete_take(binding: Binding, action: bpy.types.Action) -> None:
    """Delete a take; if it is active, the actions it replaced are assigned again."""
    if not is_take(action):
        raise UserError(f"'{action.name}' is not a 3DiFACE take, so it is left untouched.")
    check_local(action, "deleted")
    info = action[TAKE_PROPERTY]
    extra = info.get(EXTRA_REPLACED, {})
    replaced = [(binding.key, "KEY", info.get("replaced_key_action"))]
    replaced += [(key, "KEY", extra.get(key.name)) for key in binding.keys[1:]]
    if binding.armature_obj is not None:
        replaced.append((binding.armature_obj, "OBJECT", info.get("replaced_armature_action")))
    for id_block, id_type, previous in replaced:
        if action_compat.assigned_action(id_block) != action:
            continue
        slot = id_block.animation_data.action_slot
        action_compat.assign(id_block, previous, None if previous is None else _slot_for(previous, id_type, id_block))
        if slot is not None:
            static_pose.put_back(id_block, action, slot, info.get(STATIC_POSE))
    bpy.data.actions.remove(action)


def next_serials(count: int) -> range:
    """The serial numbers the next `count` takes get (creation order, over every take of the file)."""
    first = 1 + max((a[TAKE_PROPERTY].get("serial", 0) for a in bpy.data.actions if is_take(a)), default=0)
    return range(first, first + count)


def commit_takes(binding: Binding, motions: list[Motion], start_frame: float, names: list[str],
                 metadatas: list[dict], *, parent: bpy.types.Action | None = None,
                 scene: bpy.types.Scene | None = None) -> list[bpy.types.Action]:
    """Write a run's takes all or nothing: on any error the takes written so far are removed and
    the character gets back its actions and slider ranges; then the first take is made active."""
    before = _assignments(binding)
    sliders = [(block, block.slider_min, block.slider_max) for key in binding.keys for block in key.key_blocks]
    written = []
    try:
        for motion, name, metadata in zip(motions, names, metadatas):
            written.append(write_take(binding, motion, start_frame, name, metadata, parent=parent, scene=scene))
            # Every take replaces what was there before the run, not the take written just now.
            _restore(before, fake_users=False)
    except Exception:
        for action in written:
            bpy.data.actions.remove(action)
        _restore(before, fake_users=True)
        for block, low, high in sliders:
            block.slider_min, block.slider_max = low, high
        raise
    activate_take(binding, written[0])
    if stored_mapping(binding.mesh_obj) is None and binding.layout.kind == "arkit":
        store_mapping(binding.mesh_obj, binding.mapping)  # the character keeps the mapping its takes use
    return written


def _assignments(binding: Binding) -> list[tuple]:
    blocks = list(binding.keys) + ([binding.armature_obj] if binding.drives_armature else [])
    state = []
    for block in blocks:
        anim = block.animation_data
        action = anim.action if anim is not None else None
        state.append((block, action, anim.action_slot if anim is not None else None,
                      action.use_fake_user if action is not None else None))
    return state


def _restore(assignments: list[tuple], *, fake_users: bool) -> None:
    for block, action, slot, fake_user in assignments:
        if block.animation_data is not None or action is not None:
            action_compat.assign(block, action, slot)
        if fake_users and action is not None:
            action.use_fake_user = fake_user


def _take_info(binding: Binding, motion: Motion, start_frame: float, metadata: dict, parent) -> dict:
    # numpy scalars (a seed from a generator, say) are not valid ID property values.
    info = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in metadata.items() if v is not None}
    info.setdefault("created", datetime.now(timezone.utc).isoformat(timespec="seconds"))
    info.update(
        serial=next_serials(1)[0],
        start_frame=float(start_frame),
        fps=float(motion.fps),
        frames=motion.n_frames,
        layout=list(binding.layout.face),
        key=binding.key,
    )
    pointers = {
        "replaced_key_action": action_compat.assigned_action(binding.key),
        "parent": parent,
    }
    if binding.drives_armature:
        pointers["armature"] = binding.armature_obj
        pointers["replaced_armature_action"] = action_compat.assigned_action(binding.armature_obj)
    info.update({k: v for k, v in pointers.items() if v is not None})  # ID properties cannot hold None
    replaced = {key.name: action_compat.assigned_action(key) for key in binding.keys[1:]}
    info[EXTRA_REPLACED] = {name: a for name, a in replaced.items() if a is not None}
    return info


def _check_motion(binding: Binding, motion: Motion, scene: bpy.types.Scene) -> None:
    n_face = len(binding.layout.face)
    if motion.face.shape != (motion.n_frames, n_face) or motion.head.shape != (motion.n_frames, 3):
        raise ValueError(f"motion arrays {motion.face.shape}/{motion.head.shape} do not fit the layout ({n_face} face channels + 3 head)")
    if motion.n_frames == 0:
        raise ValueError("motion has no frames")
    if not (np.isfinite(motion.face).all() and np.isfinite(motion.head).all()):
        raise ValueError("motion contains NaN or infinite values")
    if abs(motion.fps - scene_fps(scene)) > 1e-4 * scene_fps(scene):
        raise ValueError(f"motion is at {motion.fps} fps but the scene runs at {scene_fps(scene)} fps: resample it first")


def _slot_for(action: bpy.types.Action, id_type: str, id_block, *, only_by_name: bool = False) -> bpy.types.ActionSlot | None:
    """The slot of `action` meant for `id_block`: same identifier, else the only slot of that type."""
    candidates = [slot for slot in action.slots if slot.target_id_type in (id_type, "UNSPECIFIED")]
    for slot in candidates:
        if slot.identifier == id_type[:2] + id_block.name:
            return slot
    return candidates[0] if len(candidates) == 1 and not only_by_name else None


def _switch(id_block, action: bpy.types.Action, slot: bpy.types.ActionSlot) -> None:
    """Assign a take; the action it replaces keeps a fake user so it is never lost on save."""
    previous = action_compat.assigned_action(id_block)
    if previous is not None and previous != action and previous.library is None:
        previous.use_fake_user = True
    action_compat.assign(id_block, action, slot)


def _carried_key_types(parent_curves: dict, parent_record, target: tuple[str, int], frames: np.ndarray) -> np.ndarray:
    """GENERATED everywhere, except where the parent curve had an animator key."""
    key_types = np.full(len(frames), fcurve_io.KEY_TYPE_GENERATED, np.int32)
    own_frames, own_types = generated.animator_keys(parent_curves.get(target), parent_record)
    index = own_frames - fcurve_io.nearest_frame(frames[:1])[0]
    inside = (index >= 0) & (index < len(frames))
    key_types[index[inside]] = own_types[inside]
    return key_types


def _parent_curves(parent: bpy.types.Action | None, id_type: str, id_block) -> dict:
    if parent is None:
        return {}
    return action_compat.fcurves_by_target(action_compat.channelbag_for_slot(parent, _slot_for(parent, id_type, id_block)))


def _carry_unbound_curves(id_block, channelbag, bound: set[tuple[str, int]], skip_paths: set[str] = frozenset()) -> None:
    """Copy the curves of id_block's current animation that the take does not drive."""
    for fcurve in action_compat.fcurves_by_target(action_compat.assigned_channelbag(id_block)).values():
        if (fcurve.data_path, fcurve.array_index) not in bound and fcurve.data_path not in skip_paths:
            fcurve_io.copy_fcurve(fcurve, channelbag)


def _write_face(key, values: dict, frames, action, slot, parent, parent_record) -> list:
    """Write the curves of the keys `key` has among `values` (name -> values); returns
    (data_path, index, values) of each for the record."""
    channelbag = action_compat.new_keyframe_channelbag(action, slot)
    parent_curves = _parent_curves(parent, "KEY", key)
    written = []
    for key_name, key_values in values.items():
        if key_name not in key.key_blocks:
            continue
        path = fcurve_io.shape_key_data_path(key_name)
        fcurve = action_compat.new_fcurve(channelbag, path, 0, FACE_GROUP)
        key_types = _carried_key_types(parent_curves, parent_record, (path, 0), frames)
        fcurve_io.write_keys(fcurve, frames, key_values, key_types)
        written.append((path, 0, key_values))
    _carry_unbound_curves(key, channelbag, {(path, index) for path, index, _ in written})
    return written


def _write_bones(binding, motion, frames, action, slot, parent, parent_record) -> list:
    """Write the neck (head channels) and jaw (FLAME jaw channels) rotation curves that the
    binding drives; returns (data_path, index, values) of each for the record."""
    channelbag = action_compat.new_keyframe_channelbag(action, slot)
    parent_curves = _parent_curves(parent, "OBJECT", binding.armature_obj)
    bones = []
    if binding.has_head:
        bones.append((binding.neck_bone, binding.rotation_mode, motion.head))
    if binding.has_jaw:
        bones.append((binding.jaw_bone, binding.jaw_rotation_mode, motion.face[:, list(binding.jaw_columns)]))
    written = []
    for bone, mode, axis_angles in bones:
        prop, width = rotations.pose_property(mode)
        path = fcurve_io.pose_bone_data_path(bone, prop)
        # float32 first: the record must hold exactly the values the keys store.
        values = rotations.axis_angle_to_mode(axis_angles, mode).astype(np.float32)
        if parent is not None:
            _keep_parent_rotations(values, axis_angles, parent_curves, path, mode, frames,
                                   getattr(binding.armature_obj.pose.bones[bone], prop))
        for index in range(width):
            fcurve = action_compat.new_fcurve(channelbag, path, index, bone)
            key_types = _carried_key_types(parent_curves, parent_record, (path, index), frames)
            fcurve_io.write_keys(fcurve, frames, values[:, index], key_types)
            written.append((path, index, values[:, index]))
    for address, angles in binding.bone_values(motion.face).items():  # the mapping's bone targets (a jaw)
        bone, axis = address.rsplit(":", 1)
        path, index = fcurve_io.pose_bone_data_path(bone, "rotation_euler"), BONE_AXES.index(axis)
        fcurve = action_compat.new_fcurve(channelbag, path, index, bone)
        fcurve_io.write_keys(fcurve, frames, angles, _carried_key_types(parent_curves, parent_record, (path, index), frames))
        written.append((path, index, angles))
    # The take owns these bones' rotations outright: curves for their other rotation modes are dropped.
    rotation_paths = {fcurve_io.pose_bone_data_path(bone, p) for bone, _, _ in bones for p in _ROTATION_PROPERTIES}
    _carry_unbound_curves(binding.armature_obj, channelbag, {(path, index) for path, index, _ in written}, rotation_paths)
    return written


def _keep_parent_rotations(values, axis_angles, parent_curves, path, mode, frames, static) -> None:
    """Frames whose rotation is exactly what reading the parent gives keep the parent's stored keys.

    The engine returns known frames bit-exact as axis-angle vectors, but converting them back to
    the bone's mode can move a float32 value by a unit in the last place; regenerated takes must
    reproduce the frames outside the range exactly.
    """
    parent_values = np.stack([fcurve_io.sample_fcurve(parent_curves.get((path, index)), frames, static[index])
                              for index in range(values.shape[1])], axis=1)
    unchanged = (rotations.mode_to_axis_angle(parent_values, mode).astype(np.float32) == axis_angles).all(axis=1)
    values[unchanged] = parent_values[unchanged].astype(np.float32)


def _widen_sliders(binding: Binding, values: dict) -> None:
    """Widen (never narrow) slider ranges so that no written value gets clamped.

    Blender caps slider ranges at -10..10, so values beyond that still clamp on playback.
    """
    for key in binding.keys:
        for key_name, key_values in values.items():
            block = key.key_blocks.get(key_name)
            if block is None:
                continue
            low, high = float(key_values.min()), float(key_values.max())
            if low < block.slider_min:
                block.slider_min = low
            if high > block.slider_max:
                block.slider_max = high
