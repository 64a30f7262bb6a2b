"""The range each channel may take on the character, for the sampler to keep on every step
(GenerationRequest.face_range / head_range, engine/generation/key_easing.py).

- Face (an ARKit-named layout): a bound shape key's slider range (slider_min .. slider_max, [0, 1]
  unless the character's author set another) divided by the mapping's gain, the narrowest where a
  channel drives several keys, [0, 1] for channels bound to nothing. So a
  generated take never leaves the character's own sliders, and bridge/takes.py widens a slider
  only for an animator's key beyond it (the in-painting meets keys exactly). Other layouts
  (FLAME coefficients, a vertex-space model's drive) keep the engine's default: unbounded.
- Head: the neck bone's enabled Limit Rotation constraints in Local Space, per axis where the
  constraint limits it (several constraints: the tightest); None without one. The head channels
  are an axis-angle vector in the bone's rest frame; each of its components is bounded by the
  Euler limit of the same axis, which is the same rotation to first order (the gap is of the
  order of the product of two angles: 0.1 degrees for a head turned 5 degrees on two axes).
"""
from __future__ import annotations

import bpy
import numpy as np

from .binding import Binding

_AXES = "xyz"


def face_range(binding: Binding) -> np.ndarray | None:
    """(F, 2) low and high per face channel of an ARKit layout; None for other layouts."""
    if binding.layout.kind != "arkit":
        return None
    bounds = np.tile([0.0, 1.0], (len(binding.layout.face), 1))
    if binding.mapping is None:
        return bounds
    blocks = binding.key.key_blocks
    for column, channel in enumerate(binding.layout.face):
        # A key driven at gain g stays in its slider range while the channel stays in range / g;
        # with several keys, in all of them.
        spans = [sorted((blocks[t.name].slider_min / t.gain, blocks[t.name].slider_max / t.gain))
                 for t in binding.mapping.targets_of(channel) if not t.bone and t.name in blocks]
        if spans:
            low, high = max(span[0] for span in spans), min(span[1] for span in spans)
            bounds[column] = (low, high) if low <= high else (spans[0][0], spans[0][1])
    return bounds


def _limit_rotations(bone: bpy.types.PoseBone) -> list:
    return [c for c in bone.constraints if c.type == 'LIMIT_ROTATION' and not c.mute and c.influence > 0
            and c.owner_space == 'LOCAL']


def head_range(binding: Binding) -> np.ndarray | None:
    """(3, 2) radians per neck axis from the neck bone's Limit Rotation, infinite where it sets
    none; None when it has none."""
    if not binding.has_head:
        return None
    limits = _limit_rotations(binding.armature_obj.pose.bones[binding.neck_bone])
    if not limits:
        return None
    bounds = np.tile([-np.inf, np.inf], (3, 1))
    for constraint in limits:
        for axis, name in enumerate(_AXES):
            if getattr(constraint, f"use_limit_{name}"):
                low, high = getattr(constraint, f"min_{name}"), getattr(constraint, f"max_{name}")
                bounds[axis] = max(bounds[axis, 0], low), min(bounds[axis, 1], high)
    bounds[:, 0] = np.minimum(bounds[:, 0], bounds[:, 1])  # limits that exclude each other: the upper one
    return bounds
