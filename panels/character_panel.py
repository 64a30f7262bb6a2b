"""Character section: which mesh and armature are animated, and how the model's channels bind."""
import bpy

from ..app import UserError
from ..app.scene import character_binding, chosen_model, settings_of
from .sidebar import SidebarSection, short_list


class THREEDIFACE_PT_character(SidebarSection, bpy.types.Panel):
    bl_idname = "THREEDIFACE_PT_character"
    bl_label = "Character"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        settings = settings_of(scene)
        row = layout.row(align=True)
        row.prop(settings, "character", text="")
        row.operator("threediface.use_selected_character", text="", icon='RESTRICT_SELECT_OFF')
        layout.prop(settings, "armature", text="", icon='ARMATURE_DATA')
        row = layout.row(align=True)
        row.operator("threediface.add_demo_head", icon='MESH_MONKEY')
        row.operator("threediface.add_flame_head", icon='USER')
        _draw_binding(layout, context)


def _draw_binding(layout, context):
    column = layout.column(align=True)
    try:
        model = chosen_model(context.scene)
        binding = character_binding(context.scene, model.layout, context.view_layer)
    except UserError as error:
        column.label(text=str(error), icon='ERROR')
        return
    if settings_of(context.scene).character is None:
        column.label(text=f"Active object: {binding.mesh_obj.name}", icon='OUTLINER_OB_MESH')
    total = len(binding.layout.face) + len(binding.layout.head)
    column.label(text=f"{len(binding.mapped)}/{total} channels mapped",
                 icon='CHECKMARK' if not binding.missing else 'INFO')
    if binding.missing:
        column.label(text="Missing: " + short_list(binding.missing))
    neck = f"Neck: {binding.neck_bone}" if binding.has_head else "No neck bone: head motion is not applied"
    column.label(text=neck, icon='BONE_DATA')
    layout.operator("threediface.binding_report", icon='INFO')


classes = (THREEDIFACE_PT_character,)
