"""Rig binding: which shape key and which bone each channel of a model's layout drives.

Face channels bind to shape keys of the mesh. A shape key matches a channel name when, in this
order of preference (the first tier with a match wins; within a tier, the first key in the list):
  1. the names are equal;
  2. they are equal ignoring case;
  3. they are equal after normalising both names:
     - a namespace prefix up to the last ".", ":" or "|" is dropped ("blendShape1.jawOpen",
       "head:jawOpen"), and so is a numbered prefix such as "A01_" or "A25_" (Character Creator);
     - case and the separators "_", "-", ".", " " are ignored ("Jaw_Open" = "jawOpen");
     - a side suffix is recognised in any of the styles "_L", ".L", "-L", " L", "_l", "L"
       straight after a lower-case letter or digit, "Left" likewise, "_Left", "_LEFT", "_left"
       (same for R / Right),
       so "mouthSmile_L", "mouthSmileLeft", "MouthSmile.L" and "A38_Mouth_Smile_Left" all match.
The reference key (usually "Basis") never binds.

The head channels (neck axis-angle rotation) bind to one pose bone of the armature. The armature
is the one passed in, else the object of the mesh's first Armature modifier, else the mesh's
parent when that is an armature. The neck bone is `neck_bone` when given, else the first bone
named (exactly, then ignoring case) one of NECK_BONE_NAMES, else the bone containing "neck"
(any case) that is closest to the root of the hierarchy.

FLAME layouts (engine.flame.layout) also carry the jaw rotation (jaw_rot_x/y/z): those channels
bind to the armature's jaw bone (found like the neck bone, among JAW_BONE_NAMES / "jaw"), never
to shape keys, and are written as that bone's rotation in its own rotation mode. FLAME heads
built by bridge/flame_head.py and by the official FLAME add-on (mesh FLAME-<gender>,
Exp1..ExpK keys, parented to an armature with bones root, neck, jaw, left_eye, right_eye) bind
this way with no settings; flame_head_mesh() finds the mesh when its armature is selected.
A vertex-space model (layout kind "vertex") binds to a FLAME head through the head's own FLAME
layout (binding_layout: Exp1..ExpK as far as the head has them, plus the jaw); generation fits
its vertex motion to that layout (engine/flame/drive.py). The report of a FLAME binding says
when Pose corrective keys follow no bone yet (an official add-on head): Generate and Regenerate
Range add the drivers when they write their takes (bridge/flame_rig.py).

Other layouts bind through a KeyMapping (engine/rigs/mapping.py): the one stored with the
character (bridge/character_mapping.py), else `auto_mapping` of the face mesh's keys (or the
preset asked for). One channel may drive several keys, several channels one key, with gains,
and viseme-only characters get their viseme keys from the retarget. Every other mesh of the
character that carries mapped keys (teeth, eyes, lashes) is written with the face: `keys`.
A bone target of a mapping (a jaw bone for a rig without a jaw key) drives one axis of that
bone's Euler rotation; bones in another rotation mode, missing bones and the neck bone itself
are skipped with a note. The neck bone is the mapping's `neck_bone` unless one is passed in.

A Binding holds live bpy references: make a new one per operation (undo and file loads
invalidate them).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from ..engine.core.channels import ChannelLayout
from ..engine.core.errors import UserError
from ..engine.flame.layout import JAW_CHANNELS, MAX_EXPRESSIONS, expression_name, flame_layout, jaw_columns
from ..engine.rigs.mapping import BONE_AXES, KeyMapping, Target, auto_mapping, meshes_driven, missing_lip_sync
from ..engine.rigs.names import JAW_BONE_NAMES, NECK_BONE_NAMES, bone_candidates, find_bone, match_shape_key
from .character_mapping import character_meshes, shape_key_names, stored_mapping
from .flame_rig import undriven_pose_keys
from .rotations import EULER_MODES


def find_armature(mesh_obj: bpy.types.Object) -> bpy.types.Object | None:
    """The armature deforming `mesh_obj`: its Armature modifier's object, else an armature parent."""
    for modifier in mesh_obj.modifiers:
        if modifier.type == "ARMATURE" and modifier.object is not None and modifier.object.type == "ARMATURE":
            return modifier.object
    parent = mesh_obj.parent
    return parent if parent is not None and parent.type == "ARMATURE" else None


def _find_bone(armature_obj: bpy.types.Object, known_names: tuple[str, ...], word: str) -> str | None:
    """A known name (exactly, then ignoring case), else the bone containing `word` nearest the root."""
    bones = armature_obj.data.bones
    return find_bone([bone.name for bone in bones], [len(bone.parent_recursive) for bone in bones], known_names, word)


def find_neck_bone(armature_obj: bpy.types.Object) -> str | None:
    """The name of the armature's neck bone, or None (search order in the module docstring)."""
    return _find_bone(armature_obj, NECK_BONE_NAMES, "neck")


def find_jaw_bone(armature_obj: bpy.types.Object) -> str | None:
    """The name of the armature's jaw bone, or None (searched like the neck bone)."""
    return _find_bone(armature_obj, JAW_BONE_NAMES, "jaw")


def flame_head_mesh(obj: bpy.types.Object | None) -> bpy.types.Object | None:
    """The FLAME head mesh for a selected mesh or armature: a mesh with an Exp1 shape key whose
    armature has a jaw bone (ours and the official add-on's); None when `obj` is neither."""
    if obj is None:
        return None
    candidates = [obj] if obj.type == "MESH" else list(obj.children) if obj.type == "ARMATURE" else []
    for mesh_obj in candidates:
        key = mesh_obj.data.shape_keys if mesh_obj.type == "MESH" else None
        armature = find_armature(mesh_obj) if key is not None else None
        if armature is not None and expression_name(0) in key.key_blocks and find_jaw_bone(armature) is not None:
            return mesh_obj
    return None


def binding_layout(mesh_obj: bpy.types.Object | None, layout: ChannelLayout) -> ChannelLayout:
    """The layout to bind a model's `layout` with on `mesh_obj` (module docstring)."""
    if layout.kind != "vertex":
        return layout
    if mesh_obj is None or flame_head_mesh(mesh_obj) is not mesh_obj:
        name = f"'{mesh_obj.name}'" if mesh_obj is not None else "The character"
        raise UserError(f"{name} is not a FLAME head: a vertex-space model animates FLAME heads only "
                        "(Exp shape keys and a jaw bone), e.g. one made with Add FLAME Head.")
    names = mesh_obj.data.shape_keys.key_blocks
    count = 0
    while count < MAX_EXPRESSIONS and expression_name(count) in names:
        count += 1
    return flame_layout(count)


@dataclass
class Binding:
    """Where each channel of `layout` lives on one character.

    face_targets[i] is the shape key name for layout.face[i], or None when unmapped.
    neck_bone is the pose bone driven by the head channels (None when unmapped) and
    rotation_mode that bone's rotation mode when the binding was made; jaw_bone and
    jaw_rotation_mode likewise for a FLAME layout's jaw channels (face_targets None there).
    """

    mesh_obj: bpy.types.Object
    key: bpy.types.Key
    layout: ChannelLayout
    face_targets: tuple[str | None, ...]
    armature_obj: bpy.types.Object | None = None
    neck_bone: str | None = None
    rotation_mode: str | None = None
    notes: list[str] = field(default_factory=list)
    jaw_bone: str | None = None
    jaw_rotation_mode: str | None = None
    mapping: KeyMapping | None = None  # the shape keys each face channel drives (identity for FLAME)
    keys: tuple = ()  # every shape-key datablock written: the face mesh's first, then teeth, eyes ...
    meshes: tuple[str, ...] = ()  # the names of the meshes of `keys`, in the same order

    def key_values(self, face: np.ndarray) -> dict[str, np.ndarray]:
        """Shape key name -> (T,) values a take writes for the (T, C) face channels."""
        values = self.mapping.key_values(face, self.layout.face)
        return {name: v for name, v in values.items() if name in self.key.key_blocks}

    def bone_values(self, face: np.ndarray) -> dict[str, np.ndarray]:
        """'bone:axis' -> (T,) Euler angles a take writes for the mapping's bone targets."""
        values = self.mapping.apply(face, self.layout.face)
        return {address: values[address] for _, _, address in self.bone_targets}

    def read_face(self, values: dict[str, np.ndarray], masks: dict[str, np.ndarray],
                  n_frames: int) -> tuple[np.ndarray, np.ndarray]:
        """Keyed shape-key values back to (face values, known mask) through the mapping."""
        return self.mapping.read_back(self.layout.face, values, masks, n_frames)

    @property
    def lip_sync_missing(self) -> list[str]:
        """Lip-sync channels (jawOpen, mouthClose) that drive nothing, lips not driven by visemes."""
        return missing_lip_sync(self.mapping) if self.layout.kind == "arkit" else []

    @property
    def has_head(self) -> bool:
        return self.neck_bone is not None

    @property
    def has_jaw(self) -> bool:
        return self.jaw_bone is not None

    @property
    def bone_targets(self) -> list[tuple[str, int, str]]:
        """(bone, Euler index, address) of each bone axis the mapping drives."""
        return [(t.name, BONE_AXES.index(t.axis), t.address) for t in self.mapping.target_by_address().values()
                if t.bone] if self.mapping is not None else []

    @property
    def drives_armature(self) -> bool:
        return self.has_head or self.has_jaw or bool(self.bone_targets)

    @property
    def jaw_columns(self) -> tuple[int, int, int] | None:
        """Face columns of the jaw rotation (x, y, z) when the jaw bone is bound."""
        return jaw_columns(self.layout) if self.has_jaw else None

    def _face_driven(self, column: int) -> bool:
        by_bone = self.mapping is not None and self.mapping.is_mapped(self.layout.face[column])
        return self.face_targets[column] is not None or by_bone or (self.has_jaw and column in self.jaw_columns)

    @property
    def mapped(self) -> list[str]:
        """Layout channel names that drive something on this character."""
        face = [name for i, name in enumerate(self.layout.face) if self._face_driven(i)]
        return face + (list(self.layout.head) if self.has_head else [])

    @property
    def missing(self) -> list[str]:
        """Layout channel names with nothing to drive on this character."""
        face = [name for i, name in enumerate(self.layout.face) if not self._face_driven(i)]
        return face + ([] if self.has_head else list(self.layout.head))

    @property
    def mapped_face(self) -> list[tuple[int, str]]:
        """(layout column, shape key name) for every bound face channel."""
        return [(i, target) for i, target in enumerate(self.face_targets) if target is not None]

    def report(self) -> str:
        total = len(self.layout.face) + len(self.layout.head)
        lines = [f"{self.mesh_obj.name}: {len(self.mapped)}/{total} channels mapped."]
        renamed = [f"{name} -> {target}" for name, target in zip(self.layout.face, self.face_targets) if target not in (None, name)]
        if renamed:
            lines.append("Matched by similar name: " + ", ".join(renamed) + ".")
        missing_face = [name for i, name in enumerate(self.layout.face)
                        if not self._face_driven(i) and name not in JAW_CHANNELS]
        if missing_face:
            lines.append("Missing shape keys: " + ", ".join(missing_face) + ".")
        if self.has_jaw:
            lines.append(f"Jaw bone: {self.armature_obj.name} / {self.jaw_bone} ({self.jaw_rotation_mode}).")
        elif jaw_columns(self.layout) is not None:
            lines.append("Jaw bone: not found, jaw rotation will not be applied.")
        if self.has_head:
            lines.append(f"Neck bone: {self.armature_obj.name} / {self.neck_bone} ({self.rotation_mode}).")
        else:
            lines.append("Neck bone: not found, head motion will not be applied.")
        if self.mapping is not None and self.mapping.visemes:
            lines.append(f"Lips through {len(self.mapping.visemes)} {self.mapping.viseme_set} viseme keys.")
        if self.lip_sync_missing:
            lines.append(lip_sync_warning(self))
        if len(self.meshes) > 1:
            lines.append("Also drives: " + ", ".join(self.meshes[1:]) + ".")
        lines.extend(self.notes)
        return "\n".join(lines)


def lip_sync_warning(binding: Binding) -> str:
    return (f"No shape key for {' and '.join(binding.lip_sync_missing)} on '{binding.mesh_obj.name}': the lips will "
            "not close or open with the speech; map them in the Character panel.")


def neck_bone_candidates(armature_obj: bpy.types.Object | None, word: str = "neck") -> list[str]:
    """Bones that may be the neck (or with word="jaw", the jaw), best first, for a picker."""
    if armature_obj is None or armature_obj.type != "ARMATURE":
        return []
    bones = armature_obj.data.bones
    known = NECK_BONE_NAMES if word == "neck" else JAW_BONE_NAMES
    return bone_candidates([b.name for b in bones], [len(b.parent_recursive) for b in bones], known, word)


def _character_mapping(mesh_obj, key_names: list[str], layout: ChannelLayout, face_targets, mapping, preset, notes):
    """The mapping to bind with (module docstring); targets the mesh lacks are dropped with a note."""
    if layout.kind == "flame":  # FLAME heads keep their own names: one Exp key per channel
        return KeyMapping({c: (Target(t),) for c, t in zip(layout.face, face_targets) if t is not None})
    if mapping is None and preset is None:
        mapping = stored_mapping(mesh_obj)
        if mapping is not None and not mapping.visemes and not set(mapping.channels) & set(layout.face):
            mapping = None  # kept for another model's channels: map this one's by name
    if mapping is None:
        mapping, _ = auto_mapping(layout.face, key_names, preset)
    present = set(key_names)
    kept, lacking = {}, []
    for channel, targets in mapping.channels.items():
        if channel not in layout.face:
            continue
        lacking += [t.name for t in targets if not t.bone and t.name not in present]
        kept[channel] = tuple(t for t in targets if t.bone or t.name in present)
    visemes = {v: tuple(t for t in ts if not t.bone and t.name in present) for v, ts in mapping.visemes.items()}
    if lacking:
        notes.append(f"The mapping names {len(lacking)} shape keys '{mesh_obj.name}' lacks ({lacking[0]}, ...): "
                     "they are skipped.")
    return KeyMapping(kept, mapping.neck_bone, mapping.name, mapping.preset, mapping.viseme_set,
                      {v: ts for v, ts in visemes.items() if ts})


def _drivable_bones(mapping: KeyMapping, armature_obj, neck_bone: str | None, notes: list[str]) -> KeyMapping:
    """The mapping without the bone targets that cannot be written (module docstring)."""
    bones = {t.name for ts in mapping.channels.values() for t in ts if t.bone}
    if not bones:
        return mapping
    pose = armature_obj.pose.bones if armature_obj is not None and _is_editable(armature_obj) else {}
    usable = {b for b in bones if b in pose and b != neck_bone and pose[b].rotation_mode in EULER_MODES}
    for bone in sorted(bones - usable):
        why = ("is not in the armature" if bone not in pose else "is the neck bone" if bone == neck_bone
               else f"rotates in {pose[bone].rotation_mode} mode; set it to an Euler mode (XYZ) to drive it")
        notes.append(f"The mapping's bone '{bone}' {why}: its targets are skipped.")
    mapping.channels = {c: tuple(t for t in ts if not t.bone or t.name in usable) for c, ts in mapping.channels.items()}
    return mapping


def _is_editable(id_block) -> bool:
    # Linked library data (and system overrides) cannot take new animation.
    return id_block.library is None and id_block.is_editable


def _check_editable(mesh_obj: bpy.types.Object, key: bpy.types.Key | None) -> None:
    """UserError when the character's object or shape keys cannot take animation in this file."""
    if not _is_editable(mesh_obj):
        raise UserError(f"'{mesh_obj.name}' is linked from a library and cannot be animated here; make it local "
                        "(Object > Relations > Make Local) first.")
    if key is not None and not _is_editable(key):
        # A library override of the object alone leaves its mesh and shape keys linked (or a system override).
        owner = "is a library override, but its" if mesh_obj.override_library is not None else "uses linked mesh data, so its"
        raise UserError(f"'{mesh_obj.name}' {owner} shape keys '{key.name}' are library data that cannot be animated "
                        "here; make its mesh local (Object > Relations > Make Local > Selected Objects and Data) first.")


def bind_character(
    mesh_obj: bpy.types.Object,
    layout: ChannelLayout,
    armature_obj: bpy.types.Object | None = None,
    *,
    neck_bone: str | None = None,
    mapping: KeyMapping | None = None,
    preset: str | None = None,
) -> Binding:
    """Bind `layout` to `mesh_obj`'s shape keys and (when found) its armature's neck bone.

    mapping: bind with this mapping instead of the stored one; preset: auto-map with this preset.
    Raises UserError when the mesh has no shape keys, nothing maps, or the data is linked.
    """
    if mesh_obj is None or mesh_obj.type != "MESH":
        raise UserError("Select a mesh object with shape keys as the character.")
    key = mesh_obj.data.shape_keys
    _check_editable(mesh_obj, key)
    if key is None or len(key.key_blocks) < 2:
        raise UserError(f"'{mesh_obj.name}' has no shape keys to animate.")

    key_names = [block.name for block in key.key_blocks if block != key.reference_key]
    jaw = jaw_columns(layout) or ()
    face_targets = tuple(None if column in jaw else match_shape_key(channel, key_names)
                         for column, channel in enumerate(layout.face))
    notes: list[str] = []
    mapping = _character_mapping(mesh_obj, key_names, layout, face_targets, mapping, preset, notes)
    face_targets = tuple(next((t.name for t in mapping.targets_of(c) if not t.bone), None) if column not in jaw
                         else None for column, c in enumerate(layout.face))

    armature_obj = armature_obj if armature_obj is not None else find_armature(mesh_obj)
    bone_name = rotation_mode = jaw_bone = jaw_mode = None
    if armature_obj is not None:
        if armature_obj.type != "ARMATURE":
            raise UserError(f"'{armature_obj.name}' is not an armature.")
        if not _is_editable(armature_obj):
            notes.append(f"Armature '{armature_obj.name}' is linked library data, head motion will not be applied.")
        elif neck_bone is not None and neck_bone not in armature_obj.pose.bones:
            raise UserError(f"Armature '{armature_obj.name}' has no bone named '{neck_bone}'.")
        else:
            picked = neck_bone or mapping.neck_bone  # the animator's pick, kept with the mapping
            if picked is not None and picked not in armature_obj.pose.bones:
                notes.append(f"The mapping's neck bone '{picked}' is not in '{armature_obj.name}'; found one by name.")
                picked = None
            bone_name = picked or find_neck_bone(armature_obj)
            if bone_name is not None:
                rotation_mode = armature_obj.pose.bones[bone_name].rotation_mode
            jaw_bone = find_jaw_bone(armature_obj) if jaw else None
            if jaw_bone is not None:
                jaw_mode = armature_obj.pose.bones[jaw_bone].rotation_mode

    mapping = _drivable_bones(mapping, armature_obj, bone_name, notes)
    if jaw_bone is not None:
        undriven = undriven_pose_keys(key, armature_obj)
        if undriven:
            notes.append(f"{len(undriven)} pose-corrective keys ({undriven[0]}, ...) follow no bone: Generate and "
                         "Regenerate Range add drivers so that jaw, neck and eye rotations move them as in FLAME "
                         "(keys you drive or animate yourself are left alone).")
    driven = meshes_driven(mapping, {part.name: shape_key_names(part) for part in character_meshes(mesh_obj)
                                     if part.data.shape_keys != key})
    parts = [mesh_obj] + [bpy.data.objects[name] for name in driven
                          if _is_editable(bpy.data.objects[name].data.shape_keys)]
    binding = Binding(mesh_obj, key, layout, face_targets, armature_obj, bone_name, rotation_mode, notes,
                      jaw_bone, jaw_mode, mapping, tuple(p.data.shape_keys for p in parts),
                      tuple(p.name for p in parts))
    if not binding.mapped_face and not binding.drives_armature and not mapping.visemes:
        raise UserError(f"None of the model's {len(layout.face)} channels match a shape key or bone of '{mesh_obj.name}': "
                        "map them in the Character section (Edit Key Mapping, Load Mapping).")
    if not binding.mapped_face and not binding.has_jaw and not mapping.visemes and not binding.bone_targets:
        # A model made for other characters would only turn the head: refuse it rather than write such takes.
        raise UserError(f"None of the model's {len(layout.face)} face channels match a shape key of '{mesh_obj.name}': "
                        "map them in the Character section (Edit Key Mapping, Load Mapping) or choose a model made for these keys.")
    return binding
