"""The speech audio: add the chosen file as a sound strip, or use a sound strip already in the scene."""
import bpy

from ..app.scene import settings_of
from ..bridge import audio_strip
from ..engine.core.errors import UserError


class THREEDIFACE_OT_add_sound_strip(bpy.types.Operator):
    bl_idname = "threediface.add_sound_strip"
    bl_label = "Add Audio as Sound Strip"
    bl_description = ("Add the audio file as a sound strip so it plays and scrubs in the timeline; "
                      "the animation then follows the strip (move the strip to move the animation)")
    bl_options = {'REGISTER', 'UNDO'}

    filepath: bpy.props.StringProperty(
        name="Audio File", description="The file to add; empty: the Audio panel's file",
        subtype='FILE_PATH', options={'SKIP_SAVE'})
    frame_start: bpy.props.IntProperty(
        name="Start Frame", description="Frame the strip starts on; unset: the scene's start frame",
        options={'SKIP_SAVE'})

    def execute(self, context):
        scene = context.scene
        settings = settings_of(scene)
        path = self.filepath or settings.audio_file
        frame = self.frame_start if self.properties.is_property_set("frame_start") else scene.frame_start
        try:
            if not path:
                raise UserError("Choose an audio file in the Audio panel first.")
            info = audio_strip.add_sound_strip(scene, path, frame)
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        settings.audio_file = path
        settings.audio_source, settings.sound_strip = 'STRIP', info.name
        self.report({'INFO'}, f"Sound strip '{info.name}' starts at frame {info.frame_final_start}")
        return {'FINISHED'}


class THREEDIFACE_OT_use_sound_strip(bpy.types.Operator):
    bl_idname = "threediface.use_sound_strip"
    bl_label = "Use Scene Sound Strip"
    bl_description = "Animate to a sound strip of the scene: the active sound strip, else the first unmuted one"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        info = audio_strip.pick_sound_strip(context.scene)
        if info is None:
            self.report({'ERROR'}, "The scene has no unmuted sound strip.")
            return {'CANCELLED'}
        settings = settings_of(context.scene)
        settings.audio_source, settings.sound_strip = 'STRIP', info.name
        self.report({'INFO'}, f"Using sound strip '{info.name}' (audio starts at frame {info.audio_start_frame:g})")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_add_sound_strip, THREEDIFACE_OT_use_sound_strip)
