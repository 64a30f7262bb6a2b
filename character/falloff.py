"""Smooth weight profiles shared by the demo head's fields (pure numpy)."""
import numpy as np


def smoothstep(edge0, edge1, x):
    """0 at edge0, 1 at edge1, smooth (C1) in between; edges may be given in either order."""
    t = np.clip((np.asarray(x, dtype=float) - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def bump(t):
    """1 at 0, falling smoothly to exactly 0 at |t| = 1 (a compactly supported weight)."""
    return np.clip(1.0 - np.asarray(t) ** 2, 0.0, None) ** 3
