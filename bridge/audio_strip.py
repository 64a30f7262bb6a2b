"""The scene's sound strips: where their audio files are and on which scene frames they play.

Measured with Blender's own mixdown (4.5 and 5.0): sample 0 of a strip's file plays at scene
frame `frame_start + sound_offset * fps`; trimming the strip (frame_offset_start/end) only
changes which frames play, not where the audio sits. Strip speed changes (retiming) are not
taken into account. `SequenceEditor.strips` / `strips_all` exist in both 4.5 and 5.0 (5.0
dropped the old `sequences` names), so no shim is needed here.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import bpy

from ..engine.core.errors import UserError
from ..engine.core.safe_paths import regular_file


@dataclass(frozen=True)
class SoundStripInfo:
    name: str
    filepath: str  # absolute path ("//" resolved against the .blend or the sound's library)
    audio_start_frame: float  # scene frame where the file's first sample plays
    frame_final_start: int  # first scene frame the strip plays
    frame_final_end: int  # scene frame after the last one it plays
    channel: int
    volume: float
    mute: bool
    is_packed: bool  # the audio lives inside the .blend; `filepath` may not exist on disk


def sound_strips(scene: bpy.types.Scene) -> list[SoundStripInfo]:
    """All sound strips of the scene (inside meta strips too), in playing order."""
    editor = scene.sequence_editor
    if editor is None:
        return []
    fps = scene.render.fps / scene.render.fps_base
    infos = [_info(strip, fps) for strip in editor.strips_all if strip.type == "SOUND" and strip.sound is not None]
    return sorted(infos, key=lambda info: (info.frame_final_start, info.channel))


def pick_sound_strip(scene: bpy.types.Scene) -> SoundStripInfo | None:
    """The strip a user most likely means: the active one if it is a sound, else the first unmuted."""
    strips = sound_strips(scene)
    active = scene.sequence_editor.active_strip if scene.sequence_editor else None
    for info in strips:
        if active is not None and info.name == active.name:
            return info
    return next((info for info in strips if not info.mute), None)


def checked_audio_file(filepath: str, what: str = "audio file") -> str:
    """The absolute path of a user-chosen audio file; one sentence when it is a folder, missing,
    empty, a FIFO, a device or a link loop (each its own, never a misleading 'does not exist')."""
    path = os.path.abspath(bpy.path.abspath(filepath))
    if os.path.isdir(path):
        raise UserError(f"The {what} '{filepath}' is a folder, not an audio file.")
    return str(regular_file(path, what))


def add_sound_strip(scene: bpy.types.Scene, filepath: str, frame_start: int, *, channel: int | None = None) -> SoundStripInfo:
    """Add `filepath` as a sound strip starting at `frame_start` (reusing an identical strip)."""
    path = checked_audio_file(filepath)
    for info in sound_strips(scene):
        if os.path.normcase(info.filepath) == os.path.normcase(path) and info.audio_start_frame == frame_start:
            return info
    had_editor = scene.sequence_editor is not None
    editor = scene.sequence_editor or scene.sequence_editor_create()
    if channel is None:
        channel = 1 + max((strip.channel for strip in editor.strips_all), default=0)
    # A path relative to the .blend ("//") stays relative, so the project folder can move.
    stored_path = filepath if filepath.startswith("//") else path
    try:
        strip = editor.strips.new_sound(os.path.basename(path), stored_path, channel, int(frame_start))
    except RuntimeError as error:
        raise UserError(f"Blender could not load '{os.path.basename(path)}' as sound ({error}).") from error
    if strip.sound.samplerate == 0:
        # Blender adds a one-frame silent strip for a file it cannot decode: take it away again.
        sound = strip.sound
        editor.strips.remove(strip)
        if sound.users == 0:
            bpy.data.sounds.remove(sound)
        if not had_editor:
            scene.sequence_editor_clear()
        raise UserError(f"Blender could not read '{os.path.basename(path)}' as audio (wav, flac, ogg or mp3).")
    return _info(strip, scene.render.fps / scene.render.fps_base)


def _info(strip, fps: float) -> SoundStripInfo:
    sound = strip.sound
    return SoundStripInfo(
        name=strip.name,
        filepath=os.path.abspath(bpy.path.abspath(sound.filepath, library=sound.library)),
        audio_start_frame=strip.frame_start + strip.sound_offset * fps,
        frame_final_start=strip.frame_final_start,
        frame_final_end=strip.frame_final_end,
        channel=strip.channel,
        volume=strip.volume,
        mute=strip.mute,
        is_packed=sound.packed_file is not None,
    )
