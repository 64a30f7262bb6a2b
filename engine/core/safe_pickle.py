"""Reading pickles from user-supplied paths without letting them run code.

FLAME model files, VOCASET and HDTF ship as pickles. Plain `pickle.load` executes whatever a
file asks for, so we unpickle with an allow-list: numpy arrays and dtypes, and inert stand-ins
for scipy sparse matrices and chumpy arrays (FLAME 2020 files hold chumpy objects; we only need
their values). Anything else is refused with a clear message and nothing from the file runs.
Sparse matrices never become scipy objects (scipy trusts their index arrays): SparseMatrix holds
the pickled state and builds the dense array from its checked parts.
"""
from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from .errors import UserError
from .safe_paths import regular_file


class ChumpyArray:
    """What a chumpy `Ch` object in a FLAME pickle becomes: its state, with the array in `.x`."""

    def __init__(self, *args, **kwargs):
        self.state = {}

    def __setstate__(self, state):
        self.state = state if isinstance(state, dict) else {"x": state}

    @property
    def x(self) -> np.ndarray:
        return np.asarray(self.state.get("x"))


# Bounds on a sparse matrix read from a file, far above FLAME's J_regressor (5 x 5023, about
# 1,000 non-zeros): what a crafted file can make us allocate.
MAX_SPARSE_CELLS = 1 << 26  # dense elements (64 Mi, 512 MiB as float64)
MAX_SPARSE_NNZ = 1 << 24


class SparseMatrix:
    """What a scipy sparse matrix in a pickle becomes: an inert holder of its pickled state.

    No scipy object is ever built from a file: scipy trusts its index arrays, so a crafted matrix
    whose indices point outside its shape writes out of bounds (a crash). `toarray()` builds the
    dense matrix from the state's parts after checking every one of them.
    """

    format = ""

    def __init__(self, *args, **kwargs):
        self.state = {}

    def __setstate__(self, state):
        self.state = dict(state) if isinstance(state, dict) else {}

    @property
    def shape(self) -> tuple[int, int]:
        return _sparse_shape(self.state)

    def toarray(self) -> np.ndarray:
        """The dense matrix; ValueError (one sentence) when a part is missing or out of range."""
        state = self.state
        shape = _sparse_shape(state)
        data = _part(state, "data", "iuf")
        if data.size > MAX_SPARSE_NNZ:
            raise ValueError(f"it holds {data.size} stored values, more than the {MAX_SPARSE_NNZ} allowed")
        if self.format == "coo":
            rows, cols = _coo_indices(state)
        else:
            rows, cols = _compressed_indices(state, self.format, shape)
        if not rows.size == cols.size == data.size:
            raise ValueError(f"its index arrays and its data disagree in length ({rows.size}, {cols.size}, {data.size})")
        if rows.size and not (0 <= rows.min() and rows.max() < shape[0] and 0 <= cols.min() and cols.max() < shape[1]):
            raise ValueError(f"its indices point outside its shape {shape}")
        out = np.zeros(shape, data.dtype)
        np.add.at(out, (rows, cols), data)  # duplicates add up, as in scipy
        return out


def _sparse_shape(state: dict) -> tuple[int, int]:
    raw = state.get("_shape", state.get("shape"))
    try:
        shape = tuple(int(n) for n in raw)
    except (TypeError, ValueError, OverflowError):
        raise ValueError("it has no valid shape") from None
    if len(shape) != 2 or min(shape) < 0:
        raise ValueError(f"its shape {raw} is not two non-negative sizes")
    if shape[0] * shape[1] > MAX_SPARSE_CELLS:
        raise ValueError(f"its shape {shape} has more than {MAX_SPARSE_CELLS} cells")
    return shape


def _part(state: dict, key: str, kinds: str = "iu") -> np.ndarray:
    """One 1-D part of the state whose dtype kind is in `kinds` (indices: integers, as int64)."""
    if key not in state:
        raise ValueError(f"it has no {key}")
    try:
        part = np.asarray(state[key])
    except (TypeError, ValueError):
        part = None
    if part is None or part.ndim != 1 or part.dtype.kind not in kinds:
        raise ValueError(f"its {key} is not a 1-D array of {'indices' if kinds == 'iu' else 'numbers'}")
    return part.astype(np.int64) if kinds == "iu" else part


def _coo_indices(state: dict) -> tuple[np.ndarray, np.ndarray]:
    if "coords" in state:
        coords = state["coords"]
        if not isinstance(coords, (tuple, list)) or len(coords) != 2:
            raise ValueError("its coords are not a pair of index arrays")
        state = {"row": coords[0], "col": coords[1]}
    return _part(state, "row"), _part(state, "col")


def _compressed_indices(state: dict, fmt: str, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of a csr/csc matrix from its indptr and indices, after checking indptr."""
    indptr, minor = _part(state, "indptr"), _part(state, "indices")
    n_major = shape[1] if fmt == "csc" else shape[0]
    if indptr.size != n_major + 1 or indptr[0] != 0 or indptr[-1] != minor.size or (np.diff(indptr) < 0).any():
        raise ValueError(f"its indptr does not describe {n_major} {'columns' if fmt == 'csc' else 'rows'} "
                         f"of {minor.size} stored values")
    major = np.repeat(np.arange(n_major, dtype=np.int64), np.diff(indptr))
    return (minor, major) if fmt == "csc" else (major, minor)


_SPARSE_STAND_INS = {f"{fmt}_matrix": type(f"{fmt.upper()}Matrix", (SparseMatrix,), {"format": fmt})
                     for fmt in ("csc", "csr", "coo")}


def _numpy_reconstruct(*args):
    return np.core.multiarray._reconstruct(*args)


_NUMPY = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): _numpy_reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _numpy_reconstruct,
    ("numpy.core.multiarray", "scalar"): np.core.multiarray.scalar,
    ("numpy._core.multiarray", "scalar"): np.core.multiarray.scalar,
}
_SPARSE_NAMES = {"csc_matrix", "csr_matrix", "coo_matrix"}
_SPARSE_MODULES = {"scipy.sparse", "scipy.sparse.csc", "scipy.sparse.csr", "scipy.sparse.coo",
                   "scipy.sparse._csc", "scipy.sparse._csr", "scipy.sparse._coo"}
_CHUMPY_MODULES = {"chumpy", "chumpy.ch", "chumpy.reordering", "chumpy.ch_ops"}
def _encode(text: str, encoding: str = "latin1") -> bytes:
    # Protocol-2 pickles written by Python 3 store raw bytes as _codecs.encode(text, "latin1").
    return text.encode(encoding)


_BUILTINS = {("builtins", "set"): set, ("builtins", "frozenset"): frozenset, ("builtins", "slice"): slice,
             ("__builtin__", "set"): set, ("_codecs", "encode"): _encode,
             ("builtins", "bytes"): bytes, ("__builtin__", "bytes"): bytes,  # bytes(): an empty array's data
             ("builtins", "object"): object, ("__builtin__", "object"): object}  # _reconstructor's base


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _NUMPY:
            return _NUMPY[(module, name)]
        if module in _SPARSE_MODULES and name in _SPARSE_NAMES:
            return _SPARSE_STAND_INS[name]
        if module in _CHUMPY_MODULES:
            return ChumpyArray
        if (module, name) in _BUILTINS:
            return _BUILTINS[(module, name)]
        if (module, name) in (("copy_reg", "_reconstructor"), ("copyreg", "_reconstructor")):
            return _reconstructor
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed")


def _reconstructor(cls, base, state):
    # Old-protocol object reconstruction, limited to classes this module already allowed.
    if cls is ChumpyArray or (isinstance(cls, type) and issubclass(cls, SparseMatrix)):
        return cls()  # inert stand-ins: their state is only stored
    if cls is np.ndarray:
        return np.ndarray.__new__(cls, state) if state is not None else np.ndarray.__new__(cls, 0)
    raise pickle.UnpicklingError(f"reconstructing {cls!r} is not allowed")


def load_pickle(path: str | Path, what: str = "file", max_bytes: int | None = None):
    """Load a pickle with the allow-list; a refused, broken or oversized file (above `max_bytes`),
    or a path that is not a regular file, is one UserError sentence."""
    path = regular_file(path, what, max_bytes)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise UserError(f"The {what} '{path}' could not be read ({error.strerror or error}).") from None
    try:
        # latin1 reads numpy arrays pickled by Python 2 (FLAME 2020, VOCASET).
        return _RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except pickle.UnpicklingError as err:
        raise UserError(f"The {what} {path} was refused: it asks to load {str(err).replace(' is not allowed', '')}, "
                        "which a data file never needs.") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, MemoryError):
        raise UserError(f"The {what} {path} is damaged or not a pickle file.") from None
