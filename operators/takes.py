"""Activate, rename and delete takes (each take is an Action made by Generate or Regenerate Range)."""
import bpy

from ..app.takes import activate_take_named, delete_take_of_scene, rename_take, take_named_or_active
from .reporting import reports_user_errors

_TAKE_DESCRIPTION = "Name of the take (action); empty: the character's active take"


class THREEDIFACE_OT_activate_take(bpy.types.Operator):
    bl_idname = "threediface.activate_take"
    bl_label = "Activate Take"
    bl_description = "Switch the character to this take: its shape keys and neck bone play the take's animation"
    bl_options = {'REGISTER', 'UNDO'}

    take: bpy.props.StringProperty(name="Take", description="Name of the take (action) to activate")

    @reports_user_errors
    def execute(self, context):
        action = activate_take_named(context.scene, self.take)
        self.report({'INFO'}, f"Active take: {action.name}")
        return {'FINISHED'}


class THREEDIFACE_OT_rename_take(bpy.types.Operator):
    bl_idname = "threediface.rename_take"
    bl_label = "Rename Take"
    bl_description = "Give a take (its action) a new name"
    bl_options = {'REGISTER', 'UNDO'}

    take: bpy.props.StringProperty(name="Take", description=_TAKE_DESCRIPTION, options={'SKIP_SAVE'})
    new_name: bpy.props.StringProperty(name="New Name", description="The take's new name")

    @reports_user_errors
    def invoke(self, context, event):
        self.take = take_named_or_active(context, self.take).name
        self.new_name = self.new_name or self.take
        return context.window_manager.invoke_props_dialog(self)

    @reports_user_errors
    def execute(self, context):
        if not self.new_name.strip():
            self.report({'ERROR'}, "A take needs a name that is not empty.")
            return {'CANCELLED'}
        action = take_named_or_active(context, self.take)
        old_name = action.name
        given = rename_take(action, self.new_name.strip())
        self.report({'INFO'}, f"Renamed {old_name} to {given}")
        return {'FINISHED'}


class THREEDIFACE_OT_delete_take(bpy.types.Operator):
    bl_idname = "threediface.delete_take"
    bl_label = "Delete Take"
    bl_description = ("Delete a take (its action); when it is active, the character gets back the animation "
                      "it had before. Your own actions are never deleted")
    bl_options = {'REGISTER', 'UNDO'}

    take: bpy.props.StringProperty(name="Take", description=_TAKE_DESCRIPTION, options={'SKIP_SAVE'})

    def invoke(self, context, event):
        return context.window_manager.invoke_confirm(self, event)

    @reports_user_errors
    def execute(self, context):
        action = take_named_or_active(context, self.take)
        name = action.name
        delete_take_of_scene(context.scene, action)
        self.report({'INFO'}, f"Deleted take {name}")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_activate_take, THREEDIFACE_OT_rename_take, THREEDIFACE_OT_delete_take)
