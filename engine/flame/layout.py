"""The FLAME channel layout: expression coefficients Exp1..ExpK, then the jaw rotation.

Expression channels carry the names of the shape keys the official FLAME Blender add-on
creates (Exp1..Exp100, no zero padding), so they bind to its heads and ours by name. The jaw
is an axis-angle vector in radians in FLAME's model frame, which is the jaw bone's rest frame
on the heads we build (bridge/flame_head.py); the bridge writes it to the jaw bone.
Torch-free: Blender imports this at binding time.
"""
from __future__ import annotations

import numpy as np

from ..core.channels import ChannelLayout

MAX_EXPRESSIONS = 100  # FLAME's expression space (the last 100 columns of shapedirs)
MAX_IDENTITY_SHAPES = 300  # FLAME's identity space (the first 300 columns of shapedirs)
JAW_CHANNELS: tuple[str, ...] = ("jaw_rot_x", "jaw_rot_y", "jaw_rot_z")


def expression_name(index: int) -> str:
    """The channel / shape-key name of 0-based expression component `index`."""
    return f"Exp{index + 1}"


def shape_name(index: int) -> str:
    """The shape-key name of 0-based identity component `index` (official add-on naming)."""
    return f"Shape{index + 1}"


def flame_layout(n_expression: int = 50) -> ChannelLayout:
    """The layout of a FLAME-space model with `n_expression` expression coefficients plus jaw."""
    if not 1 <= n_expression <= MAX_EXPRESSIONS:
        raise ValueError(f"a FLAME layout has 1 to {MAX_EXPRESSIONS} expression channels, not {n_expression}")
    return ChannelLayout("flame", tuple(expression_name(i) for i in range(n_expression)) + JAW_CHANNELS)


def jaw_columns(layout: ChannelLayout) -> tuple[int, int, int] | None:
    """Face columns of the jaw rotation (x, y, z), or None when the layout has no jaw."""
    if layout.kind != "flame" or not all(name in layout.face for name in JAW_CHANNELS):
        return None
    return tuple(layout.face.index(name) for name in JAW_CHANNELS)


def expression_columns(layout: ChannelLayout) -> list[int]:
    """Face columns of Exp1, Exp2, ... ExpK (up to the first missing number)."""
    columns = {name: column for column, name in enumerate(layout.face)}
    found = []
    while expression_name(len(found)) in columns:
        found.append(columns[expression_name(len(found))])
    return found


def split_face(layout: ChannelLayout, face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, F) face values of a FLAME layout -> expression (T, K) in Exp order, jaw (T, 3)."""
    jaw = jaw_columns(layout)
    if jaw is None:
        raise ValueError("the layout has no jaw rotation channels")
    face = np.asarray(face)
    return face[:, expression_columns(layout)], face[:, list(jaw)]


def join_face(layout: ChannelLayout, expression: np.ndarray, jaw: np.ndarray) -> np.ndarray:
    """The inverse of split_face: (T, F) float32 face values of `layout`."""
    columns = expression_columns(layout)
    jaw_cols = jaw_columns(layout)
    if jaw_cols is None or expression.shape[1] != len(columns):
        raise ValueError("the values do not fit the layout's expression and jaw channels")
    face = np.zeros((expression.shape[0], len(layout.face)), np.float32)
    face[:, columns] = expression
    face[:, list(jaw_cols)] = jaw
    return face
