"""The procedural demo head: pure-numpy geometry (demo_head_geometry and the modules it
assembles) and the Blender objects built from it (demo_head, needs bpy)."""
