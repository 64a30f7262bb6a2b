"""The preference values the use cases read, with their defaults where the extension is not
registered (scripts, tests); preferences.py draws them."""
from __future__ import annotations

import bpy

from ..engine.speech.limits import MAX_AUDIO_SECONDS
from .extension import ADDON_PACKAGE

# One thread measured fastest on the CPU (make bench: 3-4x faster than two on a 2-core machine):
# the networks are small 1-D convolutions, so extra threads mostly wait for each other, and
# Blender's own threads (playback, depsgraph) want the cores too.
DEFAULT_CPU_THREADS = 1


DEFAULT_MAX_AUDIO_MINUTES = MAX_AUDIO_SECONDS / 60


def _preferences():
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    return addon.preferences if addon is not None else None


def cpu_threads() -> int:
    """The CPU Threads preference (0: leave PyTorch's own setting)."""
    preferences = _preferences()
    return preferences.cpu_threads if preferences is not None else DEFAULT_CPU_THREADS


def max_audio_seconds() -> float:
    """The Maximum Audio Length preference, in seconds."""
    preferences = _preferences()
    return 60.0 * (preferences.max_audio_minutes if preferences is not None else DEFAULT_MAX_AUDIO_MINUTES)
