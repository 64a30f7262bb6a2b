"""HDTF: 3DiFACE's per-sequence pickles and DiffPoseTalk's npz files written in their layouts;
smoothing, 25 -> 30 fps, the paper's standardisation, the split, errors, head and FLAME training."""
import json
import pickle

import numpy as np
import pytest
import soundfile
import torch

from engine import command_line
from engine.core.errors import UserError
from engine.models.checkpoint import load_model, save_model
from engine.models.model import TalkingHeadModel
from engine.research import hdtf
from engine.research.metrics import gaussian_smooth

NAMES = ["WDA_BarackObama_000", "WDA_KimSchrier_000", "WRA_JohnKasich_001", "RD_Radio11_000"]


def pose_of(name: str, n: int, fps: float) -> np.ndarray:
    t = np.arange(n) / fps
    phase = sum(map(ord, name)) % 7
    return np.stack([0.1 * np.sin(2 * t + phase), 0.05 * np.cos(3 * t), 0.02 * t], 1).astype(np.float32)


def write_audio(path, seconds: float):
    t = np.arange(int(seconds * 16000)) / 16000
    bursts = (np.sin(2 * np.pi * 2.5 * t) > 0) * 0.4 * np.sin(2 * np.pi * 180 * t)
    soundfile.write(path, bursts.astype(np.float32), 16000)


def write_3diface(folder, names=NAMES, seconds=2.2):
    (folder / "wav").mkdir(parents=True)
    (folder / "pkl").mkdir()
    n = int(seconds * 30)
    for name in names:
        data = {"vertice": np.zeros((n, 5023 * 3), np.float32), "global_pose": pose_of(name, n, 30.0)}
        (folder / "pkl" / f"{name}.pkl").write_bytes(pickle.dumps(data, protocol=2))
        write_audio(folder / "wav" / f"{name}.wav", seconds)
    return folder


def write_diffposetalk(folder, names=NAMES, seconds=2.0, n_exp=50):
    folder.mkdir(parents=True)
    n = int(seconds * 25)
    for i, name in enumerate(names):
        rng = np.random.default_rng(i)
        exp = np.cumsum(rng.normal(0, 0.05, (n, n_exp)), axis=0).astype(np.float32)
        jaw = np.stack([0.1 * (np.sin(np.arange(n) / 4) + 1), np.zeros(n), np.zeros(n)], 1).astype(np.float32)
        np.savez(folder / f"{name}.npz", shape=np.zeros(100, np.float32), exp=exp,
                 pose=np.concatenate([pose_of(name, n, 25.0), jaw], 1))
        write_audio(folder / f"{name}.wav", seconds)
    return folder


def test_3diface_pickles_smoothed_and_split(tmp_path):
    folder = write_3diface(tmp_path / "hdtf")
    splits = hdtf.split_names(folder, NAMES)
    assert sorted(splits.values()) == ["test", "train", "train", "val"]  # the paper's proportions, rounded
    assert splits == hdtf.split_names(folder, list(reversed(NAMES)))  # independent of listing order
    test = hdtf.load_sequences(folder, "test")
    assert len(test) == 1
    raw = pose_of(test[0].name, 66, 30.0)
    np.testing.assert_allclose(test[0].pose[:, 0], gaussian_smooth(raw[:, 0], 2.0), atol=1e-6)
    assert test[0].face is None and abs(test[0].samples.shape[0] - 2.2 * 16000) < 2
    unsmoothed = hdtf.load_sequences(folder, "test", smooth_sigma=0)
    np.testing.assert_allclose(unsmoothed[0].pose, raw, atol=1e-7)
    (folder / "splits.json").write_text(json.dumps({"train": NAMES[:3], "test": NAMES[3:]}))
    assert [q.name for q in hdtf.load_sequences(folder, "test")] == [NAMES[3]]


def test_diffposetalk_npz_resampled_to_30fps(tmp_path):
    folder = write_diffposetalk(tmp_path / "dpt", NAMES[:1])
    (folder / "splits.json").write_text(json.dumps({"train": NAMES[:1]}))
    q = hdtf.load_sequences(folder, "train", smooth_sigma=0)[0]
    assert q.pose.shape == (60, 3) and q.face.shape == (60, 53)  # 50 frames at 25 fps = 2 s = 60 at 30 fps
    # Frame k at 30 fps shows time k / 30: every 6th frame meets a source frame (every 5th) ...
    source = pose_of(NAMES[0], 50, 25.0)
    np.testing.assert_allclose(q.pose[::6], source[::5], atol=1e-6)
    # ... and frame 1 (1/30 s) lies 25/30 of the way from source frame 0 to source frame 1.
    np.testing.assert_allclose(q.pose[1], source[0] + (source[1] - source[0]) * (25 / 30), atol=1e-6)
    # The jaw follows its curve (the last frame, past the last source frame, holds it).
    np.testing.assert_allclose(q.face[:59, 50], 0.1 * (np.sin(np.arange(59) / 30 * 25 / 4) + 1), atol=2e-3)


def test_paper_standardisation():
    np.testing.assert_allclose(hdtf.standardise_pose(hdtf.POSE_MEAN[None]), 0.0, atol=1e-7)
    np.testing.assert_allclose(hdtf.standardise_pose((hdtf.POSE_MEAN + hdtf.POSE_STD)[None]), 1.0, atol=1e-6)
    norm = hdtf.paper_pose_normaliser()
    x = torch.tensor([[-0.05855 + 0.11085, -0.00283, -0.01964 - 2 * 0.08779]])
    np.testing.assert_allclose(norm.encode(x).numpy(), [[1.0, 0.0, -2.0]], atol=1e-5)


def test_incomplete_folders_give_one_sentence_errors(tmp_path):
    with pytest.raises(UserError, match="holds no sequences"):
        hdtf.find_sequences(tmp_path)
    folder = write_3diface(tmp_path / "a", NAMES[:2])
    (folder / "wav" / f"{NAMES[1]}.wav").unlink()
    with pytest.raises(UserError, match=f"{NAMES[1]}.wav is missing"):
        hdtf.find_sequences(folder)
    folder = write_3diface(tmp_path / "b", NAMES[:1])
    (folder / "pkl" / f"{NAMES[0]}.pkl").write_bytes(pickle.dumps({"vertice": np.zeros((3, 9))}, protocol=2))
    (folder / "splits.json").write_text(json.dumps({"train": NAMES[:1]}))
    with pytest.raises(UserError, match="no 'global_pose'"):
        hdtf.load_sequences(folder, "train")
    folder = write_diffposetalk(tmp_path / "c", NAMES[:1])
    np.savez(folder / f"{NAMES[0]}.npz", exp=np.zeros((5, 50)), pose=np.zeros((5, 3)))
    (folder / "splits.json").write_text(json.dumps({"train": NAMES[:1]}))
    with pytest.raises(UserError, match="not frames x 6"):
        hdtf.load_sequences(folder, "train")


def test_head_recipe_trains_with_paper_standardisation_and_evaluates(tmp_path, capsys):
    torch.set_num_threads(1)
    folder = write_3diface(tmp_path / "hdtf")
    out = tmp_path / "model"
    assert command_line.main(["train", "--config", "configs/head_hdtf.json", "--small", "--data", str(folder),
                     "--out", str(out)]) == 2
    assert "Train the face model" in capsys.readouterr().err
    from engine.core.channels import ChannelLayout

    tiny = TalkingHeadModel.create(ChannelLayout("arkit", ("jawOpen", "mouthClose")), ["a"],
                                   encoder_config={"kind": "mel", "channels": 16, "out_dim": 16},
                                   face_config={"ch": 8}, head_config={"ch": 8, "mults": [1, 2, 2]})
    save_model(tiny, out)
    assert command_line.main(["train", "--config", "configs/head_hdtf.json", "--small", "--data", str(folder),
                     "--out", str(out), "--steps", "3"]) == 0
    model = load_model(out)
    np.testing.assert_allclose(model.head_norm.mean, hdtf.POSE_MEAN)
    np.testing.assert_allclose(model.head_norm.std, hdtf.POSE_STD)
    assert model.card["training"]["head"]["config"]["window"] == 64  # the small override
    capsys.readouterr()
    assert command_line.main(["evaluate", "--model", str(out), "--data", str(folder), "--samples", "2", "--steps", "2",
                     "--out", str(tmp_path / "eval.json")]) == 0
    assert "Table 4" in capsys.readouterr().out
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result["dataset"] == "hdtf"
    row = result["table1"]["ours s=0.5"]
    assert row["lip_sync"] is None and row["div_h"] > 0 and 0 <= row["ba"] <= 1


def test_flame_recipe_trains_on_diffposetalk_expressions(tmp_path):
    torch.set_num_threads(1)
    folder = write_diffposetalk(tmp_path / "dpt")
    out = tmp_path / "model"
    assert command_line.main(["train", "--config", "configs/face_flame_hdtf.json", "--small", "--data", str(folder),
                     "--out", str(out), "--steps", "2"]) == 0
    model = load_model(out)
    assert model.layout.kind == "flame" and model.layout.face[0] == "Exp1" and model.layout.face[-1] == "jaw_rot_z"
    assert len(model.layout.face) == 53 and model.styles == ["hdtf"]
    with pytest.raises(UserError, match="hold no FLAME expressions"):
        hdtf.training_clips(write_3diface(tmp_path / "pkl"), "face")
