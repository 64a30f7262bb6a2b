"""The transcript's word markers: remove the ones it placed (the animator's own stay); the
recognised words of the active take copied into the Transcript field, for correcting."""
import bpy

from ..app import transcript
from .reporting import reports_user_errors


class THREEDIFACE_OT_clear_word_markers(bpy.types.Operator):
    bl_idname = "threediface.clear_word_markers"
    bl_label = "Clear Word Markers"
    bl_description = "Remove the timeline markers the transcript placed; your own markers stay"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        removed = transcript.clear_word_markers(context.scene)
        self.report({'INFO'}, f"Removed {removed} word marker{'' if removed == 1 else 's'}.")
        return {'FINISHED'}


class THREEDIFACE_OT_copy_recognised_text(bpy.types.Operator):
    bl_idname = "threediface.copy_recognised_text"
    bl_label = "Copy to Transcript"
    bl_description = ("Put the words speech recognition heard for the active take into the Transcript field, "
                      "so you can correct them; the next run then aligns your text")
    bl_options = {'REGISTER', 'UNDO'}

    @reports_user_errors
    def execute(self, context):
        self.report({'INFO'}, transcript.copy_recognised_text(context.scene, context.view_layer))
        return {'FINISHED'}


classes = (THREEDIFACE_OT_clear_word_markers, THREEDIFACE_OT_copy_recognised_text)
