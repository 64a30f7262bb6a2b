"""The transcript's word markers: remove the ones it placed (the animator's own stay)."""
import bpy

from ..app import transcript


class THREEDIFACE_OT_clear_word_markers(bpy.types.Operator):
    bl_idname = "threediface.clear_word_markers"
    bl_label = "Clear Word Markers"
    bl_description = "Remove the timeline markers the transcript placed; your own markers stay"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        removed = transcript.clear_word_markers(context.scene)
        self.report({'INFO'}, f"Removed {removed} word marker{'' if removed == 1 else 's'}.")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_clear_word_markers,)
