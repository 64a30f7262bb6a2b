"""The demo head's skin as an implicit surface, and ray casting onto it (pure numpy).

The shape is a smooth union of a few anatomical primitives (cranium, midface, jaw, nose,
lips, cheekbones, brow ridge, eyelid shells, neck) with eye sockets carved out. A signed
distance is negative inside. The primitives are only approximate distances (ellipsoids), so
the caster brackets the surface by marching and then bisects, instead of sphere tracing.
All lengths are metres; x is the character's left, -y the front, z up.
"""
from __future__ import annotations

import numpy as np

# Landmarks shared with the mesh builder (eyes sit inside the lid shells).
EYE_CENTER_L = np.array([0.0320, -0.0660, 0.2220])
EYE_RADIUS = 0.0122
LID_SHELL_RADIUS = 0.0136
NECK_AXIS_BOTTOM = np.array([0.0, 0.016, -0.05])
NECK_AXIS_TOP = np.array([0.0, -0.004, 0.165])


def smooth_min(a, b, k):
    """Polynomial smooth minimum: a union whose crease is rounded over a width k."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def smooth_subtract(a, b, k):
    """Carve volume b out of a, rounding the rim over a width k."""
    return -smooth_min(-a, b, k)


# Primitives take the points as a tuple of coordinate arrays (x, y, z): whole-array
# arithmetic per coordinate is several times faster than reducing over an (N, 3) axis.

def ellipsoid(p, center, radii):
    q = [(p[k] - center[k]) / radii[k] for k in range(3)]
    k0 = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    k1 = np.sqrt((q[0] / radii[0]) ** 2 + (q[1] / radii[1]) ** 2 + (q[2] / radii[2]) ** 2)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)


def sphere(p, center, radius):
    return np.sqrt((p[0] - center[0]) ** 2 + (p[1] - center[1]) ** 2 + (p[2] - center[2]) ** 2) - radius


def round_cone(p, a, b, ra, rb):
    """A capsule whose radius goes linearly from ra at a to rb at b."""
    ab = np.asarray(b) - np.asarray(a)
    d = [p[k] - a[k] for k in range(3)]
    t = np.clip((d[0] * ab[0] + d[1] * ab[1] + d[2] * ab[2]) / (ab @ ab), 0.0, 1.0)
    e = [d[k] - t * ab[k] for k in range(3)]
    return np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) - (ra + (rb - ra) * t)


def _coords(p):
    """Contiguous float32 coordinate arrays: single precision (0.1 micrometre at head scale)
    halves the memory traffic, which is what the field's evaluation time is made of."""
    p = np.asarray(p)
    return tuple(np.ascontiguousarray(p[..., k], dtype=np.float32) for k in range(3))


def head_sdf(points: np.ndarray) -> np.ndarray:
    """Signed distance (approximate, metres) of points (..., 3) to the head-and-neck skin."""
    p = _coords(points)
    m = (np.abs(p[0]), p[1], p[2])  # folded onto the left side, for primitives in pairs
    cranium = ellipsoid(p, (0.0, 0.010, 0.252), (0.074, 0.094, 0.086))
    forehead = ellipsoid(p, (0.0, -0.030, 0.262), (0.061, 0.058, 0.062))
    d = smooth_min(cranium, forehead, 0.02)
    face = ellipsoid(p, (0.0, -0.016, 0.178), (0.064, 0.072, 0.072))
    d = smooth_min(d, face, 0.025)
    midface = ellipsoid(p, (0.0, -0.032, 0.198), (0.055, 0.056, 0.048))
    d = smooth_min(d, midface, 0.02)
    cheekbone = ellipsoid(m, (0.046, -0.050, 0.204), (0.015, 0.020, 0.011))
    d = smooth_min(d, cheekbone, 0.016)
    cheek = ellipsoid(m, (0.032, -0.064, 0.182), (0.018, 0.016, 0.017))
    d = smooth_min(d, cheek, 0.014)
    d = smooth_min(d, _jaw(p), 0.02)
    buccal = ellipsoid(m, (0.038, -0.054, 0.160), (0.016, 0.020, 0.020))
    d = smooth_min(d, buccal, 0.02)
    chin = ellipsoid(p, (0.0, -0.0805, 0.1145), (0.019, 0.0125, 0.0125))
    d = smooth_min(d, chin, 0.02)
    muzzle = ellipsoid(p, (0.0, -0.069, 0.150), (0.036, 0.024, 0.028))
    d = smooth_min(d, muzzle, 0.012)
    philtrum = round_cone(m, (0.0048, -0.0928, 0.1520), (0.0058, -0.0912, 0.1590), 0.0014, 0.0012)
    d = smooth_min(d, philtrum, 0.003)
    brow = round_cone(m, (0.045, -0.072, 0.241), (0.0, -0.082, 0.239), 0.005, 0.0075)
    d = smooth_min(d, brow, 0.012)
    socket = sphere(m, (0.031, -0.083, 0.223), 0.0145)
    d = smooth_subtract(d, socket, 0.008)
    lid_shell = sphere(m, EYE_CENTER_L, LID_SHELL_RADIUS)
    d = smooth_min(d, lid_shell, 0.005)
    d = smooth_min(d, _nose(p, m), 0.006)
    d = smooth_min(d, _lips(p), 0.004)
    nape = ellipsoid(m, (0.040, 0.022, 0.150), (0.020, 0.030, 0.040))
    d = smooth_min(d, nape, 0.02)
    neck = round_cone(p, NECK_AXIS_BOTTOM, NECK_AXIS_TOP, 0.055, 0.046)
    d = smooth_min(d, neck, 0.024)
    chest = ellipsoid(p, (0.0, 0.012, -0.040), (0.080, 0.062, 0.050))  # where the neck meets the shoulders
    return smooth_min(d, chest, 0.03)


def _jaw(p):
    """The lower face: an ellipsoid narrowed toward the chin (space squeezed in x below the
    mouth), so the jaw line tapers smoothly into the chin with no crease at the midline."""
    t = np.clip((p[2] - 0.095) / 0.065, 0.0, 1.0)
    taper = 0.62 + 0.38 * t * t * (3.0 - 2.0 * t)
    d = ellipsoid((p[0] / taper, p[1], p[2]), (0.0, -0.025, 0.140), (0.054, 0.058, 0.040))
    return d * taper


def _nose(p, m):
    dorsum = round_cone(p, (0.0, -0.0805, 0.221), (0.0, -0.0985, 0.182), 0.0045, 0.0075)
    tip = ellipsoid(p, (0.0, -0.1005, 0.1755), (0.0085, 0.0085, 0.0080))
    base = ellipsoid(p, (0.0, -0.0880, 0.1720), (0.0140, 0.0100, 0.0120))
    ala = ellipsoid(m, (0.0125, -0.0895, 0.1675), (0.0070, 0.0078, 0.0068))
    d = smooth_min(dorsum, tip, 0.006)
    d = smooth_min(d, base, 0.006)
    return smooth_min(d, ala, 0.005)


def _lip_parts(p):
    """Signed distances to the upper lip (with a small central tubercle) and the fuller lower lip."""
    upper = ellipsoid(p, (0.0, -0.0877, 0.1452), (0.0240, 0.0094, 0.0060))
    tubercle = ellipsoid(p, (0.0, -0.0898, 0.1437), (0.0055, 0.0055, 0.0042))
    lower = ellipsoid(p, (0.0, -0.0858, 0.1342), (0.0215, 0.0094, 0.0064))
    return smooth_min(upper, tubercle, 0.002), lower


def _lips(p):
    return np.minimum(*_lip_parts(p))


def lips_distance(points: np.ndarray) -> np.ndarray:
    """Distance to the lips alone: near zero on the red of the lips, positive elsewhere."""
    return _lips(_coords(points))


def lip_parting(points: np.ndarray) -> np.ndarray:
    """Negative where the upper lip is nearer than the lower, positive below: its zero on the
    skin is the line where the lips meet."""
    upper, lower = _lip_parts(_coords(points))
    return upper - lower


def cast_rays(origins: np.ndarray, directions: np.ndarray, r_start: float = 0.03,
              r_max: float = 0.2, step: float = 0.003, bisections: int = 6) -> np.ndarray:
    """Distance along each ray (origins inside the head) to where it first leaves the skin.

    March outward to bracket the crossing: deep inside, strides follow the (approximate)
    distance, with a margin for how much the smooth unions overstate depth; near the skin
    they shrink to `step`, small enough not to jump over a thin gap in the skin. Then halve
    the bracket a few times and interpolate linearly inside it."""
    origins = np.ascontiguousarray(np.broadcast_to(origins, directions.shape))
    n = len(origins)
    r = np.full(n, r_start)
    f = head_sdf(origins + r[:, None] * directions)
    if np.any(f > 0.0):
        raise ValueError("a ray starts outside the head")
    lo, hi, f_lo, f_hi = r.copy(), r.copy(), f.copy(), f.copy()
    pending = np.arange(n)
    while pending.size:
        r_new = r[pending] + np.maximum(step, 0.6 * -f[pending] - 0.006)
        if np.any(r_new > r_max):
            raise ValueError("a ray from inside the head never left the skin")
        f_new = head_sdf(origins[pending] + r_new[:, None] * directions[pending])
        out = f_new > 0.0
        done = pending[out]
        lo[done], f_lo[done] = r[done], f[done]
        hi[done], f_hi[done] = r_new[out], f_new[out]
        r[pending], f[pending] = r_new, f_new
        pending = pending[~out]
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        f_mid = head_sdf(origins + mid[:, None] * directions)
        out = f_mid > 0.0
        hi, f_hi = np.where(out, mid, hi), np.where(out, f_mid, f_hi)
        lo, f_lo = np.where(out, lo, mid), np.where(out, f_lo, f_mid)
    return lo + (hi - lo) * f_lo / np.minimum(f_lo - f_hi, -1e-12)
