"""The speech audio: add the chosen file as a sound strip, or use a sound strip already in the scene."""
import bpy

from ..app import audio
from .reporting import reports_user_errors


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

    @reports_user_errors
    def execute(self, context):
        scene = context.scene
        frame = self.frame_start if self.properties.is_property_set("frame_start") else scene.frame_start
        info = audio.add_sound_strip(scene, self.filepath, frame)
        self.report({'INFO'}, f"Sound strip '{info.name}' starts at frame {info.frame_final_start}")
        return {'FINISHED'}


class THREEDIFACE_OT_use_sound_strip(bpy.types.Operator):
    bl_idname = "threediface.use_sound_strip"
    bl_label = "Use Scene Sound Strip"
    bl_description = "Animate to a sound strip of the scene: the active sound strip, else the first unmuted one"
    bl_options = {'REGISTER', 'UNDO'}

    @reports_user_errors
    def execute(self, context):
        info = audio.use_sound_strip(context.scene)
        self.report({'INFO'}, f"Using sound strip '{info.name}' (audio starts at frame {info.audio_start_frame:g})")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_add_sound_strip, THREEDIFACE_OT_use_sound_strip)
