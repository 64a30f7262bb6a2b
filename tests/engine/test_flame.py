"""FLAME: loading the 2020 / 2023 pickles and .npz exports safely, decoding, and the inverse fit.

The model files are synthetic but in the exact FLAME layout (tests/synthetic_flame.py).
"""
import dataclasses
import os
import pickle
import sys
import time

import numpy as np
import pytest
import scipy.sparse
from scipy.spatial.transform import Rotation

from engine.core.channels import ChannelLayout
from engine.core.errors import UserError
from engine.core.motion import Constraints, Motion
from engine.core.safe_pickle import ChumpyArray, SparseMatrix, load_pickle
from engine.flame.drive import FlameDrive
from engine.flame.fit import JawExpressionBasis, fit_basis, fit_expression_jaw, fit_frames
from engine.flame.layout import JAW_CHANNELS, flame_layout, jaw_columns, join_face, split_face
from engine.flame.model import decode, load_flame, rest_vertices, rodrigues, save_npz
from tests.synthetic_flame import synthetic_flame, write_2020_pickle, write_2023_pickle, write_npz


@pytest.fixture(scope="module")
def arrays():
    return synthetic_flame()


@pytest.fixture(scope="module")
def files(arrays, tmp_path_factory):
    folder = tmp_path_factory.mktemp("flame")
    return {"2020": write_2020_pickle(arrays, folder / "generic_model.pkl"),
            "2023": write_2023_pickle(arrays, folder / "flame2023.pkl"),
            "npz": write_npz(arrays, folder / "flame.npz")}


@pytest.fixture(scope="module")
def small_arrays():
    return synthetic_flame(small=True)


@pytest.fixture(scope="module")
def model(files):
    return load_flame(files["2023"])


def test_fixture_files_have_the_flame_layout(files):
    raw = load_pickle(files["2020"])
    assert set(raw) == {"v_template", "f", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table",
                        "J", "bs_style", "bs_type"}
    assert isinstance(raw["shapedirs"], ChumpyArray) and isinstance(raw["v_template"], ChumpyArray)
    assert b"chumpy.ch" in files["2020"].read_bytes()
    shapes = {"v_template": (5023, 3), "shapedirs": (5023, 3, 400)}
    assert {k: raw[k].x.shape for k in shapes} == shapes
    assert raw["f"].shape == (9976, 3) and raw["f"].dtype == np.uint32
    assert raw["posedirs"].shape == (5023, 3, 36) and raw["weights"].shape == (5023, 5)
    # Never a scipy object (scipy trusts a file's indices): an inert stand-in with the same values.
    assert isinstance(raw["J_regressor"], SparseMatrix) and not scipy.sparse.issparse(raw["J_regressor"])
    assert raw["J_regressor"].format == "csc" and raw["J_regressor"].shape == (5, 5023)
    assert raw["kintree_table"].tolist() == [[4294967295, 0, 1, 1, 1], [0, 1, 2, 3, 4]]


@pytest.mark.parametrize("kind", ["2020", "2023", "npz"])
def test_every_file_kind_loads_the_same_arrays(files, arrays, kind, tmp_path):
    m = load_flame(files[kind])
    assert np.array_equal(m.v_template, arrays["v_template"]) and np.array_equal(m.faces, arrays["f"])
    assert np.array_equal(m.shape_dirs, arrays["shapedirs"][:, :, :300])
    assert np.array_equal(m.expression_dirs, arrays["shapedirs"][:, :, 300:])
    assert np.array_equal(m.pose_dirs, arrays["posedirs"]) and np.array_equal(m.weights, arrays["weights"])
    assert np.array_equal(m.j_regressor, arrays["J_regressor"].toarray())
    assert m.parents.tolist() == [-1, 0, 1, 1, 1]
    again = load_flame(save_npz(m, tmp_path / "export.npz"))
    assert all(np.array_equal(getattr(m, f.name), getattr(again, f.name)) for f in dataclasses.fields(m))


def test_sparse_regressor_loads_without_scipy(files, arrays, monkeypatch):
    # Blender ships numpy but not scipy: the csc matrix must still come out right.
    monkeypatch.setitem(sys.modules, "scipy", None)
    monkeypatch.setitem(sys.modules, "scipy.sparse", None)
    m = load_flame(files["2020"])
    assert np.array_equal(m.j_regressor, arrays["J_regressor"].toarray())


def test_code_in_a_crafted_model_file_never_runs(small_arrays, tmp_path):
    arrays = small_arrays
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "generic_model.pkl"
    path.write_bytes(pickle.dumps({**arrays, "weights": Payload()}, protocol=2))
    with pytest.raises(UserError, match="refused"):
        load_flame(path)
    assert not marker.exists()
    objects = tmp_path / "objects.npz"
    np.savez(objects, **{k: np.asarray(v, dtype=object) for k, v in arrays.items() if k != "J_regressor"})
    with pytest.raises(UserError, match="refused"):
        load_flame(objects)


def test_files_that_are_not_flame_models_are_one_clear_sentence(small_arrays, tmp_path):
    arrays = small_arrays
    cases = {
        "missing": ({k: v for k, v in arrays.items() if k != "posedirs"}, "lacks posedirs"),
        "shape": ({**arrays, "weights": arrays["weights"][:, :4]}, "weights has shape"),
        "faces": ({**arrays, "f": arrays["f"] + 10}, "vertex indices"),
        "nan": ({**arrays, "posedirs": np.full_like(arrays["posedirs"], np.nan)}, "non-finite"),
        "tree": ({**arrays, "kintree_table": np.array([[4294967295, 2, 0, 1, 1], [0, 1, 2, 3, 4]])}, "kintree_table"),
        "list": ([1, 2, 3], "no named arrays"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.pkl"
        path.write_bytes(pickle.dumps(content, protocol=2))
        with pytest.raises(UserError, match=message):
            load_flame(path)
    with pytest.raises(UserError, match="does not exist"):
        load_flame(tmp_path / "none.npz")


def reference_vertices(arrays, expression, pose, shape):
    """FLAME written out plainly: one frame, 4x4 joint matrices, scipy rotations, a vertex loop."""
    v_template = arrays["v_template"]
    dirs = arrays["shapedirs"]
    v_shaped = v_template + dirs[:, :, :len(shape)] @ shape + dirs[:, :, 300:300 + len(expression)] @ expression
    regressor = arrays["J_regressor"].toarray()
    joints = regressor @ v_shaped
    rot = [Rotation.from_rotvec(p).as_matrix() for p in pose.reshape(5, 3)]
    feature = np.concatenate([(r - np.eye(3)).ravel() for r in rot[1:]])
    v_posed = v_shaped + arrays["posedirs"] @ feature
    parents = [None, 0, 1, 1, 1]
    world = []
    for j in range(5):
        local = np.eye(4)
        local[:3, :3] = rot[j]
        local[:3, 3] = joints[j] - (joints[parents[j]] if parents[j] is not None else 0)
        world.append(local if parents[j] is None else world[parents[j]] @ local)
    skinning = []
    for j in range(5):
        rest = np.eye(4)
        rest[:3, 3] = joints[j]
        skinning.append(world[j] @ np.linalg.inv(rest))
    out = np.empty_like(v_posed)
    for i, point in enumerate(v_posed):
        blended = sum(arrays["weights"][i, j] * skinning[j] for j in range(5))
        out[i] = (blended @ np.append(point, 1.0))[:3]
    return out


def test_decoding_matches_a_plain_reference(model, arrays):
    rng = np.random.default_rng(3)
    expression = rng.normal(size=(2, 50))
    pose = rng.normal(scale=0.3, size=(2, 15))
    shape = rng.normal(size=20)
    got = decode(model, expression, jaw=pose[:, 6:9], neck=pose[:, 3:6], root=pose[:, :3], eyes=pose[:, 9:],
                 shape=shape)
    for t in range(2):
        assert np.abs(got[t] - reference_vertices(arrays, expression[t], pose[t], shape)).max() < 1e-12


def test_rodrigues_agrees_with_scipy_at_every_angle():
    rng = np.random.default_rng(0)
    vectors = rng.normal(size=(200, 3)) * np.logspace(-9, 0.5, 200)[:, None]
    assert np.abs(rodrigues(vectors) - Rotation.from_rotvec(vectors).as_matrix()).max() < 1e-14
    assert np.array_equal(rodrigues(np.zeros(3)), np.eye(3))


def test_root_rotation_is_rigid_and_jaw_moves_only_jaw_weighted_vertices(model):
    assert np.abs(decode(model)[0] - model.v_template).max() < 1e-15
    turn = np.array([[0.0, 0.4, 0.1]])
    joint = model.j_regressor[0] @ model.v_template
    rigid = (model.v_template - joint) @ rodrigues(turn[0]).T + joint
    assert np.abs(decode(model, root=turn)[0] - rigid).max() < 1e-14
    no_correctives = dataclasses.replace(model, pose_dirs=np.zeros_like(model.pose_dirs))
    moved = np.linalg.norm(decode(no_correctives, jaw=[[0.3, 0, 0]])[0] - model.v_template, axis=1) > 1e-12
    assert np.array_equal(moved, model.weights[:, 2] > 0)


def known_parameters(n_frames, n_expression, seed=0):
    rng = np.random.default_rng(seed)
    expression = rng.normal(size=(n_frames, n_expression)) * 1.5
    jaw = np.stack([rng.uniform(0.02, 0.35, n_frames), rng.normal(0, 0.03, n_frames), rng.normal(0, 0.03, n_frames)], 1)
    return expression, jaw


def test_fit_recovers_known_expression_and_jaw(model):
    expression, jaw = known_parameters(4, 50)
    shape = np.random.default_rng(1).normal(size=10)
    displacements = decode(model, expression, jaw=jaw, shape=shape) - rest_vertices(model, shape)
    started = time.perf_counter()
    fit = fit_expression_jaw(model, displacements, 50, shape, ridge=0.0)
    per_frame = (time.perf_counter() - started) / 4
    assert np.abs(fit.expression - expression).max() < 1e-4
    assert np.abs(fit.jaw - jaw).max() < 1e-6
    assert fit.rms_error.max() < 1e-8 and fit.max_error.max() < 1e-7  # float32 parameters
    assert per_frame < 2.0, per_frame


def test_fit_error_is_the_true_residual_for_motion_outside_the_model(model):
    expression, jaw = known_parameters(2, 20, seed=5)
    rng = np.random.default_rng(2)
    noise = rng.normal(scale=5e-4, size=(2, model.n_vertices, 3))
    target = decode(model, expression, jaw=jaw) - model.v_template + noise
    fit = fit_expression_jaw(model, target.reshape(2, -1), 20)
    residual = np.linalg.norm(decode(model, fit.expression, jaw=fit.jaw) - model.v_template - target, axis=2)
    assert np.allclose(fit.rms_error, np.sqrt((residual ** 2).mean(axis=1)), rtol=1e-4)
    assert np.allclose(fit.max_error, residual.max(axis=1), rtol=1e-4)
    assert 0.5 * 5e-4 * np.sqrt(3) < fit.rms_error.min()  # noise off the 23-dim model space stays
    assert np.abs(fit.jaw - jaw).max() < 0.02 and "RMS vertex error" in fit.summary()


def drained(generator):
    """Run a progress generator to its end; its return value."""
    while True:
        try:
            next(generator)
        except StopIteration as finished:
            return finished.value


def test_basis_reproduces_flame_and_a_rig_with_its_own_jaw_frame(model):
    expression, jaw = known_parameters(3, 12, seed=4)
    for follow in (True, False):
        basis = JawExpressionBasis.from_flame(model, 12, joints_follow_expression=follow)
        expected = decode(model, expression, jaw=jaw, joints_follow_expression=follow)
        assert np.abs(basis.vertices(expression, jaw) - expected).max() < 1e-12
    # A bone whose rest frame F is not FLAME's: skinning turns by F R F^T (R the bone's own
    # rotation), the correctives still see R - I as the drivers read it.
    frame = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0]).as_matrix()
    basis = dataclasses.replace(JawExpressionBasis.from_flame(model, 12, joints_follow_expression=False),
                                jaw_frame=frame)
    bare = dataclasses.replace(basis, jaw_pose_dirs=np.zeros_like(basis.jaw_pose_dirs))
    no_correctives = dataclasses.replace(model, pose_dirs=np.zeros_like(model.pose_dirs))
    turned = decode(no_correctives, expression, jaw=jaw @ frame.T, joints_follow_expression=False)
    assert np.abs(bare.vertices(expression, jaw) - turned).max() < 1e-12
    e = rodrigues(jaw) - np.eye(3)
    correctives = np.einsum("vcp,tp->tvc", basis.jaw_pose_dirs, e.reshape(3, 9))
    skinned = correctives + basis.jaw_weights[:, None] * np.einsum("tab,tvb->tva", frame @ e @ frame.T, correctives)
    assert np.abs(basis.vertices(expression, jaw) - bare.vertices(expression, jaw) - skinned).max() < 1e-12
    # The fit inverts such a rig too.
    fit = fit_basis(basis, basis.vertices(expression, jaw) - basis.neutral, ridge=0.0)
    assert np.abs(fit.expression - expression).max() < 1e-4 and np.abs(fit.jaw - jaw).max() < 1e-6


def test_fit_frames_yields_every_frame_and_returns_the_fit(model):
    basis = JawExpressionBasis.from_flame(model, 6)
    expression, jaw = known_parameters(3, 6, seed=8)
    frames = fit_frames(basis, basis.vertices(expression, jaw) - basis.neutral)
    assert [next(frames) for _ in range(3)] == [0, 1, 2]
    fit = drained(frames)
    assert fit.rms_error.shape == (3,) and np.abs(fit.jaw - jaw).max() < 1e-5
    empty = fit_basis(basis, np.zeros((0, 3 * model.n_vertices)))
    assert empty.expression.shape == (0, 6) and "none needed fitting" in empty.summary()


def test_vertex_motion_drives_a_flame_layout_through_the_fit(model):
    layout = flame_layout(30)
    drive = FlameDrive(JawExpressionBasis.from_flame(model, 30), layout)
    expression, jaw = known_parameters(3, 30, seed=7)
    face = (decode(model, expression, jaw=jaw) - model.v_template).reshape(3, -1).astype(np.float32)
    head = np.full((3, 3), 0.05, np.float32)
    converted, fit = drained(drive.flame_motion(Motion(30.0, face, head)))
    assert converted.face.shape == (3, 33) and np.array_equal(converted.head, head)
    got_expression, got_jaw = split_face(layout, converted.face)
    # float32 displacements limit the recovery to about 1e-7 m on vertices.
    assert np.abs(got_expression - expression).max() < 5e-3 and np.abs(got_jaw - jaw).max() < 1e-4
    assert fit.rms_error.shape == (3,) and fit.rms_error.max() < 1e-6


def test_flame_keys_pin_whole_vertex_frames_and_come_back_as_keyed(model):
    layout = flame_layout(5)
    drive = FlameDrive(JawExpressionBasis.from_flame(model, 5, joints_follow_expression=False), layout)
    expression, jaw = known_parameters(5, 5, seed=9)
    current = join_face(layout, expression, jaw)  # the animation as read, on every frame
    c = Constraints.empty(5, 8)
    c.face_values[:] = current
    c.face_mask[0] = True  # a fully known frame (outside the range)
    c.face_mask[2, 0] = True  # one keyed Exp channel: the frame is completed by the current animation
    c.face_values[2, 0] = -2.5
    c.face_mask[3, 5:] = True  # a keyed jaw
    c.head_mask[1], c.head_values[1] = True, 0.2
    out = drive.vertex_constraints(c)
    assert out.face_mask.shape == (5, 3 * model.n_vertices)
    assert out.face_mask[[0, 2, 3]].all() and not out.face_mask[[1, 4]].any()
    expected = drive.basis.vertices(*split_face(layout, c.face_values[[0, 2, 3]])) - drive.basis.neutral
    assert np.abs(out.face_values[[0, 2, 3]] - expected.reshape(3, -1)).max() < 1e-6
    assert out.head_mask.tolist() == [False, True, False, False, False] and np.all(out.head_values[1] == 0.2)

    # The vertex model's take (known frames exact, as the engine guarantees) back in FLAME: pinned
    # frames carry the FLAME values themselves, the others are fitted.
    generated = drive.displacements(current)
    generated[out.face_mask] = out.face_values[out.face_mask]
    motion, fit = drained(drive.flame_motion(Motion(30.0, generated, np.zeros((5, 3), np.float32)), c))
    assert np.array_equal(motion.face[[0, 2, 3]], c.face_values[[0, 2, 3]])
    assert motion.face[2, 0] == np.float32(-2.5)
    assert fit.rms_error.shape == (2,)  # frames 1 and 4 only
    assert np.abs(motion.face[[1, 4]] - current[[1, 4]]).max() < 5e-3


def test_a_model_of_other_vertices_is_one_sentence(model):
    drive = FlameDrive(JawExpressionBasis.from_flame(model, 5), flame_layout(5))
    drive.check_model(ChannelLayout("vertex", tuple(f"v{i}" for i in range(3 * model.n_vertices))), "Head")
    with pytest.raises(UserError, match="moves 10 vertices but 'Head' has 5023"):
        drive.check_model(ChannelLayout("vertex", tuple(f"v{i}" for i in range(30))), "Head")
    with pytest.raises(ValueError):
        FlameDrive(JawExpressionBasis.from_flame(model, 5), flame_layout(6))


def test_flame_layout_names_and_columns():
    layout = flame_layout(3)
    assert layout.kind == "flame" and layout.face == ("Exp1", "Exp2", "Exp3") + JAW_CHANNELS
    assert jaw_columns(layout) == (3, 4, 5)
    expression, jaw = np.arange(6.0).reshape(2, 3), -np.arange(6.0).reshape(2, 3)
    assert [np.array_equal(a, b) for a, b in zip(split_face(layout, join_face(layout, expression, jaw)), (expression, jaw))] == [True, True]
    with pytest.raises(ValueError):
        flame_layout(101)


# --- Crafted files: bounded before anything is allocated, one sentence each ----------------------

def _npz_with_member(path, arrays, name, header_shape, payload=b"\0" * 64):
    """An .npz of `arrays` plus member `name` whose .npy header declares `header_shape` (float64)."""
    import io
    import zipfile

    np.savez(path, **{k: (v.toarray() if hasattr(v, "toarray") else v) for k, v in arrays.items() if k != name})
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": header_shape})
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr(f"{name}.npy", header.getvalue() + payload)
    return path


def test_an_npz_entry_declaring_a_terabyte_shape_is_refused_from_its_header(small_arrays, tmp_path):
    path = _npz_with_member(tmp_path / "tera.npz", small_arrays, "shapedirs", (10**9, 3, 400))
    with pytest.raises(UserError, match=r"entry shapedirs declares the shape \(1000000000, 3, 400\)") as caught:
        load_flame(path)
    assert "\n" not in str(caught.value)
    # A shape within the budget but beyond the bytes the member holds is damage, not a 28 MB allocation.
    path = _npz_with_member(tmp_path / "short.npz", small_arrays, "shapedirs", (3000, 3, 400))
    with pytest.raises(UserError, match="declares more values than it holds"):
        load_flame(path)


def test_a_small_npz_that_unpacks_to_more_than_the_budget_is_refused_before_decompressing(small_arrays, tmp_path,
                                                                                            monkeypatch):
    import engine.flame.model

    # The real budgets are 512 MiB per entry and 1 GiB in all; 4 and 16 MiB make the same point
    # with 32 MiB of zeros that take 32 KiB on disk.
    monkeypatch.setattr(engine.flame.model, "MAX_FLAME_ENTRY_BYTES", 4 << 20)
    monkeypatch.setattr(engine.flame.model, "MAX_FLAME_TOTAL_BYTES", 16 << 20)
    arrays = {k: (v.toarray() if hasattr(v, "toarray") else v) for k, v in small_arrays.items()}
    plain = tmp_path / "plain.npz"
    np.savez_compressed(plain, **arrays)
    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, **arrays, padding=np.zeros(4 << 20))
    assert bomb.stat().st_size - plain.stat().st_size < 64 << 10
    with pytest.raises(UserError, match=r"entry padding unpacks to 32 MiB, more than the 4 MiB allowed"):
        load_flame(bomb)
    many = tmp_path / "many.npz"
    np.savez_compressed(many, **arrays, **{f"pad{i}": np.zeros(3 << 17) for i in range(6)})  # 3 MiB each
    with pytest.raises(UserError, match=r"it unpacks to \d+ MiB, more than the 16 MiB allowed"):
        load_flame(many)


def test_degenerate_and_crafted_model_files_are_one_sentence(small_arrays, tmp_path):
    arrays = small_arrays
    no_data = arrays["J_regressor"].copy()
    del no_data.__dict__["data"]
    out_of_range = arrays["J_regressor"].copy()
    out_of_range.indices[3] = 10**8  # scipy's toarray would write far outside the matrix
    cases = {
        "zero_faces": ({**arrays, "f": np.zeros((0, 3), np.uint32)}, "f has 0 faces, not between 1 and 200000"),
        "no_data": ({**arrays, "J_regressor": no_data}, r"J_regressor is a damaged sparse matrix \(it has no data\)"),
        "out_of_range": ({**arrays, "J_regressor": out_of_range}, "J_regressor is a damaged sparse matrix "
                                                                  r"\(its indices point outside its shape \(5, 246\)\)"),
        "too_many_components": ({**arrays, "shapedirs": np.zeros((246, 3, 2001))}, "shapedirs has 2001 components"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.pkl"
        path.write_bytes(pickle.dumps(content, protocol=2))
        with pytest.raises(UserError, match=message) as caught:
            load_flame(path)
        assert "\n" not in str(caught.value) and str(caught.value).endswith(".")


def test_a_flame_path_that_is_a_fifo_or_a_link_to_a_device_says_so(tmp_path):
    fifo = tmp_path / "generic_model.pkl"
    os.mkfifo(fifo)
    zero = tmp_path / "flame.npz"
    zero.symlink_to("/dev/zero")
    with pytest.raises(UserError, match="is a named pipe"):
        load_flame(fifo)
    with pytest.raises(UserError, match="is a device"):
        load_flame(zero)
