"""3DiFACE for Blender: speech-driven facial and head animation with diffusion models.

Blender imports this at start-up, so nothing here (or in what it imports) imports torch:
the engine loads it on first use.
"""
import bpy

from . import cli, dependencies, operators, panels, preferences

# Registration order: preferences first (operators read them), panels last (they show operators).
_classes = preferences.classes + operators.classes + panels.classes


def register():
    dependencies.add_user_site_packages()
    for cls in _classes:
        bpy.utils.register_class(cls)
    cli.register()


def unregister():
    cli.unregister()
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
    dependencies.remove_user_site_packages()
