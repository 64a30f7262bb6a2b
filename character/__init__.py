"""The procedural demo head's geometry, pure numpy (demo_head_geometry and the modules it
assembles); bridge/demo_head.py builds the Blender objects from it."""
