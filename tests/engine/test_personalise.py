"""Personalisation: the new style row, fine-tuning with early stopping and cancel, the style
distance, saving and reloading, reference folders and time splits, the CLI, and bad inputs."""
import json
import re

import numpy as np
import pytest
import torch

from engine.command_line import main
from engine.command_line.export import write_takes
from engine.core.channels import ChannelLayout
from engine.core.errors import UserError
from engine.core.motion import Motion
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.learning import personalise as P
from engine.learning.reference_data import protocol_split, read_pairs, split_by_seconds, split_held_out
from engine.models.checkpoint import load_model, save_model
from engine.models.model import Normaliser
from engine.research import style_measures as S

FAST = dict(steps=40, batch=16, eval_every=10, patience=3, lr=1e-2)
LAYOUT = ChannelLayout("arkit", ("jawOpen", "mouthClose", "mouthSmile_L"))  # tests/engine/conftest.py's


@pytest.fixture
def target_clip(make_clip):
    def clip_of(seconds=3.0, seed=0):
        """The target speaker: the base data's audio-jaw relation, a wider jaw and a broad smile."""
        clip = make_clip(seconds, seed)
        clip.face[:, 0] = np.minimum(clip.face[:, 0] * 1.2, 1.0)
        clip.face[:, 2] = 0.6
        return clip
    return clip_of


@pytest.fixture
def base(make_model, make_clip):
    torch.manual_seed(0)
    model = make_model()
    assert model.layout == LAYOUT
    # The base's training data: jaw 0.4 +- 0.35, lips shut 0.5 +- 0.45, smile 0.2 +- 0.1.
    model.face_norm = Normaliser(np.array([0.4, 0.5, 0.2], np.float32), np.array([0.35, 0.45, 0.1], np.float32))
    torch.nn.init.normal_(model.face.out.weight, std=0.02)  # a base that is not all zeros
    return model


@pytest.fixture
def reference(target_clip):
    return [target_clip(3.0, s) for s in range(3)], [target_clip(2.0, 10)]


def test_add_style_grows_the_embedding_and_keeps_the_old_rows(make_model, tmp_path):
    model = make_model()
    old = model.face.style.weight.detach().clone()
    row = torch.arange(old.shape[0], dtype=torch.float32)
    P.add_style(model, "new", row)
    assert model.styles == ["a", "b", "new"] and model.default_style == "new"
    assert torch.equal(model.face.style.weight[:, :2], old) and torch.equal(model.face.style.weight[:, 2], row)
    reloaded = load_model(save_model(model, tmp_path / "m"))
    assert reloaded.styles == ["a", "b", "new"]
    assert torch.equal(reloaded.face.style.weight, model.face.style.weight)
    with pytest.raises(UserError, match="already has a style"):
        P.add_style(model, "a", row)


@pytest.mark.parametrize("group", P.PARAM_GROUPS)
def test_parameter_groups_unfreeze_only_their_part(make_model, group):
    model = make_model()
    params = P.trainable_parameters(model, group)
    ids = {id(p) for p in params}
    assert id(model.face.out.weight) in ids and id(model.face.style.weight) in ids
    assert (id(model.face.up[0].weight) in ids) == (group != "style_out")
    assert (id(model.face.down[0].weight) in ids) == (group == "all")
    assert not any(p.requires_grad for p in model.encoder.parameters())


def test_personalising_moves_the_style_towards_the_reference_and_leaves_the_base_alone(base, reference, target_clip):
    train, val = reference
    before_weights = {k: v.clone() for k, v in base.face.state_dict().items()}
    test = [target_clip(2.0, 20), target_clip(2.0, 21)]
    before = S.measure(base, test, "a", steps=4)
    result = P.personalise(base, train, val, P.PersonaliseConfig(style_name="target", params="decoder",
                                                                 init="nearest", **FAST))
    after = S.measure(result.model, test, None, steps=4)
    assert after["style_distance"] < 0.7 * before["style_distance"]
    assert result.report["val_loss"]["best"] < result.report["val_loss"]["before"]
    assert result.report["init"]["kind"] == "nearest" and result.report["init"]["style"] in ("a", "b")
    assert result.report["reference_s"] == {"train": 9.0, "val": 2.0}
    assert result.report["warning"] == "Only 11 s of reference: 30 s or more give a reliable style."
    assert all(torch.equal(v, before_weights[k]) for k, v in base.face.state_dict().items())
    assert base.styles == ["a", "b"]


def test_style_out_changes_only_the_new_row_of_the_style_embedding(base, reference):
    result = P.personalise(base, *reference, P.PersonaliseConfig(params="style_out", init="mean", **FAST))
    style = result.model.face.style.weight
    assert torch.equal(style[:, :2], base.face.style.weight)
    assert not torch.allclose(style[:, 2], base.face.style.weight.mean(dim=1))
    assert torch.equal(result.model.face.up[0].weight, base.face.up[0].weight)


def test_early_stopping_keeps_the_best_weights(base, reference):
    # A learning rate far too high makes the held-out loss worse after its best point.
    config = P.PersonaliseConfig(params="all", steps=300, batch=8, eval_every=1, patience=2, lr=0.5)
    result = P.personalise(base, *reference, config)
    report = result.report
    assert report["stopped_by"] == "early_stopping" and report["steps_done"] < 300
    assert report["best_step"] <= report["steps_done"] - 2
    assert report["val_loss"]["best"] <= report["val_loss"]["before"]


def test_cancel_and_progress(base, reference):
    seen = []
    result = P.personalise(base, *reference, P.PersonaliseConfig(**FAST), progress=seen.append,
                           should_stop=lambda: len(seen) >= 5)
    assert result.report["stopped_by"] == "cancel" and result.report["steps_done"] < FAST["steps"]
    assert seen[0].phase == "preparing" and seen[-1].phase == "done"
    assert [p.step for p in seen if p.phase == "training"] == sorted(p.step for p in seen if p.phase == "training")


def test_style_distance_is_zero_for_the_same_style_and_counts_mean_and_spread():
    a = np.random.default_rng(0).random((200, 3))
    assert S.style_distance([a], [a])["style_distance"] == pytest.approx(0.0)
    shifted = S.style_distance([a + 0.1], [a])
    assert shifted["mean_diff"] == pytest.approx(0.1) and shifted["std_diff"] == pytest.approx(0.0)
    scaled = S.style_distance([a * 2.0], [a])
    assert scaled["std_diff"] == pytest.approx(a.std(0).mean())


def test_saved_model_reloads_and_generates_in_the_new_style(base, reference, target_clip, tmp_path):
    result = P.personalise(base, *reference, P.PersonaliseConfig(style_name="target", steps=10, batch=8))
    base.card["sampler"] = {"steps": 10}
    folder = P.save_personalised(result, tmp_path / "target", "/models/base", base, metrics={"x": 1.0})
    card = json.loads((folder / "card.json").read_text())
    assert card["base_model"]["folder"] == "/models/base" and card["base_model"]["styles"] == ["a", "b"]
    assert card["personalisation"]["reference_s"]["train"] == 9.0 and card["personalisation"]["metrics"] == {"x": 1.0}
    assert card["personalisation"]["config"]["params"] == P.PersonaliseConfig.params
    assert card["sampler"] == {"steps": 10}
    model = load_model(folder)
    assert model.default_style == "target"
    clip = target_clip(1.0, 5)
    take = run(GenerationJob(model, GenerationRequest(clip.samples, 24.0, 24, SampleSettings(steps=3))))[0]
    assert take.face.shape == (24, len(LAYOUT.face)) and np.isfinite(take.face).all()
    with pytest.raises(UserError, match="already holds a model"):
        P.save_personalised(result, folder, None, base)


def test_bad_references_give_clear_errors(base, reference, target_clip):
    train, val = reference
    wrong = target_clip(6.0)
    wrong.face = wrong.face[:, :2]
    with pytest.raises(UserError, match="2 face channels but the model has 3"):
        P.PersonaliseJob(base, [wrong], val)
    with pytest.raises(UserError, match="at least 5 s"):
        P.PersonaliseJob(base, [target_clip(2.0)], val)
    still = target_clip(6.0)
    still.face[:] = 0.3
    with pytest.raises(UserError, match="does not move"):
        P.PersonaliseJob(base, [still], val)
    silent = target_clip(6.0)
    silent.samples[:] = 0.0
    with pytest.raises(UserError, match="silent"):
        P.PersonaliseJob(base, [silent], val)
    with pytest.raises(UserError, match="held-out part"):
        P.PersonaliseJob(base, train, [])
    with pytest.raises(UserError, match="already has a style"):
        P.PersonaliseJob(base, train, val, P.PersonaliseConfig(style_name="b"))
    with pytest.raises(UserError, match="Unknown parameter group"):
        P.PersonaliseJob(base, train, val, P.PersonaliseConfig(params="encoder"))


# --- reference folders and splits ----------------------------------------------------------------

def write_pair(folder, name, clip, fps=24.0, suffix=".npz", channels=LAYOUT.face):
    import soundfile

    from engine.core.timing import resample_frames

    n = int(round((clip.n_frames - 1) * fps / 30.0)) + 1
    face = resample_frames(clip.face, 30.0, fps, n)
    order = [LAYOUT.face.index(c) for c in channels]
    motion = Motion(fps, face[:, order], np.zeros((n, 3), np.float32))
    soundfile.write(folder / f"{name}.wav", clip.samples, 16000)
    write_takes(folder / f"{name}{suffix}", [motion], ChannelLayout("arkit", tuple(channels)), {})


def test_pairs_folder_reads_exported_takes_at_any_fps_and_channel_order(target_clip, tmp_path):
    clips = [target_clip(3.0, 1), target_clip(2.0, 2)]
    write_pair(tmp_path, "a_take", clips[0], fps=24.0, suffix=".csv", channels=tuple(reversed(LAYOUT.face)))
    write_pair(tmp_path, "b_take", clips[1], fps=60.0, suffix=".npz")
    (tmp_path / "notes.txt").write_text("ignored")
    read, names = read_pairs(tmp_path, LAYOUT)
    assert names == ["a_take", "b_take"]
    assert [c.n_frames for c in read] == [clips[0].n_frames, clips[1].n_frames]
    for got, want in zip(read, clips):
        np.testing.assert_allclose(got.face[:, 2], want.face[:, 2], atol=1e-5)
        assert np.abs(got.face - want.face).mean() < 0.05  # resampling at 24 fps smooths the bursts' edges


def test_pairs_folder_errors(target_clip, tmp_path):
    with pytest.raises(UserError, match="no \\(audio, motion\\) pairs"):
        read_pairs(tmp_path, LAYOUT)
    write_pair(tmp_path, "x", target_clip(2.0), channels=LAYOUT.face[:2])
    with pytest.raises(UserError, match="do not match the model's: mouthSmile_L missing"):
        read_pairs(tmp_path, LAYOUT)
    with pytest.raises(UserError, match="does not exist"):
        read_pairs(tmp_path / "nope", LAYOUT)


def test_time_splits_cut_clips_at_exact_seconds(target_clip):
    clips = [target_clip(4.0, s) for s in range(3)]  # 12 s
    a, b, c = split_by_seconds(clips, [5.0, 3.0, 10.0])
    assert [x.n_frames for x in a] == [120, 30] and [x.n_frames for x in b] == [90] and [x.n_frames for x in c] == [120]
    assert a[1].samples.shape[0] == 16000  # audio cut with the frames
    np.testing.assert_array_equal(b[0].face, clips[1].face[30:120])
    train, val = split_held_out(clips, 0.25)
    assert P.seconds_of(train) == pytest.approx(9.0) and P.seconds_of(val) == pytest.approx(3.0)
    with pytest.raises(UserError, match="needs 120 s"):
        protocol_split(clips, "vocaset")
    train, val, test = protocol_split([target_clip(40.0, s) for s in range(3)], "vocaset")
    assert [P.seconds_of(x) for x in (train, val, test)] == pytest.approx([60.0, 30.0, 30.0])


def test_cli_personalises_a_folder_and_reports_errors(base, target_clip, tmp_path, capsys):
    base_dir = save_model(base, tmp_path / "base")
    data = tmp_path / "pairs"
    data.mkdir()
    for s in range(3):
        write_pair(data, f"take{s}", target_clip(3.0, s))
    assert main(["personalise", "--model", str(base_dir), "--data", str(data), "--out", str(tmp_path / "mine"),
                 "--steps", "6", "--params", "style_out"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["style"] == "mine" and summary["steps_done"] <= 6
    assert load_model(tmp_path / "mine").styles == ["a", "b", "mine"]
    assert main(["personalise", "--model", str(base_dir), "--data", str(data), "--out", str(tmp_path / "p2"),
                 "--protocol", "vocaset"]) == 2
    assert "needs 120 s" in capsys.readouterr().err
    assert main(["personalise", "--model", str(base_dir), "--data", str(data), "--out", str(tmp_path / "mine")]) == 2
    assert "already holds a model" in capsys.readouterr().err


def test_vocaset_protocol_measures_the_test_part_and_records_it_in_the_card(base, target_clip, tmp_path):
    base_dir = save_model(base, tmp_path / "base")
    data = tmp_path / "subject"
    data.mkdir()
    for s in range(3):
        write_pair(data, f"sentence{s:02d}", target_clip(41.0, s), fps=30.0)
    summary = S.personalise_folder(base_dir, data, tmp_path / "subject_model", P.PersonaliseConfig(steps=3, batch=8),
                                   protocol="vocaset")
    assert summary["reference_s"] == {"train": 60.0, "val": 30.0} and "warning" not in summary
    card = json.loads((tmp_path / "subject_model" / "card.json").read_text())
    metrics = card["personalisation"]["metrics"]
    assert metrics["protocol"] == "vocaset" and metrics["test_s"] == pytest.approx(30.0)
    for when in ("before", "after"):
        assert {"style_distance", "lip_dtw_mm"} <= set(metrics[when])


# --- motion files that would make the loader allocate without bound ------------------------------

def _motion_with_fps(folder, suffix, fps, frames=40):
    """A motion file of `frames` frames in LAYOUT whose declared frame rate is `fps`."""
    face = np.full((frames, len(LAYOUT.face)), 0.3, np.float32)
    path = folder / f"take{suffix}"
    if suffix == ".csv":  # the csv's rate comes from time_s
        header = "frame,time_s," + ",".join(LAYOUT.face)
        rows = [f"{i},{i / fps!r}," + ",".join("0.3" for _ in LAYOUT.face) for i in range(frames)]
        path.write_text("\n".join([header, *rows]) + "\n")
    else:
        write_takes(path, [Motion(fps, face, np.zeros((frames, 3), np.float32))], LAYOUT, {})
    return path


@pytest.mark.parametrize("suffix", [".npz", ".json", ".csv"])
@pytest.mark.parametrize("fps,fragment", [(1e-9, "has a frame rate of 1e-09 fps, outside 1 to 1000"),
                                          (5e6, "has a frame rate of 5e+06 fps, outside 1 to 1000")])
def test_a_motion_frame_rate_far_from_any_real_one_is_refused_before_resampling(tmp_path, monkeypatch, suffix, fps,
                                                                              fragment):
    import engine.learning.reference_data as R

    path = _motion_with_fps(tmp_path, suffix, fps)
    monkeypatch.setattr(R, "resample_frames", lambda *a: pytest.fail("resampling started"))
    with pytest.raises(UserError, match=re.escape(f"{path.name} {fragment}.")):
        R.read_motion_file(path, LAYOUT)


def test_a_motion_longer_than_the_longest_audio_is_refused(tmp_path):
    from engine.learning.reference_data import read_motion_file

    path = _motion_with_fps(tmp_path, ".json", 1.0, frames=1801)  # 30 min 1 s at 1 fps
    with pytest.raises(UserError, match=r"take.json lasts 30.02 minutes, longer than the longest audio \(30 minutes\)"):
        read_motion_file(path, LAYOUT)


def test_a_motion_npz_declaring_a_terabyte_face_and_a_motion_fifo_are_one_sentence(tmp_path):
    import io
    import os
    import zipfile

    from engine.learning.reference_data import read_motion_file

    path = _motion_with_fps(tmp_path, ".npz", 30.0)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": (10**11, 3)})
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("face.npy", header.getvalue() + b"\0" * 48)
    with pytest.raises(UserError, match=r"its entry face declares the shape \(100000000000, 3\)"):
        read_motion_file(path, LAYOUT)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(UserError, match=r"is a named pipe \(FIFO\), not a regular file"):
        read_motion_file(fifo, LAYOUT)


def test_personalise_command_with_a_motion_at_a_billionth_of_a_frame_per_second(base, target_clip, tmp_path, capsys):
    import soundfile

    base_dir = save_model(base, tmp_path / "base")
    data = tmp_path / "pairs"
    data.mkdir()
    _motion_with_fps(data, ".npz", 1e-9)
    soundfile.write(data / "take.wav", target_clip(3.0).samples, 16000)
    assert main(["personalise", "--model", str(base_dir), "--data", str(data), "--out", str(tmp_path / "mine")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "take.npz has a frame rate of 1e-09 fps" in err and "Traceback" not in err
    assert not (tmp_path / "mine").exists()


def test_a_model_with_emotions_learns_the_reference_as_its_neutral(base, reference):
    """Takes ask for a learnt style as Neutral (emotion given, every intensity 0), so the reference
    is learnt under that condition, not under 'no emotion given'."""
    from engine.core.emotion import EMOTION_DIM
    from engine.models.extend import with_emotion

    grown = with_emotion(base)
    seen = []
    original = type(grown.face).forward

    def spy(net, x, t, audio, style=None, emotion=None):
        seen.append(emotion)
        return original(net, x, t, audio, style, emotion)

    type(grown.face).forward = spy
    try:
        result = P.personalise(grown, *reference, P.PersonaliseConfig(**{**FAST, "steps": 3, "eval_every": 1}))
    finally:
        type(grown.face).forward = original
    assert result.model.emotion_dim == EMOTION_DIM and seen
    neutral = torch.zeros(EMOTION_DIM)
    neutral[-1] = 1.0
    assert all(e is not None and torch.equal(e[0, 0], neutral) and torch.equal(e[-1, -1], neutral) for e in seen)
