import os
import pickle

import numpy as np
import pytest
import scipy.sparse

from engine.core.errors import UserError
from engine.core.safe_pickle import ChumpyArray, SparseMatrix, load_pickle


def test_numpy_and_sparse_content_loads(tmp_path):
    data = {"v": np.arange(6, dtype=np.float64).reshape(2, 3), "f": np.array([[0, 1, 2]], np.uint32),
            "J": scipy.sparse.csc_matrix(np.eye(3)), "n": np.float32(2.5), "nested": {"a": [1, 2], "s": "x"}}
    path = tmp_path / "ok.pkl"
    path.write_bytes(pickle.dumps(data, protocol=2))
    back = load_pickle(path)
    assert np.array_equal(back["v"], data["v"]) and back["f"].dtype == np.uint32
    assert np.array_equal(back["J"].toarray(), data["J"].toarray()) and back["n"] == np.float32(2.5) and back["nested"] == data["nested"]


def test_code_in_a_crafted_pickle_never_runs(tmp_path):
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"v_template": Evil()}))
    with pytest.raises(UserError, match="refused"):
        load_pickle(path, "FLAME model")
    assert not marker.exists()


def test_chumpy_objects_become_stand_ins(tmp_path):
    # A pickle that names chumpy.ch.Ch, as FLAME 2020 files do, without chumpy installed.
    body = pickle.dumps(np.ones((2, 2)), protocol=2)
    crafted = (b"\x80\x02cchumpy.ch\nCh\nq\x00)\x81q\x01}q\x02X\x01\x00\x00\x00xq\x03"
               + body[2:-1] + b"sb.")
    path = tmp_path / "ch.pkl"
    path.write_bytes(crafted)
    obj = load_pickle(path)
    assert isinstance(obj, ChumpyArray) and np.array_equal(obj.x, np.ones((2, 2)))


def test_missing_and_damaged_files(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_pickle(tmp_path / "nope.pkl")
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(pickle.dumps({"a": np.zeros(100)})[:40])
    with pytest.raises(UserError, match="damaged"):
        load_pickle(bad)


# --- Sparse matrices: never scipy objects, dense only from checked parts -------------------------

def _round_trip(matrix, tmp_path):
    path = tmp_path / "sparse.pkl"
    path.write_bytes(pickle.dumps(matrix, protocol=2))
    return load_pickle(path)


@pytest.mark.parametrize("fmt", ["csc", "csr", "coo"])
def test_sparse_matrices_stay_inert_stand_ins_with_the_same_values(tmp_path, fmt):
    dense = np.array([[0.0, 2.0, 0.0, 1.5], [3.0, 0.0, 0.0, 0.0], [0.0, 0.0, 4.0, 0.25]])
    back = _round_trip(getattr(scipy.sparse, f"{fmt}_matrix")(dense), tmp_path)
    assert isinstance(back, SparseMatrix) and not scipy.sparse.issparse(back) and back.format == fmt
    assert back.shape == (3, 4) and np.array_equal(back.toarray(), dense)


def _damaged_csc(change):
    """A 3 x 4 csc matrix whose pickled parts `change(attributes)` edits, as a crafted file would."""
    matrix = scipy.sparse.csc_matrix(np.array([[1.0, 0, 0, 2], [0, 3, 0, 0], [0, 0, 4, 0]]))
    change(matrix.__dict__)
    return matrix


DAMAGED_SPARSE = {
    "index_beyond_the_rows": (lambda d: d["indices"].__setitem__(1, 10**9), "indices point outside its shape"),
    "negative_index": (lambda d: d["indices"].__setitem__(0, -5), "indices point outside its shape"),
    "indptr_decreasing": (lambda d: d.update(indptr=np.array([0, 3, 1, 3, 4])), "indptr does not describe 4 columns"),
    "indptr_too_short": (lambda d: d.update(indptr=np.array([0, 1, 2])), "indptr does not describe 4 columns"),
    "indptr_end_not_nnz": (lambda d: d.update(indptr=np.array([0, 1, 2, 3, 40])), "indptr does not describe"),
    "no_data": (lambda d: d.pop("data"), "it has no data"),
    "data_too_short": (lambda d: d.update(data=np.ones(2)), "disagree in length"),
    "data_not_numbers": (lambda d: d.update(data=np.array(["a", "b", "c", "d"])), "data is not a 1-D array of numbers"),
    "negative_shape": (lambda d: d.update(_shape=(-3, 4)), "not two non-negative sizes"),
    "terabyte_shape": (lambda d: d.update(_shape=(10**7, 10**7)), "more than 67108864 cells"),
}


@pytest.mark.parametrize("kind", DAMAGED_SPARSE)
def test_a_crafted_sparse_matrix_is_refused_before_anything_is_written(tmp_path, kind):
    change, fragment = DAMAGED_SPARSE[kind]
    back = _round_trip(_damaged_csc(change), tmp_path)
    with pytest.raises(ValueError, match=fragment):
        back.toarray()


def test_pickle_paths_that_are_not_regular_files_say_what_they_are(tmp_path):
    fifo = tmp_path / "model.pkl"
    os.mkfifo(fifo)  # opening it would block forever
    loop = tmp_path / "loop.pkl"
    loop.symlink_to(loop)
    zero = tmp_path / "zero.pkl"
    zero.symlink_to("/dev/zero")  # reading it never ends
    for path, fragment in ((fifo, "named pipe"), (loop, "points back to itself"), (zero, "is a device")):
        with pytest.raises(UserError, match=fragment):
            load_pickle(path, "FLAME model")


def test_sparse_matrices_of_the_oldest_pickle_protocol_load_as_stand_ins_too(tmp_path):
    dense = np.array([[0.0, 1.0], [2.0, 0.0]])
    path = tmp_path / "protocol0.pkl"
    path.write_bytes(pickle.dumps(scipy.sparse.csr_matrix(dense), protocol=0))
    back = load_pickle(path)
    assert isinstance(back, SparseMatrix) and np.array_equal(back.toarray(), dense)
