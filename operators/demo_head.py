"""Add the procedural demo head (the default model's own character) to the scene."""
import bpy

from ..character.demo_head import build_demo_head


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
        head, rig = build_demo_head(context, location=context.scene.cursor.location.copy())
        for obj in context.selected_objects:
            obj.select_set(False)
        rig.select_set(True)
        head.select_set(True)
        context.view_layer.objects.active = head
        self.report({'INFO'}, f"Added {head.name} rigged by {rig.name}")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_add_demo_head,)
