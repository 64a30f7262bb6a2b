"""Takes section: the character's takes (name, seed, guidance, made from which take); click one to play it."""
import bpy

from ..app.scene import character_object, settings_of
from ..app.planning import take_summary
from ..app.takes import assigned_take, list_takes, take_record
from .sidebar import SidebarSection


class THREEDIFACE_UL_takes(bpy.types.UIList):
    """Lists bpy.data.actions filtered to the character's takes, oldest first."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "name", text="", emboss=False, icon='ACTION')
        row.label(text=take_summary(take_record(item)))

    def filter_items(self, context, data, propname):
        actions = getattr(data, propname)
        mesh = character_object(context.scene, context.view_layer, required=False)
        key = mesh.data.shape_keys if mesh is not None else None
        takes = list_takes(key) if key is not None else []
        shown = {take.name for take in takes}
        flags = [self.bitflag_filter_item if action.name in shown else 0 for action in actions]
        # Oldest first: takes by serial, everything hidden after them.
        order_of = {take.name: position for position, take in enumerate(takes)}
        ranked = sorted(range(len(actions)), key=lambda i: order_of.get(actions[i].name, len(takes) + i))
        new_order = [0] * len(actions)
        for position, index in enumerate(ranked):
            new_order[index] = position
        return flags, new_order


class THREEDIFACE_PT_takes(SidebarSection, bpy.types.Panel):
    bl_idname = "THREEDIFACE_PT_takes"
    bl_label = "Takes"

    def draw(self, context):
        layout = self.layout
        settings = settings_of(context.scene)
        row = layout.row()
        row.template_list("THREEDIFACE_UL_takes", "", bpy.data, "actions", settings, "take_index", rows=4)
        buttons = row.column(align=True)
        buttons.operator("threediface.rename_take", text="", icon='GREASEPENCIL')
        buttons.operator("threediface.delete_take", text="", icon='TRASH')
        active = assigned_take(character_object(context.scene, context.view_layer, required=False))
        if active is not None:
            layout.label(text=f"Playing: {active.name}", icon='PLAY')
        files = layout.row(align=True)
        files.operator("threediface.export_gltf", text="Export glTF…", icon='EXPORT')
        files.operator("threediface.export_take_file", text="Take to CSV / JSON…")
        layout.operator("threediface.import_take_file", text="Import Take (CSV / JSON)…", icon='IMPORT')


classes = (THREEDIFACE_UL_takes, THREEDIFACE_PT_takes)
