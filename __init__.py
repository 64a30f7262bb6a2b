"""3DiFACE for Blender: speech-driven facial and head animation with diffusion models.

Blender imports this at start-up, so nothing here (or in what it imports) imports torch:
the engine loads it on first use.
"""
import bpy

from . import batch_command, operators, panels, preferences, properties
from .app import dependencies

# Registration order: preferences and property groups first (operators read them), panels last
# (they show operators).
_classes = preferences.classes + properties.classes + operators.classes + panels.classes


def register():
    dependencies.add_user_site_packages()
    for cls in _classes:
        bpy.utils.register_class(cls)
    properties.attach()
    batch_command.register()


def unregister():
    batch_command.unregister()
    properties.detach()
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
    dependencies.remove_user_site_packages()
