"""Add the procedural demo head (the default model's own character) to the scene."""
import bpy

from ..app.characters import add_demo_head
from .added_head import select_added_head


class THREEDIFACE_OT_add_demo_head(bpy.types.Operator):
    bl_idname = "threediface.add_demo_head"
    bl_label = "Add Demo Head"
    bl_description = ("Add the procedural demo head at the 3D cursor: a skinned head with the "
                      "ARKit speech shape keys, a neck and head bone, and lip markers")
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.mode == 'OBJECT'

    def execute(self, context):
        head, rig = add_demo_head(context, context.scene.cursor.location.copy())
        return select_added_head(self, context, head, rig)


classes = (THREEDIFACE_OT_add_demo_head,)
