"""Vertex colours of the demo head (pure numpy): skin, lips, eyebrows, a short haircut,
the mouth's inside and the teeth. Colours are linear RGB."""
from __future__ import annotations

import numpy as np

from .falloff import smoothstep
from .head_shape import lips_distance

SKIN = np.array([0.62, 0.42, 0.33])
LIPS = np.array([0.55, 0.25, 0.23])
WET_LIP = np.array([0.40, 0.15, 0.14])   # where the lips meet: darker, so the mouth line reads
BROW = np.array([0.16, 0.10, 0.07])
HAIR = np.array([0.075, 0.05, 0.035])
MOUTH = np.array([0.22, 0.05, 0.05])
TEETH = np.array([0.85, 0.82, 0.74])



def eyebrow_weight(points: np.ndarray) -> np.ndarray:
    """An arch above each eye, thick at the inner end and tapering outward."""
    u = (np.abs(points[:, 0]) - 0.011) / 0.043
    cu = np.clip(u, 0.0, 1.0)
    centre = 0.2355 + 0.0065 * np.sin(np.pi * cu ** 0.8)
    half = 0.0050 * (1.0 - 0.5 * cu)
    across = smoothstep(1.6 * half, 0.3 * half, np.abs(points[:, 2] - centre))
    along = smoothstep(-0.08, 0.1, u) * smoothstep(1.08, 0.88, u)
    return 0.85 * across * along * smoothstep(-0.05, -0.065, points[:, 1])


def hair_weight(points: np.ndarray) -> np.ndarray:
    """A close-cropped haircut: above a hairline that is high on the forehead, dips at the
    temples, runs above the ears and drops to the nape."""
    around = np.abs(np.arctan2(points[:, 0], -points[:, 1])) / np.pi   # 0 front .. 1 back
    knots_t = np.array([0.0, 0.2, 0.34, 0.5, 0.62, 0.8, 1.0])
    knots_z = np.array([0.298, 0.288, 0.265, 0.246, 0.222, 0.185, 0.170])
    hairline = np.interp(around, knots_t, knots_z)
    return smoothstep(hairline - 0.005, hairline + 0.008, points[:, 2])


def vertex_colors(points: np.ndarray, is_skin: np.ndarray, is_mouth: np.ndarray, is_teeth: np.ndarray,
                  lip_edge: np.ndarray) -> np.ndarray:
    """(N, 4) RGBA. is_skin marks the outer skin (not ears, lids' linings, mouth or teeth)."""
    front = smoothstep(-0.05, -0.07, points[:, 1])
    vermilion = smoothstep(0.0012, 0.0, lips_distance(points)) * front * is_skin
    c = SKIN + (LIPS - SKIN) * vermilion[:, None]
    c = c + (BROW - c) * (eyebrow_weight(points) * is_skin)[:, None]
    c = c + (HAIR - c) * (hair_weight(points) * is_skin)[:, None]
    c[lip_edge] = WET_LIP
    c[is_mouth] = MOUTH
    c[is_teeth] = TEETH
    return np.concatenate([c, np.ones((len(c), 1))], axis=1)
