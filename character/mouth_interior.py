"""Inner mouth of the demo head: lip linings, a mouth bag and two rows of teeth (pure numpy).

The bag is a tube of loops grown from the rim of the lip opening back into the head and
closed at the throat, so an open mouth shows a dark cavity instead of the inside of the
skin. Loops are described relative to the rim: how far back, how far the upper and lower
walls spread from the lip line, how wide, and how much the lip's front-to-back curve is
flattened (deep loops are flat).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh_parts import loop_cap, loop_strip, swept_tube

# (depth behind the rim, wall spread from the lip line, width scale, curve flattening)
BAG_LOOPS = (
    (0.0025, 0.0007, 0.98, 0.0),
    (0.0055, 0.0035, 0.95, 0.2),
    (0.0110, 0.0100, 0.95, 0.5),
    (0.0220, 0.0140, 1.00, 0.8),
    (0.0360, 0.0120, 0.85, 1.0),
    (0.0480, 0.0060, 0.50, 1.0),
)
THROAT_DEPTH = 0.052

ARCH_HALF_WIDTH = 0.021
ARCH_DEPTH = 0.017          # how far the last teeth sit behind the front ones
ARCH_SEGMENTS = 16


@dataclass
class MouthInterior:
    points: np.ndarray
    faces: list
    side: np.ndarray        # +1 upper (moves with the skull), -1 lower (with the jaw), 0 between
    mouth_u: np.ndarray     # -1..1 across the mouth (corner to corner)
    depth: np.ndarray       # metres behind the lip rim
    is_teeth: np.ndarray
    n_bag_faces: int        # faces before this are the bag, the rest are teeth


def _middle_of_upper_lip(rim_points):
    """The rim runs corner, upper edge, corner, lower edge back: its quarter is the middle
    of the upper lip (the rim is symmetric, with an odd number of upper interior points)."""
    return rim_points[len(rim_points) // 4]


def _bag(rim_points, rim_side, rim_u, first):
    centre = _middle_of_upper_lip(rim_points)
    pts, side, u, depth = [], [], [], []
    spread_shape = np.sqrt(np.clip(1.0 - rim_u ** 2, 0.0, 1.0))
    for back, spread, width, flatten in BAG_LOOPS:
        p = rim_points.copy()
        p[:, 0] *= width
        p[:, 1] = p[:, 1] + (centre[1] - p[:, 1]) * flatten + back
        p[:, 2] += rim_side * spread * spread_shape
        pts.append(p)
        side.append(rim_side)
        u.append(rim_u)
        depth.append(np.full(len(p), back))
    throat = np.array([[0.0, centre[1] + THROAT_DEPTH, centre[2]]])
    pts = np.concatenate(pts + [throat])
    n = len(rim_points)
    loops = [first + k * n + np.arange(n) for k in range(len(BAG_LOOPS))]
    return (pts, loops, np.concatenate(side + [[0]]), np.concatenate(u + [[0.0]]),
            np.concatenate(depth + [[THROAT_DEPTH]]))


def _teeth_row(front_centre, top, bottom, thickness, first):
    """One row of teeth: a rounded slab swept along a parabolic dental arch."""
    x = np.linspace(-ARCH_HALF_WIDTH, ARCH_HALF_WIDTH, ARCH_SEGMENTS + 1)
    path = np.stack([x, front_centre[1] + ARCH_DEPTH * (x / ARCH_HALF_WIDTH) ** 2,
                     np.full_like(x, front_centre[2])], axis=1)
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    up = np.array([0.0, 0.0, 1.0])
    outward = np.cross(up, tangent)  # points to the front of the arch
    frames = np.stack([np.broadcast_to(up, outward.shape), -outward], axis=1)
    h0, h1 = bottom - front_centre[2], top - front_centre[2]
    r = 0.3 * thickness
    section = np.array([[h0, r], [h0 + r, 0.0], [h1 - r, 0.0], [h1, r], [h1, thickness - r],
                        [h1 - r, thickness], [h0 + r, thickness], [h0, thickness - r]])
    return swept_tube(path, section, frames, first)


def build_mouth_interior(rim_points: np.ndarray, rim_side: np.ndarray, rim_u: np.ndarray,
                         rim_indices: np.ndarray, first: int) -> MouthInterior:
    """Bag and teeth behind a lip opening whose rim (loop order: upper edge along +x, then
    the lower edge back) has the given positions, sides (+1/-1/0 at corners) and indices."""
    bag_pts, loops, side, u, depth = _bag(rim_points, rim_side, rim_u, first)
    faces = loop_strip(rim_indices, loops[0])
    for a, b in zip(loops[:-1], loops[1:]):
        faces += loop_strip(a, b)
    faces += loop_cap(loops[-1], first + len(bag_pts) - 1)
    n_bag_faces = len(faces)
    is_teeth = [np.zeros(len(bag_pts), dtype=bool)]
    pts = [bag_pts]
    lip_line = _middle_of_upper_lip(rim_points)
    rows = (  # (side, front of the arch behind the lip line, top, bottom)
        (1, 0.0080, lip_line[2] + 0.0100, lip_line[2] + 0.0010),
        (-1, 0.0100, lip_line[2] - 0.0025, lip_line[2] - 0.0110),
    )
    start = first + len(bag_pts)
    for row_side, back, top, bottom in rows:
        front = lip_line + np.array([0.0, back, 0.0])
        t_pts, t_faces = _teeth_row(front, top, bottom, 0.0055, start)
        pts.append(t_pts)
        faces += t_faces
        side = np.concatenate([side, np.full(len(t_pts), row_side)])
        u = np.concatenate([u, np.zeros(len(t_pts))])
        depth = np.concatenate([depth, np.full(len(t_pts), back)])
        is_teeth.append(np.ones(len(t_pts), dtype=bool))
        start += len(t_pts)
    return MouthInterior(np.concatenate(pts), faces, side, u, depth, np.concatenate(is_teeth), n_bag_faces)
