"""FLAME head models: a safe loader for the user's model file and decoding parameters to vertices.

Files: the 2020 pickles (with chumpy arrays), the 2023 pickles (plain numpy) and .npz exports,
all holding v_template (V, 3), f (F, 3), shapedirs (V, 3, S + 100: identity then expression),
posedirs (V, 3, 9 * (J - 1)), J_regressor (J, V, dense or scipy sparse), weights (V, J) and
kintree_table (2, J). Pickles go through the restricted unpickler (safe_pickle); .npz files are
read with allow_pickle=False. Every problem with a file is one UserError sentence.

Decoding (FLAME, Li et al. 2017): vertices = LBS(v_template + identity + expression
+ pose correctives, joints regressed from the unposed mesh), with the pose correctives linear
in the entries of R - I of every non-root joint. Rotations are axis-angle vectors, each in the
frame of FLAME's model space, composed along the kinematic tree. Pure numpy; torch-free.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import UserError
from ..core.safe_npz import load_npz
from ..core.safe_pickle import ChumpyArray, SparseMatrix, load_pickle
from .layout import MAX_EXPRESSIONS

JOINT_NAMES: tuple[str, ...] = ("root", "neck", "jaw", "left_eye", "right_eye")
ROOT, NECK, JAW, LEFT_EYE, RIGHT_EYE = range(5)
REQUIRED_KEYS = ("v_template", "f", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table")
_SMALL_ANGLE = 1e-4  # below it, Rodrigues' coefficients use their Taylor series

# What a file may make us read or allocate. Real FLAME models have 5023 vertices, 9976 faces and
# up to 400 identity + 400 expression components: shapedirs, the largest array, is 96 MiB as
# float64 and whole files stay under 300 MiB; the bounds leave several times that headroom.
MAX_FLAME_VERTICES = 100_000
MAX_FLAME_FACES = 200_000
MAX_FLAME_COMPONENTS = 2_000  # identity + expression
MAX_FLAME_FILE_BYTES = 1 << 30  # a pickle on disk
MAX_FLAME_ENTRY_BYTES = 512 << 20  # one array of an .npz, unpacked
MAX_FLAME_TOTAL_BYTES = 1 << 30  # all arrays of an .npz, unpacked


@dataclass(frozen=True)
class FlameModel:
    """A FLAME model's arrays in float64 (faces int64); `parents[0] == -1` is the root."""

    v_template: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    shape_dirs: np.ndarray  # (V, 3, S) identity
    expression_dirs: np.ndarray  # (V, 3, E) expression
    pose_dirs: np.ndarray  # (V, 3, 9 * (J - 1))
    j_regressor: np.ndarray  # (J, V) dense
    weights: np.ndarray  # (V, J)
    parents: np.ndarray  # (J,)

    @property
    def n_vertices(self) -> int:
        return self.v_template.shape[0]

    @property
    def n_shape(self) -> int:
        return self.shape_dirs.shape[2]

    @property
    def n_expression(self) -> int:
        return self.expression_dirs.shape[2]

    def as_dict(self) -> dict[str, np.ndarray]:
        """The arrays under FLAME's own key names (what save_npz writes)."""
        kintree = np.stack([np.where(self.parents < 0, np.iinfo(np.uint32).max, self.parents),
                            np.arange(len(self.parents))]).astype(np.int64)
        return {"v_template": self.v_template, "f": self.faces.astype(np.uint32),
                "shapedirs": np.concatenate([self.shape_dirs, self.expression_dirs], axis=2),
                "posedirs": self.pose_dirs, "J_regressor": self.j_regressor, "weights": self.weights,
                "kintree_table": kintree}


# --- loading --------------------------------------------------------------------------------

def load_flame(path: str | Path) -> FlameModel:
    """Read a FLAME model file (.pkl 2020/2023 or .npz); refuses anything else with a UserError."""
    path = Path(path)
    raw = (load_npz(path, "FLAME model", MAX_FLAME_ENTRY_BYTES, MAX_FLAME_TOTAL_BYTES) if path.suffix.lower() == ".npz"
           else load_pickle(path, "FLAME model", MAX_FLAME_FILE_BYTES))
    if not isinstance(raw, dict):
        raise UserError(f"{path.name} is not a FLAME model file (it holds no named arrays).")
    missing = [key for key in REQUIRED_KEYS if key not in raw]
    if missing:
        raise UserError(f"{path.name} is not a FLAME model file: it lacks {', '.join(missing)}.")
    arrays = {key: _as_array(raw[key], key, path) for key in REQUIRED_KEYS}
    return _checked_model(arrays, path)


def save_npz(model: FlameModel, path: str | Path) -> Path:
    """Write `model` as an .npz export (dense J_regressor) that load_flame reads back."""
    path = Path(path)
    np.savez(path, **model.as_dict())
    return path


def _as_array(value, key: str, path: Path) -> np.ndarray:
    """Plain numbers of one entry: chumpy arrays give their values, sparse matrices go dense."""
    if isinstance(value, ChumpyArray):
        if "x" not in value.state:
            raise UserError(f"{path.name} stores {key} as a chumpy expression, not as values; export it with plain arrays.")
        value = value.x
    elif isinstance(value, SparseMatrix):
        try:
            value = value.toarray()
        except ValueError as error:
            raise UserError(f"{path.name} is not a usable FLAME model: {key} is a damaged sparse matrix ({error}).") from None
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):
        array = None
    if array is None or array.dtype.kind not in "biuf":
        raise UserError(f"{path.name} is not a usable FLAME model: {key} is not a numeric array.")
    return array


def _checked_model(a: dict[str, np.ndarray], path: Path) -> FlameModel:
    def fail(what: str):
        raise UserError(f"{path.name} is not a usable FLAME model: {what}.")

    v = a["v_template"]
    if v.ndim != 2 or v.shape[1] != 3 or not 3 <= v.shape[0] <= MAX_FLAME_VERTICES:
        fail(f"v_template has shape {v.shape}, not (V, 3) with 3 to {MAX_FLAME_VERTICES} vertices")
    n_vertices = v.shape[0]
    kintree = a["kintree_table"]
    if kintree.ndim != 2 or kintree.shape != (2, len(JOINT_NAMES)):
        fail(f"kintree_table has shape {kintree.shape}, not (2, {len(JOINT_NAMES)})")
    n_joints = len(JOINT_NAMES)
    expected = {"shapedirs": (n_vertices, 3), "posedirs": (n_vertices, 3, 9 * (n_joints - 1)),
                "J_regressor": (n_joints, n_vertices), "weights": (n_vertices, n_joints)}
    for key, shape in expected.items():
        if a[key].shape[:len(shape)] != shape or a[key].ndim != (3 if key in ("shapedirs", "posedirs") else 2):
            fail(f"{key} has shape {a[key].shape}, which does not fit {n_vertices} vertices and {n_joints} joints")
    if not MAX_EXPRESSIONS <= a["shapedirs"].shape[2] <= MAX_FLAME_COMPONENTS:
        fail(f"shapedirs has {a['shapedirs'].shape[2]} components, not between FLAME's {MAX_EXPRESSIONS} "
             f"expressions and {MAX_FLAME_COMPONENTS}")
    faces = a["f"]
    if faces.ndim == 2 and not 1 <= faces.shape[0] <= MAX_FLAME_FACES:
        fail(f"f has {faces.shape[0]} faces, not between 1 and {MAX_FLAME_FACES}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu" or faces.min() < 0 or faces.max() >= n_vertices:
        fail("f is not a (F, 3) array of vertex indices")
    floats = {key: a[key].astype(np.float64) for key in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights")}
    if not all(np.isfinite(x).all() for x in floats.values()):
        fail("it contains non-finite numbers")
    parents = _parents(kintree.astype(np.int64), n_joints)
    if parents is None:
        fail("kintree_table is not a tree rooted at joint 0 with parents before children")
    dirs = floats["shapedirs"]
    return FlameModel(
        v_template=floats["v_template"], faces=faces.astype(np.int64),
        shape_dirs=dirs[:, :, :-MAX_EXPRESSIONS], expression_dirs=dirs[:, :, -MAX_EXPRESSIONS:],
        pose_dirs=floats["posedirs"], j_regressor=floats["J_regressor"], weights=floats["weights"],
        parents=parents)


def _parents(kintree: np.ndarray, n_joints: int) -> np.ndarray | None:
    """Parent index per joint from FLAME's (parent, child) table; the root's parent is any
    out-of-range value (FLAME stores 2**32 - 1). None when it is not a forward-ordered tree."""
    parents = np.full(n_joints, -2, np.int64)
    for parent, child in kintree.T:
        if not 0 <= child < n_joints:
            return None
        parents[child] = parent if 0 <= parent < n_joints else -1
    if parents[0] != -1 or any(not 0 <= parents[j] < j for j in range(1, n_joints)):
        return None
    return parents


# --- decoding -------------------------------------------------------------------------------

def rodrigues(vectors: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle vectors -> (..., 3, 3) rotation matrices."""
    v = np.asarray(vectors, np.float64)
    angle2 = (v * v).sum(-1)[..., None, None]
    angle = np.sqrt(angle2)
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    sin_term = np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe)
    cos_term = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return np.eye(3) + sin_term * k + cos_term * (k @ k)


def rest_vertices(model: FlameModel, shape: np.ndarray | None = None) -> np.ndarray:
    """The neutral head (V, 3): template plus identity coefficients `shape` (first S' components)."""
    if shape is None:
        return model.v_template.copy()
    shape = np.asarray(shape, np.float64).ravel()
    if shape.size > model.n_shape:
        raise ValueError(f"{shape.size} identity coefficients, the model has {model.n_shape}")
    return model.v_template + model.shape_dirs[:, :, :shape.size] @ shape


def regressed_joints(model: FlameModel, vertices: np.ndarray) -> np.ndarray:
    """(..., V, 3) unposed vertices -> (..., J, 3) joint positions."""
    return np.einsum("jv,...vc->...jc", model.j_regressor, vertices)


def pose_feature(rotations: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) joint rotations -> (T, 9 * (J - 1)) corrective weights: R - I of every
    non-root joint, row-major. The same numbers drive the Pose shape keys in Blender."""
    return (rotations[:, 1:] - np.eye(3)).reshape(rotations.shape[0], -1)


def _frames(*arrays) -> int:
    counts = {np.asarray(a).shape[0] for a in arrays if a is not None}
    if len(counts) > 1:
        raise ValueError(f"parameter arrays disagree on the number of frames: {sorted(counts)}")
    return counts.pop() if counts else 1


def _rotation(values, n: int, width: int = 3) -> np.ndarray:
    if values is None:
        return np.zeros((n, width))
    return np.asarray(values, np.float64).reshape(n, width)


def decode(model: FlameModel, expression=None, jaw=None, neck=None, root=None, eyes=None, shape=None,
           *, joints_follow_expression: bool = True) -> np.ndarray:
    """FLAME parameters per frame -> (T, V, 3) vertices.

    expression (T, K <= E) coefficients; jaw, neck, root (T, 3) axis-angle rotations; eyes
    (T, 6) left then right eye; shape (S' <= S,) identity, the same for every frame. Missing
    parameters are zero. FLAME regresses the joints from the mesh with its expression
    (joints_follow_expression=True); a Blender rig has fixed bones, which False reproduces.
    """
    n = _frames(expression, jaw, neck, root, eyes)
    neutral = rest_vertices(model, shape)
    if expression is None:
        expression = np.zeros((n, 0))
    expression = np.asarray(expression, np.float64).reshape(n, -1)
    if expression.shape[1] > model.n_expression:
        raise ValueError(f"{expression.shape[1]} expression coefficients, the model has {model.n_expression}")
    shaped = neutral + np.einsum("vck,tk->tvc", model.expression_dirs[:, :, :expression.shape[1]], expression)
    joints = regressed_joints(model, shaped if joints_follow_expression else neutral[None].repeat(n, 0))
    pose = np.concatenate([_rotation(root, n), _rotation(neck, n), _rotation(jaw, n), _rotation(eyes, n, 6)], axis=1)
    rotations = rodrigues(pose.reshape(n, -1, 3))
    posed = shaped + np.einsum("vcp,tp->tvc", model.pose_dirs, pose_feature(rotations))
    return skin(model, posed, joints, rotations)


def joint_transforms(parents: np.ndarray, joints: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(T, J, 3, 4) skinning transforms: world pose of each joint relative to its rest pose."""
    n, n_joints = joints.shape[:2]
    world_rot = np.empty((n, n_joints, 3, 3))
    world_pos = np.empty((n, n_joints, 3))
    for j in range(n_joints):
        p = parents[j]
        if p < 0:
            world_rot[:, j], world_pos[:, j] = rotations[:, j], joints[:, j]
        else:
            world_rot[:, j] = world_rot[:, p] @ rotations[:, j]
            world_pos[:, j] = world_pos[:, p] + np.einsum("tab,tb->ta", world_rot[:, p], joints[:, j] - joints[:, p])
    translation = world_pos - np.einsum("tjab,tjb->tja", world_rot, joints)
    return np.concatenate([world_rot, translation[..., None]], axis=3)


def skin(model: FlameModel, posed: np.ndarray, joints: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Linear blend skinning of (T, V, 3) rest-space vertices with per-frame joint rotations."""
    transforms = joint_transforms(model.parents, joints, rotations)
    n = posed.shape[0]
    blended = (model.weights @ transforms.reshape(n, len(model.parents), 12)).reshape(n, -1, 3, 4)
    return np.einsum("tvab,tvb->tva", blended[..., :3], posed) + blended[..., 3]
