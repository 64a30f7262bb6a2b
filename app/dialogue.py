"""Dialogue in bulk inside Blender: which lines already have takes in the file, and one sound
strip playing at a time when several lines' takes share a scene (the loop: engine/core/batch.py)."""
from __future__ import annotations

import os

import bpy

from ..bridge.takes import is_take, take_record
from ..engine.core.batch import Line, dialogue_lines, run_lines

__all__ = ["Line", "dialogue_lines", "has_take_for", "run_lines", "solo_sound_strip"]


def _same_file(a: str, b: str) -> bool:
    return os.path.normcase(os.path.realpath(bpy.path.abspath(a))) == os.path.normcase(os.path.realpath(b))


def has_take_for(line: Line) -> bool:
    """True when a take of the file was made from this line's audio."""
    return any(is_take(action) and take_record(action).audio and _same_file(take_record(action).audio, str(line.audio))
               for action in bpy.data.actions)


def solo_sound_strip(scene: bpy.types.Scene, name: str) -> None:
    """Mute every sound strip but `name`, so the latest line plays alone; earlier lines' strips
    stay in the file for their takes (unmute one to hear it)."""
    editor = scene.sequence_editor
    for strip in (editor.strips_all if editor is not None else ()):
        if strip.type == 'SOUND':
            strip.mute = strip.name != name
