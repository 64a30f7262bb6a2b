"""VOCASET: both folder layouts written in the exact format (fake 5023-vertex meshes, real subject
names), 60 -> 30 fps, the standard split, lip regions, clear errors, training and evaluation."""
import json
import pickle

import numpy as np
import pytest
import soundfile
import torch

from engine import command_line
from engine.core.errors import UserError
from engine.models.checkpoint import load_model
from engine.research import vocaset

AUDIO_RATE = 22000  # VOCASET's raw audio rate
UPPER, LOWER = 3000, 3001  # the fixture's inner-lip midpoints
LIPS = [2990, 2995, 3000, 3001, 3005]
# (subject, sentence, seconds): training subjects, a validation and both test subjects, plus
# sentences outside the split (sentence 3 of a test subject) that must be left out.
SEQUENCES = [(vocaset.TRAIN_SUBJECTS[0], 1, 1.0), (vocaset.TRAIN_SUBJECTS[0], 2, 0.8),
             (vocaset.TRAIN_SUBJECTS[1], 1, 0.9), (vocaset.VAL_SUBJECTS[0], 21, 0.7),
             (vocaset.TEST_SUBJECTS[1], 21, 0.8), (vocaset.TEST_SUBJECTS[1], 22, 0.7),
             (vocaset.TEST_SUBJECTS[0], 21, 0.7), (vocaset.TEST_SUBJECTS[0], 3, 0.5)]


def fake_sequence(subject: str, sentence: int, seconds: float):
    """60 fps vertices whose lower inner lip drops with the loudness of the audio, and the audio."""
    rng = np.random.default_rng(31 * sentence + sum(map(ord, subject)))
    n60 = int(seconds * 60)
    env = (np.sin(np.arange(n60) / 60.0 * 2 * np.pi * 3.0 + rng.uniform(0, 6)) > 0).astype(np.float32)
    t = np.arange(int(seconds * AUDIO_RATE)) / AUDIO_RATE
    loud = np.repeat(env, AUDIO_RATE // 60 + 1)[: t.size]
    audio = (loud * 0.4 * np.sin(2 * np.pi * 200 * t) * 32767).astype(np.int16)
    disp = np.zeros((n60, vocaset.N_VERTICES, 3), np.float32)
    disp[:, LOWER, 1] = -0.008 * env  # 8 mm opening
    disp[:, LIPS, 2] += 0.001 * env[:, None]
    disp += rng.normal(0, 1e-5, disp.shape).astype(np.float32)
    return audio, disp


def templates():
    rng = np.random.default_rng(7)
    base = rng.normal(0, 0.05, (vocaset.N_VERTICES, 3)).astype(np.float32)
    base[UPPER] = (0.0, -0.02, 0.1)
    base[LOWER] = (0.0, -0.022, 0.1)  # 2 mm apart at rest
    subjects = {s for s, _, _ in SEQUENCES}
    return {s: base + np.float32(0.001 * i) for i, s in enumerate(sorted(subjects))}


def write_raw(folder, sequences=SEQUENCES):
    folder.mkdir(parents=True, exist_ok=True)
    temps = templates()
    rows, audio, index = [], {}, {}
    for subject, sentence, seconds in sequences:
        wave, disp = fake_sequence(subject, sentence, seconds)
        name = f"sentence{sentence:02d}"
        start = sum(len(r) for r in rows)
        rows.append(temps[subject][None] + disp)
        index.setdefault(subject, {})[name] = {frame: start + frame for frame in range(len(disp))}
        audio.setdefault(subject, {})[name] = {"audio": wave, "sample_rate": AUDIO_RATE}
    np.save(folder / "data_verts.npy", np.concatenate(rows))
    (folder / "raw_audio_fixed.pkl").write_bytes(pickle.dumps(audio, protocol=2))
    (folder / "subj_seq_to_idx.pkl").write_bytes(pickle.dumps(index, protocol=2))
    (folder / "templates.pkl").write_bytes(pickle.dumps(temps, protocol=2))
    return folder


def write_faceformer(folder, sequences=SEQUENCES):
    (folder / "wav").mkdir(parents=True)
    (folder / "vertices_npy").mkdir()
    temps = templates()
    for subject, sentence, seconds in sequences:
        wave, disp = fake_sequence(subject, sentence, seconds)
        stem = f"{subject}_sentence{sentence:02d}"
        soundfile.write(folder / "wav" / f"{stem}.wav", wave, AUDIO_RATE, subtype="PCM_16")
        np.save(folder / "vertices_npy" / f"{stem}.npy", (temps[subject][None] + disp).reshape(len(disp), -1))
    (folder / "templates.pkl").write_bytes(pickle.dumps(temps, protocol=2))
    return folder


def write_lips(path):
    path.write_text(json.dumps({"lips": LIPS, "upper_face": list(range(100, 140)),
                                "lip_upper_inner": UPPER, "lip_lower_inner": {"vertices": [LOWER], "weights": [1.0]}}))
    return path


@pytest.fixture(scope="module")
def raw_folder(tmp_path_factory):
    return write_raw(tmp_path_factory.mktemp("vocaset_raw"))


def test_raw_layout_30fps_displacements_and_split(raw_folder):
    assert vocaset.detect_layout(raw_folder) == "raw"
    train = vocaset.load_sequences(raw_folder, "train")
    test = vocaset.load_sequences(raw_folder, "test")
    assert [(q.subject, q.sentence) for q in train] == sorted([(s, n) for s, n, _ in SEQUENCES[:3]])
    # Sentence 3 of a test subject is not in the test split (only 21-40 are).
    assert sorted((q.subject, q.sentence) for q in test) == sorted((s, n) for s, n, _ in SEQUENCES[4:7])
    q = next(q for q in train if q.sentence == 2)
    wave, disp = fake_sequence(q.subject, 2, 0.8)
    assert q.displacements.shape == (24, vocaset.N_CHANNELS)  # 48 frames at 60 fps -> every 2nd
    np.testing.assert_allclose(q.displacements, disp[::2].reshape(24, -1), atol=1e-6)
    assert abs(q.samples.shape[0] - 0.8 * 16000) <= 2  # resampled 22 kHz -> 16 kHz
    assert vocaset.VERTEX_LAYOUT.kind == "vertex" and vocaset.VERTEX_LAYOUT.face[:4] == ("v0x", "v0y", "v0z", "v1x")


def test_faceformer_layout_reads_the_same_data(raw_folder, tmp_path):
    ff = write_faceformer(tmp_path / "ff")
    assert vocaset.detect_layout(ff) == "faceformer"
    for split in ("train", "val", "test"):
        a, b = vocaset.load_sequences(raw_folder, split), vocaset.load_sequences(ff, split)
        assert [q.name for q in a] == [q.name for q in b] and a
        for qa, qb in zip(a, b):
            np.testing.assert_allclose(qa.displacements, qb.displacements, atol=1e-6)
            np.testing.assert_allclose(qa.samples[:1000], qb.samples[:1000], atol=2e-4)


def test_limit_spreads_over_subjects(raw_folder):
    picked = vocaset.load_sequences(raw_folder, "train", limit=2)
    assert {q.subject for q in picked} == set(vocaset.TRAIN_SUBJECTS[:2])


def test_incomplete_folders_name_what_is_missing(tmp_path):
    raw = write_raw(tmp_path / "raw", SEQUENCES[:1])
    (raw / "raw_audio_fixed.pkl").unlink()
    with pytest.raises(UserError, match=r"lacks raw_audio_fixed\.pkl\."):
        vocaset.load_sequences(raw, "train")
    ff = write_faceformer(tmp_path / "ff", SEQUENCES[:1])
    for f in (ff / "vertices_npy").iterdir():
        f.unlink()
    (ff / "vertices_npy").rmdir()
    with pytest.raises(UserError, match="lacks vertices_npy/"):
        vocaset.load_sequences(ff, "train")
    with pytest.raises(UserError, match="is not a VOCASET folder"):
        vocaset.detect_layout(tmp_path)
    # A FaceFormer conversion begun beside complete raw files does not hide them.
    complete = write_raw(tmp_path / "raw2", SEQUENCES[:1])
    (complete / "wav").mkdir()
    assert vocaset.detect_layout(complete) == "raw"
    bad = write_faceformer(tmp_path / "bad", SEQUENCES[:1])
    np.save(next((bad / "vertices_npy").iterdir()), np.zeros((4, 300), np.float32))
    with pytest.raises(UserError, match="300 values per frame, not 15069"):
        vocaset.load_sequences(bad, "train")
    other = write_faceformer(tmp_path / "other", SEQUENCES[:1])
    (other / "templates.pkl").write_bytes(pickle.dumps({"someone": np.zeros((5023, 3))}, protocol=2))
    with pytest.raises(UserError, match="no template for FaceTalk_170728_03272_TA"):
        vocaset.load_sequences(other, "train")


def test_lip_regions_json_and_flame_masks(tmp_path):
    regions = vocaset.load_lip_regions(write_lips(tmp_path / "lips.json"))
    verts = np.zeros((2, vocaset.N_VERTICES, 3))
    verts[:, LOWER] = [[0.0, -0.003, 0.004], [0.0, 0.0, 0.0]]
    np.testing.assert_allclose(regions.aperture_mm(verts), [5.0, 0.0])  # 3-4-5 triangle, metres -> mm
    masks = {"lips": np.array([5, 6]), "forehead": np.array([1, 2]), "eye_region": np.array([2, 3]),
             "nose": np.array([9]), "scalp": np.array([4000])}
    (tmp_path / "FLAME_masks.pkl").write_bytes(pickle.dumps(masks, protocol=2))
    flame = vocaset.load_lip_regions(tmp_path / "FLAME_masks.pkl")
    assert flame.lips.tolist() == [5, 6] and flame.upper_face.tolist() == [1, 2, 3, 9]
    assert flame.aperture_mm(verts) is None
    (tmp_path / "bad.json").write_text(json.dumps({"lips": [99999]}))
    with pytest.raises(UserError, match="outside"):
        vocaset.load_lip_regions(tmp_path / "bad.json")


def test_train_small_recipe_then_evaluate_prints_both_tables(raw_folder, tmp_path, capsys):
    torch.set_num_threads(1)
    out = tmp_path / "model"
    assert command_line.main(["train", "--config", "configs/face_vocaset_vertex.json", "--small", "--data", str(raw_folder),
                     "--out", str(out), "--steps", "3", "--log-every", "3"]) == 0
    model = load_model(out)
    assert model.layout.kind == "vertex" and len(model.layout.face) == vocaset.N_CHANNELS
    assert model.styles == list(vocaset.TRAIN_SUBJECTS[:2])
    assert model.card["training"]["face"]["steps_done"] == 3
    capsys.readouterr()
    lips = write_lips(tmp_path / "lips.json")
    code = command_line.main(["evaluate", "--model", str(out), "--data", str(raw_folder), "--samples", "2", "--steps", "2",
                     "--lips", str(lips), "--out", str(tmp_path / "eval.json")])
    printed = capsys.readouterr().out
    assert code == 0
    assert "Table 1" in printed and "Table 4" in printed and "1.71" in printed and "0.68" in printed
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result["sequences"] == 3 and result["editing_sequences"] == 2  # Table 4: subject 024 only
    row = result["table1"]["ours s=0.5"]
    assert all(np.isfinite(row[k]) and row[k] >= 0 for k in ("lip_sync", "lve_sq", "lve", "div_l"))
    assert row["ba"] is None and row["div_h"] is None  # VOCASET has no head motion
    # Keeping half of the frames from the ground truth brings the lips closer to it.
    assert result["table4"]["Ip 50%"]["lve_sq"] < result["table4"]["synthesis"]["lve_sq"]


def test_flame_space_recipe_fits_trains_and_evaluates(tmp_path, capsys):
    from tests.synthetic_flame import synthetic_flame, write_2023_pickle

    torch.set_num_threads(1)
    flame = write_2023_pickle(synthetic_flame(), tmp_path / "flame2023.pkl")
    data = write_raw(tmp_path / "raw", [(vocaset.TRAIN_SUBJECTS[0], 1, 0.3), (vocaset.TEST_SUBJECTS[1], 21, 0.3)])
    out = tmp_path / "model"
    recipe = ["--config", "configs/face_vocaset_flame.json", "--small", "--data", str(data), "--out", str(out)]
    assert command_line.main(["train", *recipe]) == 2
    assert "pass --flame FILE" in capsys.readouterr().err
    assert command_line.main(["train", *recipe, "--flame", str(flame), "--steps", "2", "--log-every", "2"]) == 0
    model = load_model(out)
    assert model.layout.kind == "flame" and model.layout.face[:2] == ("Exp1", "Exp2") and len(model.layout.face) == 13
    lips = write_lips(tmp_path / "lips.json")
    capsys.readouterr()
    assert command_line.main(["evaluate", "--model", str(out), "--data", str(data), "--samples", "2", "--steps", "2",
                     "--tables", "1", "--lips", str(lips), "--flame", str(flame), "--out", str(tmp_path / "e.json")]) == 0
    row = json.loads((tmp_path / "e.json").read_text())["table1"]["ours s=1.0"]
    # Decoded through FLAME and compared with the recorded meshes.
    assert all(np.isfinite(row[k]) and row[k] > 0 for k in ("lip_sync", "lve_sq", "lve"))
