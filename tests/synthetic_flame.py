"""A synthetic model in the exact FLAME file layout, for tests (the real file cannot be had here).

Same keys, dtypes and shapes as FLAME 2020/2023 (v_template 5023x3 float64, f 9976x3 uint32,
shapedirs 5023x3x400, posedirs 5023x3x36, J_regressor 5x5023 scipy csc, weights 5023x5,
kintree_table 2x5 with 2**32 - 1 as the root's parent, plus J, bs_style, bs_type). The mesh is a
closed head ellipsoid with a mouth slit and two eyeballs; bases are random but smooth (random
low-frequency Fourier features of the template positions); skinning weights are smooth ramps
(root: lower neck, jaw: lower front face, eyes: eyeballs, neck: the rest) with exact zeros.
`small=True` gives the same structure on a coarser mesh (246 vertices) for Blender tests.
"""
from __future__ import annotations

import pickle
import sys
import types
from pathlib import Path

import numpy as np

ROOT_PARENT = 4294967295
# (head rings, head columns, eye rings, eye columns, mouth quads removed):
# 67 * 73 + 2 + 2 * (7 * 9 + 2) = 5023 vertices, 2 * (67 * 73 + 2 * 63) - 2 * 29 = 9976 faces.
FULL = (67, 73, 7, 9, 29)
SMALL = (12, 16, 4, 6, 3)
HEAD_RADII = np.array([0.075, 0.11, 0.09])
EYE_CENTRES = np.array([[0.033, 0.035, 0.07], [-0.033, 0.035, 0.07]])  # FLAME's left eye is at +x
EYE_RADIUS = 0.012
MOUTH_Y, JAW_Z = -0.03, 0.0


def _sphere(rings: int, columns: int, centre, radii):
    """Lat-long sphere: poles at +-y, `rings` rings of `columns` vertices; (points, triangles, quad ids)."""
    lat = np.linspace(0, np.pi, rings + 2)[1:-1]
    lon = np.linspace(0, 2 * np.pi, columns, endpoint=False)
    ring_pts = np.stack([np.sin(lat)[:, None] * np.sin(lon), np.cos(lat)[:, None].repeat(columns, 1),
                         np.sin(lat)[:, None] * np.cos(lon)], axis=-1).reshape(-1, 3)
    points = np.concatenate([[[0, 1, 0]], ring_pts, [[0, -1, 0]]]) * radii + centre
    top, bottom = 0, rings * columns + 1
    faces, quads = [], []
    for j in range(columns):
        k = (j + 1) % columns
        faces.append((top, 1 + j, 1 + k))
        faces.append((bottom, 1 + (rings - 1) * columns + k, 1 + (rings - 1) * columns + j))
    for i in range(rings - 1):
        for j in range(columns):
            k = (j + 1) % columns
            a, b, c, d = (1 + i * columns + j, 1 + (i + 1) * columns + j, 1 + (i + 1) * columns + k, 1 + i * columns + k)
            quads.append((i, j, len(faces)))
            faces += [(a, b, c), (a, c, d)]
    return points, np.array(faces), quads


def _smoothstep(u):
    t = np.clip(u, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _smooth_basis(points, n_components, scale, rng, n_features=160):
    """(V, 3, n) displacement fields that vary slowly over the head (wavelengths >= ~10 cm)."""
    freqs = rng.normal(size=(n_features, 3)) * (2 * np.pi / 0.25)
    features = np.sin(points @ freqs.T + rng.uniform(0, 2 * np.pi, n_features)) / np.sqrt(n_features)
    coeffs = rng.normal(size=(n_features, 3, n_components))
    return np.einsum("vm,mck->vck", features, coeffs) * scale


def synthetic_flame(small: bool = False, seed: int = 0) -> dict:
    """The model's arrays under FLAME's keys, with FLAME's dtypes (plain numpy / scipy)."""
    import scipy.sparse

    rings, columns, eye_rings, eye_columns, mouth_quads = SMALL if small else FULL
    rng = np.random.default_rng(seed)
    head, head_faces, quads = _sphere(rings, columns, np.zeros(3), HEAD_RADII)
    # The mouth: a slit of quads on the front ring nearest the mouth height.
    ring = int(np.argmin(np.abs(head[1:1 + rings * columns:columns, 1] - MOUTH_Y)))
    front = [q for q in quads if q[0] == ring]
    front.sort(key=lambda q: min(abs(q[1] - c) for c in (0, columns)))
    removed = {f for q in front[:mouth_quads] for f in (q[2], q[2] + 1)}
    head_faces = np.array([f for i, f in enumerate(head_faces) if i not in removed])
    parts, faces, offset = [head], [head_faces], len(head)
    eye_ranges = []
    for centre in EYE_CENTRES:
        pts, tri, _ = _sphere(eye_rings, eye_columns, centre, np.full(3, EYE_RADIUS))
        parts.append(pts)
        faces.append(tri + offset)
        eye_ranges.append(np.arange(offset, offset + len(pts)))
        offset += len(pts)
    v = np.concatenate(parts)
    n = len(v)

    weights = np.zeros((n, 5))
    hv = np.arange(len(head))
    y, z = v[hv, 1], v[hv, 2]
    root_w = _smoothstep((-0.07 - y) / 0.02)
    jaw_w = _smoothstep((MOUTH_Y - y) / 0.02) * _smoothstep((z - JAW_Z) / 0.03) * (1 - root_w)
    root_w, jaw_w = (np.where(w < 1e-3, 0.0, w) for w in (root_w, jaw_w))  # exact zeros, as FLAME's
    weights[hv, 0], weights[hv, 2] = root_w, jaw_w
    weights[hv, 1] = 1 - root_w - jaw_w
    for joint, idx in zip((3, 4), eye_ranges):
        weights[idx, joint] = 1.0

    # Joint regressors: a forward-weighted ring (centroid inside the head) or a whole eyeball.
    regressor = np.zeros((5, n))
    ring_y = head[1:1 + rings * columns:columns, 1]
    lon = np.linspace(0, 2 * np.pi, columns, endpoint=False)
    for joint, (height, forward) in enumerate([(-0.09, 0.0), (-0.06, 0.15), (-0.02, 0.5)]):
        r = int(np.argmin(np.abs(ring_y - height)))
        w = 1 + forward * np.cos(lon)
        regressor[joint, 1 + r * columns + np.arange(columns)] = w / w.sum()
    for joint, idx in zip((3, 4), eye_ranges):
        regressor[joint, idx] = 1.0 / len(idx)

    shape_scale = np.concatenate([np.full(300, 2e-3), 2e-3 / (1 + np.arange(100) / 25)])
    shapedirs = _smooth_basis(v, 400, 1.0, rng) * shape_scale
    posedirs = _smooth_basis(v, 36, 4e-3, rng)
    return {
        "v_template": v.astype(np.float64),
        "f": np.concatenate(faces).astype(np.uint32),
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "J_regressor": scipy.sparse.csc_matrix(regressor),
        "weights": weights,
        "kintree_table": np.array([[ROOT_PARENT, 0, 1, 1, 1], [0, 1, 2, 3, 4]], np.int64),
        "J": regressor @ v,
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


def _chumpy_module():
    """Fake chumpy.ch module whose Ch pickles exactly as chumpy's does (module path + __dict__)."""
    module = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = x
            self._dirty_vars = set()
            self._itr = None

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    module.Ch = Ch
    return module


def write_2020_pickle(arrays: dict, path: Path) -> Path:
    """Protocol-2 pickle with chumpy Ch objects for v_template, shapedirs and J, as FLAME 2020."""
    module = _chumpy_module()
    package = types.ModuleType("chumpy")
    package.ch = module
    saved = {name: sys.modules.get(name) for name in ("chumpy", "chumpy.ch")}
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = package, module
    try:
        data = {k: (module.Ch(a) if k in ("v_template", "shapedirs", "J") else a) for k, a in arrays.items()}
        path.write_bytes(pickle.dumps(data, protocol=2))
    finally:
        for name, old in saved.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old
    return path


def write_2023_pickle(arrays: dict, path: Path) -> Path:
    path.write_bytes(pickle.dumps(dict(arrays), protocol=4))
    return path


def write_npz(arrays: dict, path: Path) -> Path:
    """An .npz export: the numeric arrays, J_regressor dense."""
    numeric = {k: (a.toarray() if hasattr(a, "toarray") else a) for k, a in arrays.items() if not isinstance(a, str)}
    np.savez(path, **numeric)
    return path
