"""Reading pickles from user-supplied paths without letting them run code.

FLAME model files, VOCASET and HDTF ship as pickles. Plain `pickle.load` executes whatever a
file asks for, so we unpickle with an allow-list: numpy arrays and dtypes, scipy sparse
matrices, and a stand-in for chumpy arrays (FLAME 2020 files hold chumpy objects; we only need
their values). Anything else is refused with a clear message and nothing from the file runs.
Where scipy is not installed (Blender ships numpy only), sparse matrices load as SparseMatrix
stand-ins that hold their pickled state and convert to dense arrays.
"""
from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from .errors import UserError


class ChumpyArray:
    """What a chumpy `Ch` object in a FLAME pickle becomes: its state, with the array in `.x`."""

    def __init__(self, *args, **kwargs):
        self.state = {}

    def __setstate__(self, state):
        self.state = state if isinstance(state, dict) else {"x": state}

    @property
    def x(self) -> np.ndarray:
        return np.asarray(self.state.get("x"))


class SparseMatrix:
    """A scipy sparse matrix read without scipy: its pickled state; `toarray()` gives the values."""

    format = ""

    def __init__(self, *args, **kwargs):
        self.state = {}

    def __setstate__(self, state):
        self.state = dict(state)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(int(n) for n in self.state.get("_shape", self.state.get("shape")))

    def toarray(self) -> np.ndarray:
        state = self.state
        out = np.zeros(self.shape, np.asarray(state["data"]).dtype)
        if self.format == "coo":
            rows, cols = state["coords"] if "coords" in state else (state["row"], state["col"])
        else:
            indptr = np.asarray(state["indptr"], np.int64)
            major = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
            minor = np.asarray(state["indices"], np.int64)
            rows, cols = (minor, major) if self.format == "csc" else (major, minor)
        np.add.at(out, (np.asarray(rows, np.int64), np.asarray(cols, np.int64)), state["data"])  # duplicates add up, as in scipy
        return out


_SPARSE_STAND_INS = {f"{fmt}_matrix": type(f"{fmt.upper()}Matrix", (SparseMatrix,), {"format": fmt})
                     for fmt in ("csc", "csr", "coo")}


def _sparse_class(name: str):
    try:
        import scipy.sparse
    except ImportError:
        return _SPARSE_STAND_INS[name]
    return getattr(scipy.sparse, name)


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
             ("__builtin__", "set"): set, ("_codecs", "encode"): _encode}


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _NUMPY:
            return _NUMPY[(module, name)]
        if module in _SPARSE_MODULES and name in _SPARSE_NAMES:
            return _sparse_class(name)
        if module in _CHUMPY_MODULES:
            return ChumpyArray
        if (module, name) in _BUILTINS:
            return _BUILTINS[(module, name)]
        if (module, name) in (("copy_reg", "_reconstructor"), ("copyreg", "_reconstructor")):
            return _reconstructor
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed")


def _reconstructor(cls, base, state):
    # Old-protocol object reconstruction, limited to classes this module already allowed.
    if cls is ChumpyArray:
        return ChumpyArray()
    if cls is np.ndarray:
        return np.ndarray.__new__(cls, state) if state is not None else np.ndarray.__new__(cls, 0)
    raise pickle.UnpicklingError(f"reconstructing {cls!r} is not allowed")


def load_pickle(path: str | Path, what: str = "file"):
    """Load a pickle with the allow-list; a refused or broken file is one UserError sentence."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"The {what} {path} does not exist.")
    data = path.read_bytes()
    try:
        # latin1 reads numpy arrays pickled by Python 2 (FLAME 2020, VOCASET).
        return _RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except pickle.UnpicklingError as err:
        raise UserError(f"The {what} {path} was refused: it asks to load {str(err).replace(' is not allowed', '')}, "
                        "which a data file never needs.") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, MemoryError):
        raise UserError(f"The {what} {path} is damaged or not a pickle file.") from None
