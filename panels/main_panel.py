"""The "3DiFACE" tab's first panel: is the engine ready to run, and on which device."""
import bpy

from ..app import ADDON_PACKAGE
from ..preferences import draw_dependency_status
from .progress import draw_progress


class THREEDIFACE_PT_main(bpy.types.Panel):
    bl_idname = "THREEDIFACE_PT_main"
    bl_label = "3DiFACE"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "3DiFACE"

    def draw(self, context):
        layout = self.layout
        draw_progress(layout, context)
        draw_dependency_status(layout.column(), details=False)
        show = layout.operator("preferences.addon_show", text="Preferences", icon='PREFERENCES')
        show.module = ADDON_PACKAGE


classes = (THREEDIFACE_PT_main,)
