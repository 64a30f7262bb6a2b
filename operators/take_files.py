"""Takes as files: every take to glTF (one animation each), one take to Live Link Face CSV or
ARKit JSON, and such a file back as a new take."""
import os

import bpy

from ..app.take_files import export_take_file, export_takes_gltf, import_take_file
from ..app.takes import take_named_or_active
from .reporting import reports_user_errors


def _browse(operator, context, default_name: str):
    if not operator.filepath:
        folder = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else os.path.expanduser("~")
        operator.filepath = os.path.join(folder, bpy.path.clean_name(default_name, replace="_"))
    context.window_manager.fileselect_add(operator)
    return {'RUNNING_MODAL'}


class THREEDIFACE_OT_export_gltf(bpy.types.Operator):
    bl_idname = "threediface.export_gltf"
    bl_label = "Export glTF"
    bl_description = ("Export the scene as glTF (.glb or .gltf) with every take as its own named animation: "
                      "all its meshes' shape-key weights and the neck bone. The scene is left as it was")
    bl_options = {'REGISTER'}

    filepath: bpy.props.StringProperty(name="File", subtype='FILE_PATH', options={'SKIP_SAVE'})
    filter_glob: bpy.props.StringProperty(default="*.glb;*.gltf", options={'HIDDEN'})

    def invoke(self, context, event):
        stem = bpy.path.display_name_from_filepath(bpy.data.filepath) or "takes"
        return _browse(self, context, f"{stem}.glb")

    @reports_user_errors
    def execute(self, context):
        names = export_takes_gltf(bpy.path.abspath(self.filepath))
        self.report({'INFO'}, f"Wrote {self.filepath}: {len(names)} animations ({', '.join(names)})")
        return {'FINISHED'}


class THREEDIFACE_OT_export_take_file(bpy.types.Operator):
    bl_idname = "threediface.export_take_file"
    bl_label = "Export Take (CSV / JSON)"
    bl_description = ("Write a take as Live Link Face CSV (.csv: timecode, 52 ARKit curves, head yaw, pitch, roll "
                      "in radians) or as ARKit JSON (.json), for Unreal, Unity and game pipelines")
    bl_options = {'REGISTER'}

    filepath: bpy.props.StringProperty(name="File", subtype='FILE_PATH', options={'SKIP_SAVE'})
    filter_glob: bpy.props.StringProperty(default="*.csv;*.json", options={'HIDDEN'})
    take: bpy.props.StringProperty(name="Take", description="Name of the take; empty: the character's active take",
                                   options={'SKIP_SAVE'})

    @reports_user_errors
    def invoke(self, context, event):
        self.take = take_named_or_active(context, self.take).name
        return _browse(self, context, f"{self.take}.csv")

    @reports_user_errors
    def execute(self, context):
        action = take_named_or_active(context, self.take)
        written = export_take_file(context.scene, action, bpy.path.abspath(self.filepath))
        self.report({'INFO'}, f"Wrote {action.name} to {written}")
        return {'FINISHED'}


class THREEDIFACE_OT_import_take_file(bpy.types.Operator):
    bl_idname = "threediface.import_take_file"
    bl_label = "Import Take (CSV / JSON)"
    bl_description = ("Add a Live Link Face CSV or an ARKit JSON take (iPhone mocap, say) as a new take on the "
                      "character, from the scene's start frame, to edit with Regenerate Range")
    bl_options = {'REGISTER', 'UNDO'}

    filepath: bpy.props.StringProperty(name="File", subtype='FILE_PATH', options={'SKIP_SAVE'})
    filter_glob: bpy.props.StringProperty(default="*.csv;*.json", options={'HIDDEN'})
    take_name: bpy.props.StringProperty(name="Take Name", description="Name of the new take; empty: from the file",
                                        options={'SKIP_SAVE'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @reports_user_errors
    def execute(self, context):
        action, missing = import_take_file(context.scene, bpy.path.abspath(self.filepath), self.take_name)
        note = f" ({len(missing)} ARKit shapes absent from the file or the character)" if missing else ""
        self.report({'INFO'}, f"Imported {action.name}{note}")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_export_gltf, THREEDIFACE_OT_export_take_file, THREEDIFACE_OT_import_take_file)
