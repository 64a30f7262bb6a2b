"""The speech audio of a run: a file added as a sound strip, or a sound strip already in the scene."""
from __future__ import annotations

import bpy

from ..bridge import audio_strip
from ..engine.core.errors import UserError
from .scene import settings_of


def add_sound_strip(scene: bpy.types.Scene, path: str, frame: int) -> audio_strip.SoundStripInfo:
    """Add `path` (the Audio panel's file when empty) as a sound strip at `frame` and animate to it."""
    settings = settings_of(scene)
    path = path or settings.audio_file
    if not path:
        raise UserError("Choose an audio file in the Audio panel first.")
    info = audio_strip.add_sound_strip(scene, path, frame)
    settings.audio_file = path
    settings.audio_source, settings.sound_strip = 'STRIP', info.name
    return info


def use_sound_strip(scene: bpy.types.Scene) -> audio_strip.SoundStripInfo:
    """Animate to the active sound strip, else the first unmuted one."""
    info = audio_strip.pick_sound_strip(scene)
    if info is None:
        raise UserError("The scene has no unmuted sound strip.")
    settings = settings_of(scene)
    settings.audio_source, settings.sound_strip = 'STRIP', info.name
    return info
