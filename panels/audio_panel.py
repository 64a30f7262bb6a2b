"""Audio section: the speech file, the sound strip it plays from, and where it starts."""
import bpy

from ..app import UserError
from ..app.scene import audio_placement, settings_of
from .sidebar import SidebarSection


class THREEDIFACE_PT_audio(SidebarSection, bpy.types.Panel):
    bl_idname = "THREEDIFACE_PT_audio"
    bl_label = "Audio"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        settings = settings_of(scene)
        layout.row().prop(settings, "audio_source", expand=True)
        row = layout.row(align=True)
        row.prop(settings, "audio_file", text="")
        row.operator("threediface.add_sound_strip", text="", icon='SEQUENCE')
        if settings.audio_source == 'STRIP':
            if scene.sequence_editor is not None:
                layout.prop_search(settings, "sound_strip", scene.sequence_editor, "strips_all", icon='SOUND')
            layout.operator("threediface.use_sound_strip", icon='SOUND')
        try:
            placement = audio_placement(scene)
        except UserError as error:
            layout.label(text=str(error), icon='ERROR')
            return
        layout.label(text=f"{placement.label}: starts at frame {placement.start_frame:g}", icon='FILE_SOUND')


classes = (THREEDIFACE_PT_audio,)
