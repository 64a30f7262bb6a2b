"""Small mesh builders shared by the demo head's parts (pure numpy)."""
from __future__ import annotations

import numpy as np


def loop_strip(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Quads joining two closed loops of equal length, wound like the skin the loops
    continue (a is the loop already attached to it)."""
    n = len(a)
    return [(int(a[i]), int(b[i]), int(b[(i + 1) % n]), int(a[(i + 1) % n])) for i in range(n)]


def loop_cap(loop: np.ndarray, centre: int) -> list[tuple[int, int, int]]:
    """Triangles closing the far end of a loop strip."""
    n = len(loop)
    return [(centre, int(loop[(i + 1) % n]), int(loop[i])) for i in range(n)]


def swept_tube(path: np.ndarray, section: np.ndarray, frames: np.ndarray, first: int):
    """A closed tube: a 2-D section (S, 2) swept along a path (P, 3), with per-point frames
    (P, 2, 3) giving the section's two axes; the ends are capped. Returns points, faces."""
    pts = path[:, None, :] + section[None, :, 0, None] * frames[:, None, 0] \
        + section[None, :, 1, None] * frames[:, None, 1]
    n_path, n_sec = pts.shape[:2]
    idx = first + np.arange(n_path * n_sec).reshape(n_path, n_sec)
    faces = []
    for p in range(n_path - 1):
        faces += loop_strip(idx[p + 1], idx[p])
    ends = np.stack([path[0], path[-1]])
    start_centre, end_centre = first + n_path * n_sec, first + n_path * n_sec + 1
    faces += loop_cap(idx[0], start_centre)
    faces += loop_cap(idx[-1][::-1], end_centre)
    points = np.concatenate([pts.reshape(-1, 3), ends])
    return points, outward_faces(points, faces, first)


def outward_faces(points: np.ndarray, faces: list, first: int = 0) -> list:
    """The faces of a closed mesh, reversed if needed so that its normals point outward
    (judged by the sign of the enclosed volume). Face indices are offset by `first`."""
    volume = 0.0
    for size in (3, 4):
        f = np.array([face for face in faces if len(face) == size], dtype=np.int64).reshape(-1, size) - first
        p = points[f]
        for k in range(1, size - 1):  # fan triangles of each face
            volume += np.einsum("ij,ij->", p[:, 0], np.cross(p[:, k], p[:, k + 1]))
    return faces if volume > 0.0 else [tuple(reversed(face)) for face in faces]


def uv_sphere(n_around: int, polar: np.ndarray):
    """Unit sphere with its poles on -y and +y (so an eye looks along -y) and rings at the
    given polar angles from -y (strictly between 0 and pi). Returns points (front pole,
    rings, back pole), each point's polar angle, and faces."""
    n_rings = len(polar)
    around = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    pp, aa = np.meshgrid(polar, around, indexing="ij")
    ring = np.stack([np.sin(pp) * np.cos(aa), -np.cos(pp), np.sin(pp) * np.sin(aa)], axis=-1).reshape(-1, 3)
    pts = np.concatenate([[[0.0, -1.0, 0.0]], ring, [[0.0, 1.0, 0.0]]])
    angles = np.concatenate([[0.0], pp.ravel(), [np.pi]])
    idx = 1 + np.arange(n_rings * n_around).reshape(n_rings, n_around)
    last = len(pts) - 1
    faces = [(0, int(idx[0, (i + 1) % n_around]), int(idx[0, i])) for i in range(n_around)]
    for r in range(n_rings - 1):
        faces += [(int(idx[r, i]), int(idx[r, (i + 1) % n_around]), int(idx[r + 1, (i + 1) % n_around]),
                   int(idx[r + 1, i])) for i in range(n_around)]
    faces += [(last, int(idx[-1, i]), int(idx[-1, (i + 1) % n_around])) for i in range(n_around)]
    return pts, angles, outward_faces(pts, faces)


def vertex_normals(points: np.ndarray, faces: list) -> np.ndarray:
    """Area-weighted unit vertex normals of a mesh of triangles and quads."""
    normals = np.zeros_like(points)
    for size in (3, 4):
        f = np.array([face for face in faces if len(face) == size], dtype=np.int64).reshape(-1, size)
        if not len(f):
            continue
        p = points[f]
        # A polygon's vector area from its diagonals (exact for triangles and planar quads).
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]) if size == 3 else \
            0.5 * np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
        for k in range(size):
            np.add.at(normals, f[:, k], n)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.maximum(length, 1e-12)
