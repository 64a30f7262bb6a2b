"""Speaking Style section: learn the character's style as a new model; rename or delete your models."""
import bpy

from ..app import models_folder

from ..app import UserError
from ..app.planning import MIN_SECONDS
from ..app.scene import preview_range, settings_of
from .sidebar import SidebarSection


class THREEDIFACE_PT_style(SidebarSection, bpy.types.Panel):
    bl_idname = "THREEDIFACE_PT_style"
    bl_label = "Speaking Style"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        running = context.window_manager.threediface_run.running
        window = preview_range(scene) or (scene.frame_start, scene.frame_end)
        column = layout.column()
        column.enabled = not running
        column.label(text=f"From frames {window[0]}-{window[1]} (at least {MIN_SECONDS:.0f} s with audio)",
                     icon='PREVIEW_RANGE' if preview_range(scene) else 'TIME')
        column.operator("threediface.learn_style", icon='OUTLINER_OB_ARMATURE')
        model_id = settings_of(scene).model_id
        try:
            chosen = models_folder.find_model(model_id)
        except UserError:
            return
        if models_folder.is_user_model(chosen):
            row = column.row(align=True)
            row.label(text=chosen.name, icon='USER')
            row.operator("threediface.rename_model", text="", icon='GREASEPENCIL')
            row.operator("threediface.delete_model", text="", icon='TRASH')


classes = (THREEDIFACE_PT_style,)
