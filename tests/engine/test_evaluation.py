"""The evaluation protocol: hand-computed scores, imputation masks, dataset detection, and the whole
command on a tiny synthetic corpus (the project's npz schema), as CI runs it."""
import json
import pickle

import numpy as np
import pytest
import torch

from engine import command_line
from engine.core.channels import ChannelLayout
from engine.core.errors import UserError
from engine.core.motion import Motion
from engine.research import evaluation
from engine.research.evaluation_data import EvalSequence, detect_dataset
from engine.research.vocaset import LipRegions

CHANNELS = ("jawOpen", "mouthClose", "mouthSmile_L")
ARKIT3 = ChannelLayout("arkit", CHANNELS)


def write_corpus(folder, make_clip):
    """Utterances in engine/research/datasets.py's schema: two training voices, one held-out test voice."""
    folder.mkdir(parents=True)
    plan = [("train", "voice_a", 0), ("train", "voice_b", 1), ("train", "voice_a", 2), ("val", "voice_b", 3),
            ("test", "voice_c", 4), ("test", "voice_c", 5)]
    splits = {"train": [], "val": [], "test": []}
    for i, (split, voice, seed) in enumerate(plan):
        clip = make_clip(seconds=1.5, seed=seed)
        name = f"{i:05d}_{voice}.npz"
        np.savez(folder / name, audio=(clip.samples * 32767).astype(np.int16), sample_rate=np.int64(16000),
                 face=clip.face, head=clip.head, phone_labels=np.array(["SIL", "M", "AA"]),
                 phone_starts=np.array([0.0, 0.3, 0.6]), phone_ends=np.array([0.3, 0.6, 1.5]),
                 text=np.array("a test"), voice=np.array(voice), split=np.array(split))
        splits[split].append(name)
    (folder / "manifest.json").write_text(json.dumps({"splits": splits, "face_channels": list(CHANNELS)}))
    return folder


def arkit_sequence(jaw, head=None):
    face = np.zeros((len(jaw), 3), np.float32)
    face[:, 0] = jaw
    return EvalSequence("s", "g", np.zeros(16000, np.float32), face, head)


def test_scores_match_hand_computed_values_on_arkit_channels():
    gt = arkit_sequence([0.0, 0.5, 0.0, 0.5], head=np.zeros((4, 3), np.float32))
    # lip_aperture_proxy: 16 mm per unit of jawOpen - mouthClose -> GT apertures 0, 8, 0, 8 mm.
    take_a = Motion(30.0, gt.face.copy(), np.zeros((4, 3), np.float32))
    take_a.face[:, 0] += 0.25  # 4 mm wider everywhere: DTW cannot beat the diagonal (16 mm / 4 frames)
    take_b = Motion(30.0, gt.face.copy(), np.tile(np.float32([0.03, 0.04, 0.0]), (4, 1)))
    scores = evaluation.Scores(evaluation.LipGeometry(ARKIT3))
    scores.add(gt, [take_a, take_b], onsets=None)
    s = scores.summary()
    assert s["lip_sync"] == pytest.approx((4.0 + 0.0) / 2)  # mean over the two takes
    assert s["div_l"] == pytest.approx(4.0)  # apertures of the takes differ by 4 mm in every frame
    assert s["div_h"] == pytest.approx(0.05)  # heads differ by (0.03, 0.04, 0) rad
    assert s["lve"] is None and s["fdd"] is None and s["ba"] is None  # no vertices; no onsets given


def test_scores_match_hand_computed_values_on_vertices():
    n_vertices, upper, lips = 10, [1, 2], [5, 6]
    regions = LipRegions(np.array(lips), np.array(upper), (np.array([5]), np.ones(1)), (np.array([6]), np.ones(1)))
    geometry = evaluation.LipGeometry(ChannelLayout("vertex", tuple(f"c{i}" for i in range(3 * n_vertices))), regions)
    template = np.zeros((n_vertices, 3), np.float32)
    template[6, 1] = -0.002  # lips 2 mm apart at rest
    disp = np.zeros((4, n_vertices, 3), np.float32)
    disp[:, upper, 1] = np.array([0.0, 0.001, 0.0, 0.001])[:, None]  # upper face moves 0/1 mm
    gt = EvalSequence("v", "g", np.zeros(16000, np.float32), disp.reshape(4, -1), None, template)
    pred = np.zeros_like(disp)
    pred[:, 5, 0] = 0.002  # one lip vertex 2 mm off sideways, upper face still
    scores = evaluation.Scores(geometry)
    scores.add(gt, [Motion(30.0, pred.reshape(4, -1), np.zeros((4, 3)))] * 2, onsets=None)
    s = scores.summary()
    assert s["lve_sq"] == pytest.approx(4.0) and s["lve"] == pytest.approx(2.0)
    # FDD: squared norms 0, 1, 0, 1 mm^2 have std 0.5 in the GT and 0 in the prediction.
    assert s["fdd"] == pytest.approx(0.5)
    # Aperture: |(0.002, 0.002, 0)| = 2.83 mm predicted against 2 mm in every GT frame.
    assert s["lip_sync"] == pytest.approx(np.hypot(2.0, 2.0) - 2.0)
    assert s["div_l"] == pytest.approx(0.0)


def test_imputation_masks():
    rng = np.random.default_rng(0)
    assert np.flatnonzero(evaluation.known_frames("inbetween", 10, 40, rng)).tolist() == [0, 1, 38, 39]
    half = evaluation.known_frames("inbetween", 50, 40, rng)
    assert half.sum() == 20 and not half[10:30].any()  # the middle half is generated
    keys = evaluation.known_frames("keyframes", 2, 60, np.random.default_rng(3))
    assert keys.sum() == 4  # 2 keys per second over 2 s
    assert np.array_equal(keys, evaluation.known_frames("keyframes", 2, 60, np.random.default_rng(3)))
    assert not evaluation.known_frames("none", 0, 10, rng).any()
    seq = EvalSequence("h", "h", np.zeros(100), None, np.ones((40, 3), np.float32))
    c = evaluation.constraints_for(seq, 5, half)
    assert c.face_mask.all()  # no face data: the face is given, so it is not sampled
    assert np.array_equal(c.head_mask, half) and (c.head_values[half] == 1).all()


def test_dataset_detection(tmp_path, make_clip):
    assert detect_dataset(write_corpus(tmp_path / "corpus", make_clip)) == "corpus"
    (tmp_path / "voca").mkdir()
    np.save(tmp_path / "voca" / "data_verts.npy", np.zeros((1, 5023, 3), np.float32))
    assert detect_dataset(tmp_path / "voca") == "vocaset"
    (tmp_path / "hdtf" / "wav").mkdir(parents=True)
    (tmp_path / "hdtf" / "a.pkl").write_bytes(pickle.dumps({"global_pose": np.zeros((2, 3))}))
    assert detect_dataset(tmp_path / "hdtf") == "hdtf"
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="pass --dataset"):
        detect_dataset(tmp_path / "empty")


def test_report_shows_ours_beside_the_paper():
    row = {c: None for c in evaluation.COLUMNS}
    result = {"dataset": "corpus", "sequences": 2, "editing_sequences": 2, "samples": 3, "steps": 5, "style": "a",
              "div_l_basis": "aperture", "notes": ["hello"],
              "table1": {"ours s=0.5": {**row, "lip_sync": 2.5, "ba": float("nan")}, "ours s=1.0": row},
              "table4": {"synthesis": {**row, "div_h": 0.0123}}}
    text = evaluation.format_report(result)
    line = next(l for l in text.splitlines() if l.startswith("ours s=0.5"))
    assert "2.500" in line and "n/a" in line and "—" in line
    assert "1.710" in text and "2.570" in text and "0.338" in text  # Table 1 rows 8 and 3
    assert "0.012" in text and "1.350" in text and "Note: hello" in text  # Table 4 row 1


def test_inbetweening_reproduces_the_known_frames(make_model, make_clip):
    torch.set_num_threads(1)
    model = make_model()
    clip = make_clip(seconds=2.0, seed=1)
    seq = EvalSequence("c", "c", clip.samples, clip.face, clip.head)
    known = evaluation.known_frames("inbetween", 20, seq.n_frames, np.random.default_rng(0))
    takes = evaluation.generate(model, seq, evaluation.constraints_for(seq, 3, known), 0.5, 2, 3, 0, None)
    for take in takes:
        assert np.abs(take.face[known] - clip.face[known]).max() <= 1e-6
        assert np.abs(take.head[known] - clip.head[known]).max() <= 1e-6
        assert np.abs(take.face[~known] - clip.face[~known]).max() > 1e-3  # the middle is generated


def test_train_and_evaluate_on_a_synthetic_corpus(tmp_path, make_clip, capsys):
    torch.set_num_threads(1)
    corpus = write_corpus(tmp_path / "corpus", make_clip)
    out = tmp_path / "model"
    common = ["--data", str(corpus), "--out", str(out), "--batch", "4", "--threads", "1", "--log-every", "2"]
    assert command_line.main(["train", "--steps", "2", "--encoder", '{"kind": "mel", "channels": 16, "out_dim": 16}',
                     "--face-config", '{"ch": 8}', *common]) == 0
    assert command_line.main(["train", "--part", "head", "--steps", "2", "--window", "32", *common]) == 0
    capsys.readouterr()
    assert command_line.main(["evaluate", "--model", str(out), "--data", str(corpus), "--samples", "2", "--steps", "2",
                     "--out", str(tmp_path / "eval.json")]) == 0
    printed = capsys.readouterr().out
    assert "Table 1" in printed and "Table 4" in printed and "ours 3KF/sec" in printed
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result["dataset"] == "corpus" and result["sequences"] == 2 and result["div_l_basis"] == "aperture"
    for row in list(result["table1"].values())[:2] + list(result["table4"].values()):
        assert row["lip_sync"] >= 0 and row["div_h"] >= 0 and 0 <= row["ba"] <= 1
        assert row["lve"] is None  # ARKit channels have no vertices
    assert 0 <= result["table1"]["ground truth"]["ba"] <= 1
    assert command_line.main(["evaluate", "--model", str(out), "--data", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_training_the_same_run_twice_gives_the_same_weights(tmp_path, make_clip):
    torch.set_num_threads(1)
    corpus = write_corpus(tmp_path / "corpus", make_clip)
    weights = []
    for run in ("a", "b"):
        out = tmp_path / run
        assert command_line.main(["train", "--steps", "2", "--encoder", '{"kind": "mel", "channels": 16, "out_dim": 16}',
                         "--face-config", '{"ch": 8}', "--data", str(corpus), "--out", str(out), "--batch", "4",
                         "--threads", "1", "--ema", "0.999"]) == 0
        weights.append((out / "weights.safetensors").read_bytes())
        assert json.loads((out / "card.json").read_text())["training"]["face"]["config"]["ema"] == 0.999
    assert weights[0] == weights[1]  # `make model` reproduces its weights: initialisation is seeded too


def test_takes_generated_in_smaller_batches_are_the_same_takes(make_model, make_clip, monkeypatch):
    torch.set_num_threads(1)
    model = make_model()
    torch.manual_seed(0)
    with torch.no_grad():  # an untrained model's zero output layer would make every take the same
        for net in (model.face, model.head):
            for param in net.parameters():
                param.add_(0.05 * torch.randn_like(param))
    clip = make_clip(seconds=1.0, seed=2)
    seq = EvalSequence("c", "c", clip.samples, clip.face, clip.head)
    c = evaluation.constraints_for(seq, 3, np.zeros(seq.n_frames, bool))
    together = evaluation.generate(model, seq, c, 0.5, 3, 2, 5, None)
    monkeypatch.setattr(evaluation, "TAKE_BATCH_BYTES", 1)  # one take at a time
    apart = evaluation.generate(model, seq, c, 0.5, 3, 2, 5, None)
    for a, b in zip(together, apart):
        np.testing.assert_allclose(a.face, b.face, atol=1e-5)
        np.testing.assert_allclose(a.head, b.head, atol=1e-5)
    assert not np.allclose(together[0].face, together[1].face)
