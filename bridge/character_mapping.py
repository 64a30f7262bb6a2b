"""The key mapping stored with a character, and the character's other meshes.

The mapping (engine.rigs.mapping.KeyMapping) lives as its JSON text (`to_text`) in an ID
property of the face mesh object, so it is saved in the .blend, undone with Ctrl+Z and shared
by every take of the character. A character without one is mapped by `auto_mapping` and keeps
that mapping once a take is written (bridge/takes.commit_takes) or the animator edits it.

A character is often several meshes (head, teeth, eyes, lashes) that repeat the face's keys:
`character_meshes` lists the parts (the meshes its armature deforms or parents, else the mesh's
own children and siblings), `face_mesh` picks the part with the most mapped keys.
"""
from __future__ import annotations

import bpy

from ..engine.core.errors import UserError
from ..engine.rigs.mapping import KeyMapping, mapping_from_text, rank_face_meshes

MAPPING_PROPERTY = "threediface_mapping"


def stored_mapping(mesh_obj: bpy.types.Object) -> KeyMapping | None:
    """The mapping kept with the character, or None; a damaged one raises its one-sentence UserError."""
    text = mesh_obj.get(MAPPING_PROPERTY)
    if not isinstance(text, str) or not text:
        return None
    try:
        return mapping_from_text(text)
    except UserError as error:  # edited by a script, say: name the character, and the way out
        reason = str(error).rstrip(".")
        raise UserError(f"The key mapping kept with '{mesh_obj.name}' cannot be read ({reason[:1].lower()}{reason[1:]}); "
                        "choose a preset or load a mapping in the Character section.") from None


def store_mapping(mesh_obj: bpy.types.Object, mapping: KeyMapping) -> None:
    mesh_obj[MAPPING_PROPERTY] = mapping.to_text()


def clear_mapping(mesh_obj: bpy.types.Object) -> None:
    if MAPPING_PROPERTY in mesh_obj.keys():
        del mesh_obj[MAPPING_PROPERTY]


def shape_key_names(mesh_obj: bpy.types.Object) -> list[str]:
    key = mesh_obj.data.shape_keys if mesh_obj.type == "MESH" else None
    return [] if key is None else [block.name for block in key.key_blocks if block != key.reference_key]


def _armature_of(obj: bpy.types.Object) -> bpy.types.Object | None:
    if obj.type == "ARMATURE":
        return obj
    for modifier in getattr(obj, "modifiers", ()):
        if modifier.type == "ARMATURE" and modifier.object is not None and modifier.object.type == "ARMATURE":
            return modifier.object
    return obj.parent if obj.parent is not None and obj.parent.type == "ARMATURE" else None


def character_meshes(obj: bpy.types.Object) -> list[bpy.types.Object]:
    """The meshes with shape keys that belong to the same character as `obj` (any part of it),
    one per shape-key datablock, in name order."""
    armature = _armature_of(obj)
    if armature is not None:
        parts = [o for o in bpy.data.objects if o.type == "MESH" and (_armature_of(o) == armature)]
    else:
        root = obj.parent if obj.parent is not None else obj
        parts = [root, *root.children_recursive]
    seen, out = set(), []
    for part in sorted(parts, key=lambda o: o.name):
        key = part.data.shape_keys if part.type == "MESH" else None
        if key is not None and len(key.key_blocks) > 1 and key.name not in seen:
            seen.add(key.name)
            out.append(part)
    return out


def face_mesh(obj: bpy.types.Object | None, channels) -> bpy.types.Object | None:
    """The part of `obj`'s character with the most mapped keys (a tie goes to the larger mesh), or None."""
    if obj is None:
        return None
    parts = character_meshes(obj)
    if not parts:
        return None
    by_name = {part.name: part for part in parts}
    ranked = rank_face_meshes(list(channels), {part.name: shape_key_names(part) for part in parts},
                              {part.name: len(part.data.vertices) for part in parts})
    return by_name[ranked[0][0]] if ranked[0][1] > 0 else None
