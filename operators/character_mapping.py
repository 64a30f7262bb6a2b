"""The character's key mapping: a preset, the list's rows, a mapping file, the neck bone."""
import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..app import UserError, character_mapping
from .reporting import reports_user_errors


def _bound(operator, binding) -> set[str]:
    operator.report({'INFO'}, " ".join(binding.report().splitlines()))
    return {'FINISHED'}


class THREEDIFACE_OT_mapping_preset(bpy.types.Operator):
    bl_idname = "threediface.mapping_preset"
    bl_label = "Map Keys by Preset"
    bl_description = "Map the model's channels to the character's shape keys by a naming convention"
    bl_options = {'REGISTER', 'UNDO'}

    preset: bpy.props.EnumProperty(name="Preset", items=character_mapping.PRESET_ITEMS)

    @reports_user_errors
    def execute(self, context):
        return _bound(self, character_mapping.apply_preset(context.scene, context.view_layer, self.preset))


class THREEDIFACE_OT_edit_mapping(bpy.types.Operator):
    bl_idname = "threediface.edit_mapping"
    bl_label = "Edit Key Mapping"
    bl_description = "Show the character's key mapping as a list to edit (channel, shape key, gain)"
    bl_options = {'REGISTER', 'UNDO'}

    @reports_user_errors
    def execute(self, context):
        character_mapping.edit_rows(context.scene, context.view_layer)
        return {'FINISHED'}


class THREEDIFACE_OT_mapping_add_row(bpy.types.Operator):
    bl_idname = "threediface.mapping_add_row"
    bl_label = "Add Mapping Row"
    bl_description = "Add a row: one more shape key for a channel"
    bl_options = {'REGISTER', 'UNDO'}

    channel: bpy.props.StringProperty(name="Channel", default="jawOpen")

    def execute(self, context):
        character_mapping.add_row(context.scene, self.channel)
        return {'FINISHED'}


class THREEDIFACE_OT_mapping_remove_row(bpy.types.Operator):
    bl_idname = "threediface.mapping_remove_row"
    bl_label = "Remove Mapping Row"
    bl_description = "Remove the highlighted row: that channel no longer drives that key"
    bl_options = {'REGISTER', 'UNDO'}

    @reports_user_errors
    def execute(self, context):
        character_mapping.remove_row(context.scene, context.scene.threediface.mapping_index)
        return {'FINISHED'}


class THREEDIFACE_OT_save_mapping(bpy.types.Operator, ExportHelper):
    bl_idname = "threediface.save_mapping"
    bl_label = "Save Mapping"
    bl_description = "Save the character's key mapping as a small JSON file, to map a character family once"
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    @reports_user_errors
    def execute(self, context):
        path = character_mapping.save_mapping_file(context.scene, context.view_layer, bpy.path.abspath(self.filepath))
        self.report({'INFO'}, f"Saved the key mapping to {path}")
        return {'FINISHED'}


class THREEDIFACE_OT_load_mapping(bpy.types.Operator, ImportHelper):
    bl_idname = "threediface.load_mapping"
    bl_label = "Load Mapping"
    bl_description = "Map the character's shape keys by a mapping file (JSON) saved for this or a similar character"
    bl_options = {'REGISTER', 'UNDO'}
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    @reports_user_errors
    def execute(self, context):
        return _bound(self, character_mapping.load_mapping_file(context.scene, context.view_layer,
                                                                bpy.path.abspath(self.filepath)))


_bone_items: list[tuple] = []  # Blender keeps only pointers to a dynamic enum's strings


def _bone_enum(word: str, description: str):
    def items(_self, context):
        try:
            names = character_mapping.neck_candidates(context.scene, context.view_layer, word)
        except UserError:
            names = []
        _bone_items[:] = [(name, name, description) for name in names] or [("", "No armature", "")]
        return _bone_items
    return items


class THREEDIFACE_OT_pick_neck_bone(bpy.types.Operator):
    bl_idname = "threediface.pick_neck_bone"
    bl_label = "Pick Neck Bone"
    bl_description = "The bone that turns the head (kept with the character's key mapping)"
    bl_options = {'REGISTER', 'UNDO'}
    bl_property = "bone"

    bone: bpy.props.EnumProperty(name="Neck Bone", items=_bone_enum("neck", "Turn the head with this bone"))

    @reports_user_errors
    def execute(self, context):
        return _bound(self, character_mapping.set_neck_bone(context.scene, context.view_layer, self.bone))


class THREEDIFACE_OT_pick_jaw_bone(bpy.types.Operator):
    bl_idname = "threediface.pick_jaw_bone"
    bl_label = "Pick Jaw Bone"
    bl_description = ("For a rig whose jaw is a bone, not a shape key: jawOpen turns this bone about its X axis "
                      "(edit the axis and gain in the mapping list)")
    bl_options = {'REGISTER', 'UNDO'}
    bl_property = "bone"

    bone: bpy.props.EnumProperty(name="Jaw Bone", items=_bone_enum("jaw", "Open the jaw with this bone"))

    @reports_user_errors
    def execute(self, context):
        return _bound(self, character_mapping.set_jaw_bone(context.scene, context.view_layer, self.bone))


classes = (THREEDIFACE_OT_mapping_preset, THREEDIFACE_OT_edit_mapping, THREEDIFACE_OT_mapping_add_row,
           THREEDIFACE_OT_mapping_remove_row, THREEDIFACE_OT_save_mapping, THREEDIFACE_OT_load_mapping,
           THREEDIFACE_OT_pick_neck_bone, THREEDIFACE_OT_pick_jaw_bone)
