"""Editing the character's key mapping: presets, the Character section's list, mapping files,
the neck bone.

The mapping lives with the face mesh (bridge/character_mapping.py); every change here is checked
by binding with it before it is stored, so a mapping that binds nothing, or a hostile file, is
refused with one sentence and the scene stays as it was. The list rows (Scene.threediface
.mapping_rows: one row per channel -> key pair, visemes flagged) are a copy for editing, filled
by `show_rows`; `rows_changed` writes an edited row back.
"""
from __future__ import annotations

from pathlib import Path

import bpy

from ..bridge.binding import Binding, bind_character, neck_bone_candidates
from ..bridge.character_mapping import shape_key_names, store_mapping, stored_mapping
from ..engine.core.errors import UserError
from ..engine.rigs.conventions import PRESETS
from ..engine.rigs.mapping import KeyMapping, Target, auto_mapping, load_mapping, mapping_from_json, save_mapping
from .scene import character_binding, chosen_model, settings_of

AUTO = "AUTO"
PRESET_ITEMS = ((AUTO, "Auto", "Try every convention and keep the one that maps the most channels"),
                *((p.name, p.label, f"Map by the {p.label} names") for p in PRESETS))

_filling = False  # rows being filled by show_rows: their update callbacks must not write back


def current_binding(scene: bpy.types.Scene, view_layer=None) -> Binding:
    binding = character_binding(scene, chosen_model(scene).layout, view_layer)
    if binding.layout.kind != "arkit":
        raise UserError(f"'{binding.mesh_obj.name}' is bound by its FLAME key names; it has no key mapping to edit.")
    return binding


def _rebind(scene, binding: Binding, mapping: KeyMapping) -> Binding:
    """Bind with `mapping` (refused with one sentence when it binds nothing), then keep it."""
    checked = bind_character(binding.mesh_obj, binding.layout, settings_of(scene).armature, mapping=mapping)
    store_mapping(binding.mesh_obj, mapping)
    show_rows(scene, checked)
    return checked


def apply_preset(scene, view_layer, preset: str) -> Binding:
    """Map the character again by a preset's names (AUTO: the best preset)."""
    binding = current_binding(scene, view_layer)
    mapping, _ = auto_mapping(binding.layout.face, shape_key_names(binding.mesh_obj),
                              None if preset == AUTO else preset, neck_bone=binding.mapping.neck_bone)
    return _rebind(scene, binding, mapping)


def load_mapping_file(scene, view_layer, path: str) -> Binding:
    binding = current_binding(scene, view_layer)
    return _rebind(scene, binding, load_mapping(path, binding.layout.face))


def save_mapping_file(scene, view_layer, path: str) -> Path:
    binding = current_binding(scene, view_layer)
    return save_mapping(stored_mapping(binding.mesh_obj) or binding.mapping, path)


def set_neck_bone(scene, view_layer, bone: str) -> Binding:
    binding = current_binding(scene, view_layer)
    if bone not in neck_candidates(scene, view_layer):
        raise UserError(f"'{bone}' is not a bone of the character's armature.")
    mapping = stored_mapping(binding.mesh_obj) or binding.mapping
    mapping.neck_bone = bone
    return _rebind(scene, binding, mapping)


def neck_candidates(scene, view_layer=None) -> list[str]:
    """The armature's bones, likely necks first (engine.rigs.names.bone_candidates), then the rest."""
    binding = character_binding(scene, chosen_model(scene).layout, view_layer)
    armature = binding.armature_obj
    if armature is None:
        return []
    likely = neck_bone_candidates(armature)
    return likely + [bone.name for bone in armature.data.bones if bone.name not in likely]


# ----- the list --------------------------------------------------------------------------------
def show_rows(scene, binding: Binding) -> None:
    """Fill the Character section's list from the binding's mapping."""
    global _filling
    settings = settings_of(scene)
    _filling = True
    try:
        settings.mapping_rows.clear()
        pairs = [(c, t, False) for c, ts in binding.mapping.channels.items() for t in ts]
        pairs += [(v, t, True) for v, ts in binding.mapping.visemes.items() for t in ts]
        for channel, target, viseme in pairs:
            row = settings.mapping_rows.add()
            row.channel, row.key, row.gain, row.viseme = channel, target.name, target.gain, viseme
        settings.mapping_of = binding.mesh_obj.name
    finally:
        _filling = False


def edit_rows(scene, view_layer) -> Binding:
    binding = current_binding(scene, view_layer)
    show_rows(scene, binding)
    return binding


def add_row(scene, channel: str) -> None:
    settings = settings_of(scene)
    row = settings.mapping_rows.add()
    row.channel, row.gain = channel, 1.0  # no key yet: the row drives nothing until one is typed
    settings.mapping_index = len(settings.mapping_rows) - 1


def remove_row(scene, index: int) -> None:
    settings = settings_of(scene)
    if 0 <= index < len(settings.mapping_rows):
        settings.mapping_rows.remove(index)
        settings.mapping_index = min(index, len(settings.mapping_rows) - 1)
        rows_changed(scene)


def rows_changed(scene) -> None:
    """An edited row: the rows become the character's mapping (rows with no key are skipped).
    A row that cannot be part of a mapping (a name too long, a key listed twice) is refused."""
    if _filling:
        return
    settings = settings_of(scene)
    mesh = bpy.data.objects.get(settings.mapping_of)
    if mesh is None:
        return
    old = stored_mapping(mesh) or KeyMapping()
    channels: dict[str, list] = {}
    visemes: dict[str, list] = {}
    for row in settings.mapping_rows:
        if row.key.strip() and row.channel.strip():
            (visemes if row.viseme else channels).setdefault(row.channel, []).append(Target(row.key, row.gain).to_json())
    doc = KeyMapping(neck_bone=old.neck_bone, name=old.name).to_json()
    doc["channels"] = channels
    if visemes and old.viseme_set:
        doc["visemes"] = {"set": old.viseme_set, "keys": visemes}
    store_mapping(mesh, mapping_from_json(doc))
