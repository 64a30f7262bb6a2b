"""The demo head's skin as a quad grid laid on the implicit surface (pure numpy).

Each grid column is a half-plane section of the head at one angle around the vertical
axis (dense in the face, sparse at the back). Along a column the skin is a polyline found by
ray casting: rays from the head centre down to the jaw line, then horizontal rays from the
neck axis down to the cut at the neck base. On the head, rows are spaced evenly in polar
angle between anchor lines (forehead, eye line, lip crease, chin, jaw line), so features
fall on rows and rows stay level across the nose; on the neck they are even in length.

The eye lines and the lip crease are split into two vertex rows (upper and lower lid, upper
and lower lip), which makes real openings. A skin vertex is (column, arc length): opening the
eyes or closing them is just moving vertices along their column.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .head_shape import NECK_AXIS_BOTTOM, NECK_AXIS_TOP, cast_rays, lip_parting

RAY_CENTER = np.array([0.0, 0.005, 0.210])
N_COLUMNS = 128
HEAD_RAYS = 140
NECK_RAYS = 40

# Face landmarks on the skin that the grid is anchored to (left side; the right mirrors).
MEDIAL_CANTHUS = np.array([0.0160, -0.0740, 0.2185])
LATERAL_CANTHUS = np.array([0.0460, -0.0590, 0.2205])
MOUTH_CORNER = np.array([0.0240, -0.0830, 0.1400])
STOMION = np.array([0.0, -0.0950, 0.1400])

# Row counts between consecutive anchors: pole, forehead, eye line, lip crease, chin,
# jaw line, neck base.
ROWS_PER_SPAN = (18, 16, 34, 10, 12, 16)
FOREHEAD_ALPHA = np.radians(60.0)

# Eye opening at rest, as arc length off the closed-lid line (the blink closes it back).
UPPER_LID_OPENING = 0.0066
LOWER_LID_OPENING = 0.0030
LID_FALLOFF = 3.0  # skin above/below the lid follows it over this many openings
LIP_REST_GAP = 0.0005  # each lip's offset from the crease at rest: lips nearly touch


def column_angles(n_columns: int = N_COLUMNS) -> np.ndarray:
    """Angles around the vertical axis (0 = front, + = character's left), mirror-symmetric."""
    half = n_columns // 2
    u = np.arange(half + 1) / half
    left = np.pi * (0.55 * u + 0.45 * u ** 3)
    return np.concatenate([left, -left[-2:0:-1]])


def mirror_column(i, n_columns: int = N_COLUMNS):
    return (n_columns - np.asarray(i)) % n_columns


def polar_direction(theta, alpha):
    """Unit vectors at polar angle alpha from +z, turned theta from the front (-y) toward +x."""
    theta, alpha = np.broadcast_arrays(theta, alpha)
    return np.stack([np.sin(alpha) * np.sin(theta), -np.sin(alpha) * np.cos(theta), np.cos(alpha)], axis=-1)


def polar_angles_of(point):
    """(theta, alpha) of a point as seen from the ray centre."""
    d = np.asarray(point) - RAY_CENTER
    return np.arctan2(d[0], -d[1]), np.arctan2(np.hypot(d[0], d[1]), d[2])


def junction_angle(theta):
    """Polar angle where head rays hand over to neck rays: low under the chin, high at the nape."""
    return np.radians(125.0 + 25.0 * 0.5 * (1.0 + np.cos(theta)))


def neck_axis_point(z):
    t = (np.asarray(z) - NECK_AXIS_BOTTOM[2]) / (NECK_AXIS_TOP[2] - NECK_AXIS_BOTTOM[2])
    return NECK_AXIS_BOTTOM + t[..., None] * (NECK_AXIS_TOP - NECK_AXIS_BOTTOM)


@dataclass
class Profiles:
    """Per column: skin polyline from the crown to the neck base, and its arc length."""

    thetas: np.ndarray        # (C,)
    points: np.ndarray        # (C, M, 3)
    arc: np.ndarray           # (C, M)
    head_alphas: np.ndarray   # (C, HEAD_RAYS) polar angles of the head part of each polyline

    def sample(self, columns: np.ndarray, arcs: np.ndarray) -> np.ndarray:
        """Points at given arc lengths along given columns' polylines."""
        out = np.empty((len(columns), 3))
        for c in np.unique(columns):
            sel = columns == c
            for k in range(3):
                out[sel, k] = np.interp(arcs[sel], self.arc[c], self.points[c, :, k])
        return out


def cast_profiles(thetas: np.ndarray) -> Profiles:
    n = len(thetas)
    alphas = junction_angle(thetas)[:, None] * np.linspace(0.0, 1.0, HEAD_RAYS)[None, :]
    dirs = polar_direction(thetas[:, None], alphas).reshape(-1, 3)
    origins = np.broadcast_to(RAY_CENTER, dirs.shape)
    head = origins + cast_rays(origins, dirs, r_start=0.04)[:, None] * dirs
    head = head.reshape(n, HEAD_RAYS, 3)
    # Neck rays start just below the lowest head hit, so the polyline never folds back.
    z_top = head[:, :, 2].min(axis=1) - 0.003
    zs = z_top[:, None] * np.linspace(1.0, 0.0, NECK_RAYS)[None, :]
    n_origins = neck_axis_point(zs).reshape(-1, 3)
    n_dirs = polar_direction(thetas[:, None], np.full_like(zs, np.pi / 2)).reshape(-1, 3)
    neck = n_origins + cast_rays(n_origins, n_dirs, r_start=0.03)[:, None] * n_dirs
    neck = neck.reshape(n, NECK_RAYS, 3)
    neck[:, -1, 2] = 0.0  # the cut at the neck base is exactly flat
    points = np.concatenate([head, neck], axis=1)
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)
    arc = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)
    return Profiles(thetas, points, arc, alphas)


def _eye_line_alpha(theta):
    """Closed-lid line: from the medial to the lateral canthus, level beyond them."""
    t_m, a_m = polar_angles_of(MEDIAL_CANTHUS)
    t_l, a_l = polar_angles_of(LATERAL_CANTHUS)
    f = np.clip((np.abs(theta) - t_m) / (t_l - t_m), 0.0, 1.0)
    return a_m + (a_l - a_m) * f


def mouth_corner_theta() -> float:
    return float(polar_angles_of(MOUTH_CORNER)[0])


def eye_corner_thetas() -> tuple[float, float]:
    return float(polar_angles_of(MEDIAL_CANTHUS)[0]), float(polar_angles_of(LATERAL_CANTHUS)[0])


def _lip_crease_alpha(thetas: np.ndarray) -> np.ndarray:
    """Polar angle of the line where the lips meet, per column: where, going down the skin,
    the lower lip becomes nearer than the upper. Past the corners, the corner's value."""
    _, a0 = polar_angles_of(STOMION)
    corner = mouth_corner_theta()
    # Past the corners every column sees the corner's section: cast each distinct one once.
    clamped, which = np.unique(np.clip(thetas, -corner, corner), return_inverse=True)
    window = a0 + np.radians(np.linspace(-6.0, 6.0, 49))
    dirs = polar_direction(clamped[:, None], window[None, :]).reshape(-1, 3)
    origins = np.broadcast_to(RAY_CENTER, dirs.shape)
    hits = origins + cast_rays(origins, dirs, r_start=0.04, step=0.002)[:, None] * dirs
    parting = lip_parting(hits).reshape(len(clamped), -1)
    below = parting > 0.0
    k = np.clip(np.argmax(below, axis=1), 1, len(window) - 1)   # first sample past the line
    rows = np.arange(len(clamped))
    g0, g1 = parting[rows, k - 1], parting[rows, k]
    t = np.clip(g0 / np.minimum(g0 - g1, -1e-12), 0.0, 1.0)
    crease = window[k - 1] + t * (window[1] - window[0])
    if not below.any(axis=1).all():
        raise AssertionError("a column through the mouth never meets the lower lip")
    return crease[which]


def _blend_to_back(front, back, thetas):
    """Face anchors hold over the face and give way to evenly spread rows at the back."""
    w = np.clip((np.radians(125.0) - np.abs(thetas)) / np.radians(65.0), 0.0, 1.0)
    w = w * w * (3.0 - 2.0 * w)
    return back + (front - back) * w[:, None]


def anchor_alphas(thetas: np.ndarray) -> np.ndarray:
    """(C, 6) polar angles of the anchor lines: pole, forehead, eye line, lip crease, chin,
    jaw line (where the neck rays take over)."""
    n = len(thetas)
    junction = junction_angle(thetas)
    mouth = _lip_crease_alpha(thetas)
    front = np.stack([np.zeros(n), np.full(n, FOREHEAD_ALPHA), _eye_line_alpha(thetas), mouth,
                      mouth + 0.45 * (junction - mouth), junction], axis=1)
    spans = np.array(ROWS_PER_SPAN[:-1])
    even = np.concatenate([[0.0], np.cumsum(spans) / spans.sum()])
    back = junction[:, None] * even[None, :]
    return _blend_to_back(front, back, thetas)


def row_arcs(profiles: Profiles) -> np.ndarray:
    """(C, R+1) arc length of every row (row 0 is the crown pole). On the head rows are even
    in polar angle between anchors (so they stay level across columns and features do not
    shear them); on the neck they are even in arc length."""
    anchors = anchor_alphas(profiles.thetas)
    alphas = [np.zeros((len(anchors), 1))]
    for k, n in enumerate(ROWS_PER_SPAN[:-1]):
        t = np.arange(1, n + 1) / n
        alphas.append(anchors[:, k:k + 1] + (anchors[:, k + 1:k + 2] - anchors[:, k:k + 1]) * t[None, :])
    alphas = np.concatenate(alphas, axis=1)
    head = np.stack([np.interp(alphas[c], profiles.head_alphas[c], profiles.arc[c, :HEAD_RAYS])
                     for c in range(len(anchors))])
    t = np.arange(1, ROWS_PER_SPAN[-1] + 1) / ROWS_PER_SPAN[-1]
    top, bottom = profiles.arc[:, HEAD_RAYS - 1:HEAD_RAYS], profiles.arc[:, -1:]
    return np.concatenate([head, top + (bottom - top) * t[None, :]], axis=1)


EYE_ROW = sum(ROWS_PER_SPAN[:2])
MOUTH_ROW = sum(ROWS_PER_SPAN[:3])
N_ROWS = sum(ROWS_PER_SPAN)


@dataclass
class Slit:
    """A split row segment: corners shared, interior vertices doubled (upper keeps the grid
    vertex, lower is a copy)."""

    columns: np.ndarray        # corner, interior..., corner (ordered along +theta)
    upper: np.ndarray          # vertex indices, same order as columns
    lower: np.ndarray

    def boundary_loop(self) -> np.ndarray:
        """The opening's rim: along the upper edge, back along the lower edge."""
        return np.concatenate([self.upper, self.lower[-2:0:-1]])


@dataclass
class Skin:
    profiles: Profiles
    column: np.ndarray         # per vertex
    row: np.ndarray            # per vertex
    arc: np.ndarray            # per vertex, at rest (eyes open, lips nearly closed)
    arc_lids_closed: np.ndarray  # per vertex, with the eyelids shut
    faces: list                # quads and the crown's triangles, vertex index tuples
    mouth: Slit
    eye_l: Slit
    eye_r: Slit
    lip_side: np.ndarray       # +1 upper copy of the lip crease row, -1 lower copy, 0 else

    def positions(self, arcs=None) -> np.ndarray:
        return self.profiles.sample(self.column, self.arc if arcs is None else arcs)


def grid_index(i, j, n_columns: int = N_COLUMNS):
    """Vertex index of column i, row j >= 1 (row 0 is the single crown vertex 0)."""
    return 1 + (np.asarray(j) - 1) * n_columns + np.asarray(i) % n_columns


def _columns_between(a: int, b: int, n_columns: int = N_COLUMNS) -> np.ndarray:
    return np.arange(a, b + (1 if b >= a else n_columns + 1)) % n_columns


def _almond(thetas, theta_a, theta_b, skew):
    """A lid-opening profile: 0 at both corners, a skewed hump between them."""
    t = np.clip((np.abs(thetas) - theta_a) / (theta_b - theta_a), 0.0, 1.0)
    return np.sin(np.pi * t ** skew)


def build_skin() -> Skin:
    thetas = column_angles()
    profiles = cast_profiles(thetas)
    rows = row_arcs(profiles)
    nc = N_COLUMNS
    ii, jj = np.meshgrid(np.arange(nc), np.arange(1, N_ROWS + 1))
    column = np.concatenate([[0], ii.ravel()])
    row = np.concatenate([[0], jj.ravel()])
    arc = rows[column, row]

    i = np.arange(nc)
    crown = np.stack([np.zeros(nc, dtype=int), grid_index(i, 1), grid_index(i + 1, 1)], axis=1)
    jq, iq = np.meshgrid(np.arange(1, N_ROWS), i, indexing="ij")
    quads = np.stack([grid_index(iq, jq), grid_index(iq, jq + 1), grid_index(iq + 1, jq + 1),
                      grid_index(iq + 1, jq)], axis=-1)   # (rows - 1, columns, 4)

    def split(row_j, cols):
        """Double the interior of a row segment; quads below it use the copies."""
        nonlocal column, row, arc
        interior = cols[1:-1]
        start = len(column)
        copies = np.arange(start, start + len(interior))
        column = np.concatenate([column, interior])
        row = np.concatenate([row, np.full(len(interior), row_j)])
        arc = np.concatenate([arc, rows[interior, row_j]])
        below = quads[row_j - 1, cols[:-1]]          # their top edge lies on the split row
        originals = grid_index(interior, row_j)
        hit = below[..., None] == originals           # (quads, 4, interior)
        below = np.where(hit.any(-1), copies[np.argmax(hit, axis=-1)], below)
        quads[row_j - 1, cols[:-1]] = below
        upper = grid_index(cols, row_j)
        lower = np.concatenate([[upper[0]], copies, [upper[-1]]])
        return Slit(cols, upper, lower)

    corner = int(np.argmin(np.abs(thetas[: nc // 2] - mouth_corner_theta())))
    mouth = split(MOUTH_ROW, _columns_between(nc - corner, corner))
    t_a, t_b = eye_corner_thetas()
    ia = int(np.argmin(np.abs(thetas[: nc // 2] - t_a)))
    ib = int(np.argmin(np.abs(thetas[: nc // 2] - t_b)))
    eye_l = split(EYE_ROW, _columns_between(ia, ib))
    eye_r = split(EYE_ROW, _columns_between(int(mirror_column(ib)), int(mirror_column(ia))))
    faces = [tuple(f) for f in crown.tolist()] + [tuple(q) for q in quads.reshape(-1, 4).tolist()]

    lip_side = np.zeros(len(column), dtype=int)
    lip_side[mouth.upper[1:-1]] = 1
    lip_side[mouth.lower[1:-1]] = -1

    # Eyes open at rest: the lids slide apart along their columns; shutting them undoes it.
    arc_closed = arc.copy()
    arc = arc + _lid_opening(thetas, column, row, arc, rows[column, EYE_ROW], (eye_l, eye_r), ia, ib)

    # Lips rest a hair apart so the mouth line reads; the corners stay shut.
    gap = LIP_REST_GAP * np.clip(1.0 - (thetas[column] / thetas[corner]) ** 2, 0.0, 1.0)
    arc = arc - lip_side * gap
    arc_closed = arc_closed - lip_side * gap
    return Skin(profiles, column, row, arc, arc_closed, faces, mouth, eye_l, eye_r, lip_side)


def _lid_opening(thetas, column, row, arc, line, eyes, ia, ib):
    """Arc-length shift of every skin vertex that opens the eyes: the upper lid row moves up
    by an almond-shaped amount, the lower one down, and the skin beyond each follows with a
    falloff (slow enough that rows never cross)."""
    in_eye = np.isin(column, np.concatenate([eye.columns for eye in eyes]))
    theta = thetas[column]
    up_open = UPPER_LID_OPENING * _almond(theta, thetas[ia], thetas[ib], 0.85) * in_eye
    low_open = LOWER_LID_OPENING * _almond(theta, thetas[ia], thetas[ib], 1.25) * in_eye
    is_lower_copy = np.zeros(len(column), dtype=bool)
    for eye in eyes:
        is_lower_copy[eye.lower[1:-1]] = True
    above = (row < EYE_ROW) | ((row == EYE_ROW) & ~is_lower_copy)
    dist = np.abs(arc - line)

    def follow(opening):
        reach = LID_FALLOFF * np.maximum(opening, 1e-9)
        return opening * np.clip(1.0 - dist / reach, 0.0, 1.0) ** 2

    return np.where(above, -follow(up_open), follow(low_open))
