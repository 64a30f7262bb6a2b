import os
import pickle

import numpy as np
import pytest
import scipy.sparse

from engine.errors import UserError
from engine.safe_pickle import ChumpyArray, load_pickle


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
