"""Stylised ears of the demo head (pure numpy).

An ear is a closed shell: a front surface with the relief of a rim (helix), a ridge inside it
(antihelix) and a bowl (concha), rolled over at the edge into a flatter back that sinks into
the side of the head. The ear flares out at the back and leans back a little.
"""
from __future__ import annotations

import numpy as np

from .falloff import bump
from .mesh_parts import loop_cap, loop_strip, outward_faces

EAR_CENTRE_L = np.array([0.0640, 0.0140, 0.2050])
HALF_HEIGHT = 0.031
HALF_WIDTH = 0.0165
FLARE = np.radians(25.0)
LEAN_BACK = np.radians(14.0)
N_AROUND = 28
FRONT_RINGS = (0.2, 0.4, 0.55, 0.7, 0.82, 0.92, 1.0)
BACK_RINGS = (0.97, 0.8, 0.5)


def _frame(sign: float):
    normal = np.array([sign * np.cos(FLARE), -np.sin(FLARE), 0.0])
    up = np.array([0.0, np.sin(LEAN_BACK), np.cos(LEAN_BACK)])
    up -= normal * (up @ normal)
    up /= np.linalg.norm(up)
    back = np.cross(up, normal) * sign
    return normal, up, back


def _relief(u, v):
    """Height of the front surface above the ear's base plane (metres)."""
    attached = 0.5 * (1.0 - np.cos(u))   # 0 at the front edge (toward the face), 1 at the back
    rim = 0.0035 * bump((v - 0.93) / 0.11) * (0.3 + 0.7 * attached)
    antihelix = 0.0022 * bump((v - 0.66) / 0.12) * attached
    bowl = -0.0050 * np.clip(1.0 - (v / 0.55) ** 2, 0.0, 1.0) ** 2
    return 0.0055 + rim + antihelix + bowl


def build_ear(side: str, first: int):
    """Points and faces of one ear ('L' or 'R'); vertex indices start at `first`."""
    sign = 1.0 if side == "L" else -1.0
    centre = EAR_CENTRE_L * np.array([sign, 1.0, 1.0])
    normal, up, back = _frame(sign)
    u = np.linspace(0.0, 2.0 * np.pi, N_AROUND, endpoint=False)
    width = HALF_WIDTH * (1.0 + 0.18 * np.sin(u))   # wider at the top than the lobe
    outline = np.cos(u)[:, None] * width[:, None] * back + np.sin(u)[:, None] * HALF_HEIGHT * up
    rings = [centre + v * outline + _relief(u, v)[:, None] * normal for v in FRONT_RINGS]
    rings.append(centre + 1.04 * outline + 0.0030 * normal)          # the rolled edge
    rings += [centre + v * outline - 0.0020 * normal for v in BACK_RINGS]
    front_centre = centre + _relief(np.zeros(1), np.zeros(1))[0] * normal
    back_centre = centre - 0.0040 * normal
    points = np.concatenate([[front_centre], *rings, [back_centre]])
    loops = [first + 1 + k * N_AROUND + np.arange(N_AROUND) for k in range(len(rings))]
    faces = [(first, int(loops[0][i]), int(loops[0][(i + 1) % N_AROUND])) for i in range(N_AROUND)]
    for a, b in zip(loops[:-1], loops[1:]):
        faces += loop_strip(a, b)
    faces += loop_cap(loops[-1], first + len(points) - 1)
    return points, outward_faces(points, faces, first)
