"""Style from Reference (engine/generation/reference_style.py) on the shipped model: the take's
statistics move towards the reference's, keys and outside frames stay exact, bad references are
refused in one sentence, and the command line's flags reach the sampler."""
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from engine.core.errors import UserError
from engine.core.motion import Constraints, Motion
from engine.generation import reference_style as rs
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.models.checkpoint import load_model
from engine.models.model import Normaliser
from engine.research.datasets import load_split
from engine.rigs import livelink
from tools.emotion_quality import corpus_face_on

ROOT = Path(__file__).resolve().parents[2]
# The reference speaker: a held-out clip's animation opening 1.6 times wider, smiling and raising
# the brows (what tools/personalise_speaker.py's speaker does, in a few seconds).
CHANGED = {"jawOpen": ("scale", 1.6), "mouthSmile_L": ("add", 0.3), "mouthSmile_R": ("add", 0.3),
           "browInnerUp": ("add", 0.25)}


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return load_model(ROOT / "assets" / "models" / "default")


@pytest.fixture(scope="module")
def clips():
    return load_split(ROOT / "tests" / "data" / "heldout", "test")


@pytest.fixture(scope="module")
def reference_motion(model, clips):
    # The corpus's speech channels on the model's layout (the emotion shapes and the tongue at 0:
    # still, so the style leaves them to the model).
    face = corpus_face_on(np.concatenate([clips[0].face, clips[1].face]), model.layout.face)
    head = np.concatenate([clips[0].head, clips[1].head]) * 2.0
    for name, (how, amount) in CHANGED.items():
        j = model.layout.face.index(name)
        face[:, j] = np.clip(face[:, j] * amount if how == "scale" else face[:, j] + amount, 0.0, 1.0)
    return Motion(30.0, face, head)


@pytest.fixture(scope="module")
def style(model, reference_motion):
    return rs.reference_style(reference_motion.face, 30.0, model.layout.face, head=reference_motion.head)


def _take(model, clip, reference=None, constraints=None, seed=0):
    """One take, its face cut to the model's channels (the style's; the gaze adds eye channels after them)."""
    n = clip.face.shape[0]
    take = run(GenerationJob(model, GenerationRequest(clip.samples, 30.0, n, SampleSettings(seed=seed), constraints,
                                                      reference=reference)))[0]
    take.face = take.face[:, :len(model.layout.face)]
    return take


def _moment_gap(face, style, channels):
    """Per channel |mean - reference mean| + |std - reference std| over the channels the style sets."""
    face = np.asarray(face, np.float64)
    gap = np.abs(face.mean(0) - style.face_mean) + np.abs(face.std(0) - style.face_std)
    return gap[style.used], [c for c, u in zip(channels, style.used) if u]


def test_the_take_moves_towards_the_references_statistics(model, clips, style):
    channels = model.layout.face
    test = clips[2:5]
    own = np.concatenate([_take(model, c, seed=i).face for i, c in enumerate(test)])
    styled_takes = [_take(model, c, style, seed=i) for i, c in enumerate(test)]
    styled = np.concatenate([t.face for t in styled_takes])
    gap_own, names = _moment_gap(own, style, channels)
    gap_styled, _ = _moment_gap(styled, style, channels)
    assert gap_styled.mean() < 0.5 * gap_own.mean()
    for name in CHANGED:  # each changed channel went the reference's way
        k = names.index(name)
        assert gap_styled[k] < gap_own[k], name
    j = channels.index("mouthSmile_L")
    assert styled[:, j].mean() > own[:, j].mean() + 0.15
    assert styled.min() >= 0.0 and styled.max() <= 1.0  # the range bound still holds
    heads = np.concatenate([t.head for t in styled_takes]).std(0)
    own_heads = np.concatenate([_take(model, c, seed=i).head for i, c in enumerate(test)]).std(0)
    assert np.abs(heads - style.head_std).mean() < np.abs(own_heads - style.head_std).mean()


def test_strength_zero_is_the_models_own_style(model, clips, style):
    clip = clips[2]
    assert np.array_equal(_take(model, clip, style.with_strength(0.0)).face, _take(model, clip).face)


def test_keys_stay_exact_and_frames_outside_a_regenerated_range_unchanged(model, clips, style):
    samples = np.concatenate([c.samples for c in clips[3:6]])
    n = int(round(samples.size / 16000 * 30))
    clip = SimpleNamespace(samples=samples, face=np.zeros((n, 1)))
    base = _take(model, clip)
    c = Constraints.empty(n, len(model.layout.face))
    c.face_values[:], c.head_values[:] = base.face, base.head
    a, b = 30, n - 30
    c.face_mask[np.r_[:a, b + 1:n]] = True
    c.head_mask[np.r_[:a, b + 1:n]] = True
    for f, name, v in [(a + 15, "jawOpen", 0.7), (a + 30, "mouthSmile_L", 0.1), (a + 40, "mouthClose", 0.0)]:
        j = model.layout.face.index(name)
        c.face_values[f, j], c.face_mask[f, j] = v, True
    take = _take(model, clip, style, c, seed=3)
    assert np.array_equal(take.face[c.face_mask], c.face_values[c.face_mask])
    assert np.array_equal(take.head[c.head_mask], c.head_values[c.head_mask])
    own = _take(model, clip, None, c, seed=3)
    inside = ~c.face_mask[a:b + 1]
    assert not np.allclose(take.face[a:b + 1][inside], own.face[a:b + 1][inside], atol=1e-3)  # it did restyle


def test_the_lip_rules_keep_closures_shut():
    """mouthClose takes jawOpen's map, jawOpen is scaled about 0, mouthPress keeps its own values."""
    channels = ("jawOpen", "mouthClose", "mouthPress_L", "mouthSmile_L")
    face = np.random.default_rng(0).uniform(0, 0.4, (200, 4))
    face[:, 1] *= 0.2
    style = rs.reference_style(face * [2.0, 0.5, 0.3, 1.0] + [0.0, 0.0, 0.0, 0.3], 30.0, channels)
    assert style.used.tolist() == [True, False, False, True]
    norm = Normaliser(np.array([0.2, 0.03, 0.1, 0.3]), np.array([0.15, 0.04, 0.1, 0.2]))
    shaper = rs.MomentShaper.for_face(style, norm)
    x = torch.from_numpy(np.random.default_rng(1).uniform(0, 0.5, (2, 90, 4))).float()
    x[:, ::3, 1] = x[:, ::3, 0]  # closures: mouthClose equal to jawOpen
    x[:, 1::9, 0] = 0.0  # the jaw at rest
    moved = shaper(norm.encode(x)).double() * torch.as_tensor(norm.std) + torch.as_tensor(norm.mean)
    assert torch.allclose(moved[:, ::3, 1], moved[:, ::3, 0], atol=1e-5)
    assert torch.allclose(moved[:, 1::9, 0], torch.zeros(()).double(), atol=1e-5)
    assert torch.allclose(moved[..., 2], x[..., 2].double(), atol=1e-5)
    jaw_gain = (moved[:, 2::3, 0] / x[:, 2::3, 0].double()).mean()
    assert jaw_gain > 1.5  # the reference opens twice as wide
    assert moved[..., 3].mean() > x[..., 3].double().mean() + 0.2  # and smiles 0.3 more


@pytest.mark.parametrize("change, sentence", [
    (dict(seconds=2.0), "needs 3 to 300 s of animation; this one holds 2.0 s"),
    (dict(fps=0.0), "frame rate must be a positive number"),
    (dict(nan_at=40), "not finite numbers (1 frames, the first at frame 40)"),
    (dict(missing=20), "has 17 of the model's 37 face channels"),
    (dict(still=True), "does not move"),
    (dict(strength=1.5), "strength must be between 0 and 1"),
    (dict(head_frames=10), "head motion must give 3 values per frame"),
])
def test_bad_references_are_refused_in_one_sentence(model, reference_motion, change, sentence):
    fps = change.get("fps", 30.0)
    face = reference_motion.face[:int(change.get("seconds", 10.0) * 30)].copy()
    head = reference_motion.head[:face.shape[0]]
    if "nan_at" in change:
        face[change["nan_at"], 0] = np.nan
    if change.get("still"):
        face[:] = face[0]
    if "head_frames" in change:
        head = head[:change["head_frames"]]
    missing = model.layout.face[:change.get("missing", 0)]
    with pytest.raises(UserError) as refused:
        rs.reference_style(face, fps, model.layout.face, missing, head, change.get("strength", 1.0))
    message = str(refused.value)
    assert sentence in message and message.count(". ") == 0 and message.endswith(".")


def test_a_style_from_other_channels_and_rows_outside_the_file_are_refused(model, clips, style, reference_motion):
    other = rs.reference_style(reference_motion.face[:, :3], 30.0, model.layout.face[:3])
    with pytest.raises(UserError, match="other face channels than the model's"):
        _take(model, clips[2], other)
    take = livelink.take_from_motion(reference_motion, model.layout)
    with pytest.raises(UserError, match="frames 0-9999 are not inside the file's frames"):
        rs.reference_from_take(take, model.layout, (0, 9999))


def _write_reference(path, motion, layout):
    take = livelink.take_from_motion(motion, layout)
    return livelink.write_take_json(path, take) if path.suffix == ".json" else livelink.write_live_link_csv(path, take)


@pytest.mark.parametrize("suffix", [".json", ".csv"])
def test_the_engine_command_passes_the_reference_to_the_sampler(tmp_path, monkeypatch, model, reference_motion,
                                                                suffix):
    from engine.command_line import main

    calls = []
    real = rs.MomentShaper.__call__
    monkeypatch.setattr(rs.MomentShaper, "__call__", lambda self, x0: calls.append(self.strength) or real(self, x0))
    reference = _write_reference(tmp_path / f"reference{suffix}", reference_motion, model.layout)
    audio = ROOT / "assets" / "audio" / "demo_speech.wav"
    out = tmp_path / "take.json"
    assert main(["generate", str(audio), "--out", str(out), "--reference", str(reference),
                 "--reference-frames", "0", "120", "--reference-strength", "0.75"]) == 0
    meta = json.loads(out.read_text())["meta"]["reference"]
    assert meta["frames"] == [0, 120] and meta["seconds"] == pytest.approx(121 / 30, abs=0.01)
    assert meta["strength"] == 0.75 and calls and set(calls) == {0.75}  # face and head, every step
    assert len(calls) == 2 * SampleSettings().steps
    lines = tmp_path / "lines"
    lines.mkdir()
    (lines / "one.wav").write_bytes(audio.read_bytes())
    calls.clear()
    assert main(["batch", "--dir", str(lines), "--out-dir", str(tmp_path / "out"), "--reference", str(reference)]) == 0
    assert len(calls) == 2 * SampleSettings().steps


def test_the_engine_command_refuses_reference_frames_without_a_reference(tmp_path, capsys):
    from engine.command_line import main

    audio = ROOT / "assets" / "audio" / "demo_speech.wav"
    assert main(["generate", str(audio), "--out", str(tmp_path / "t.json"), "--reference-frames", "0", "90"]) == 2
    assert "--reference-frames needs --reference" in capsys.readouterr().err
