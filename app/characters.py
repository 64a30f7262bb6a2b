"""Adding a character to the scene: the procedural demo head, or a FLAME head from the animator's
own FLAME model file."""
from __future__ import annotations

import bpy

from ..bridge.demo_head import build_demo_head
from ..bridge.flame_head import build_flame_head, head_name_for
from ..engine.flame.model import load_flame


def add_demo_head(context: bpy.types.Context, location) -> tuple[bpy.types.Object, bpy.types.Object]:
    """The demo head and its rig at `location`."""
    return build_demo_head(context, location=location)


def add_flame_head(context: bpy.types.Context, path: str, n_expression: int, n_shape: int,
                   location) -> tuple[bpy.types.Object, bpy.types.Object]:
    """A FLAME head from the file at `path`; the file is read and checked before the scene changes."""
    model = load_flame(path)
    return build_flame_head(context, model, n_expression=n_expression, n_shape=n_shape, name=head_name_for(path),
                            location=location, source=path)
