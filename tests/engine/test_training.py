"""Training: a tiny model overfits one sequence and samples it back; SGDiff head; resume."""
import json

import numpy as np
import pytest
import torch

from engine.checkpoint import load_model
from engine.motion import Constraints
from engine.pipeline import GenerationJob, GenerationRequest, run
from engine.sampling import SampleSettings
from engine.training import TrainConfig, Trainer, sgdiff_mask


def _train(model, clips, tmp_path, **cfg):
    torch.set_num_threads(1)
    config = TrainConfig(**{"batch": 16, "window": 30, "lr": 3e-3, "augment": 0.0, "log_every": 50,
                            "save_every": 10_000, **cfg})
    logs = []
    trainer = Trainer(model, clips, clips, config, tmp_path, log=logs.append)
    return trainer, trainer.run(), logs


@pytest.mark.slow
def test_tiny_model_overfits_one_sequence_and_samples_it_back(make_model, make_clip, tmp_path):
    model = make_model(styles=("a",), with_head=False)
    clip = make_clip(seconds=3.0)
    _, result, logs = _train(model, [clip], tmp_path, steps=500, cond_drop=0.0)
    assert result["steps"] == 500
    first, last = json.loads(logs[0])["loss"], json.loads(logs[-1])["loss"]
    assert last < 0.2 * first
    model.eval()
    req = GenerationRequest(clip.samples, 30.0, clip.n_frames, SampleSettings(steps=20, guidance=1.0, seed=0))
    out = run(GenerationJob(model, req))[0]
    jaw_err = np.abs(out.face[:, 0] - clip.face[:, 0]).mean()
    assert jaw_err < 0.1, jaw_err  # the jaw opens and closes with the audio bursts (range 0..0.8)
    # The untrained model cannot do this: it predicts the data mean.
    assert np.abs(clip.face[:, 0] - clip.face[:, 0].mean()).mean() > 0.3


@pytest.mark.slow
def test_sgdiff_head_learns_to_follow_known_frames(make_model, make_clip, tmp_path):
    model = make_model(styles=("a",))
    clips = [make_clip(seconds=4.0, seed=s) for s in range(3)]
    _train(model, clips, tmp_path, part="face", steps=30)
    _, result, _ = _train(model, clips, tmp_path, part="head", steps=300, window=64)
    assert result["steps"] == 300
    clip = clips[0]
    c = Constraints.empty(clip.n_frames, 3)
    keys = np.arange(0, clip.n_frames, 15)
    c.head_mask[keys] = True
    c.head_values[keys] = clip.head[keys]
    req = GenerationRequest(clip.samples, 30.0, clip.n_frames, SampleSettings(steps=20, seed=2), c)
    head = run(GenerationJob(model.eval(), req))[0].head
    assert np.abs(head[keys] - clip.head[keys]).max() <= 1e-6
    # Between the keys the model interpolates sensibly rather than jumping away from them.
    free = np.setdiff1d(np.arange(clip.n_frames), keys)
    assert np.abs(head[free] - clip.head[free]).mean() < 0.5 * np.abs(clip.head).mean() + 0.01


def test_training_resumes_from_its_folder(make_model, make_clip, tmp_path):
    clip = make_clip()
    trainer, _, _ = _train(make_model(), [clip], tmp_path, steps=6, save_every=3)
    assert (tmp_path / "state.pt").is_file() and (tmp_path / "card.json").is_file()
    saved = load_model(tmp_path)
    assert saved.card["training"]["face"]["steps_done"] == 6
    resumed, result, logs = _train(make_model(), [clip], tmp_path, steps=9, save_every=3)
    assert json.loads(logs[0]) == {"resumed_at_step": 6, "part": "face"}
    assert result["steps"] == 9


def test_sgdiff_masks_cover_all_modes():
    rng = np.random.default_rng(0)
    masks = np.stack([sgdiff_mask(rng, 120) for _ in range(400)])
    share = masks.mean(axis=1)
    assert (share == 0).mean() > 0.1  # unconditional samples
    assert ((share > 0) & (share < 0.2)).mean() > 0.1  # sparse keys / short in-between ends
    assert (share > 0.5).mean() > 0.05  # a noisy window inside a known sequence
    assert masks[:, 0].mean() > 0.2 and masks[:, -1].mean() > 0.2


def test_fine_tuning_keeps_normalisation_history_and_a_frozen_encoder(make_model, make_clip, tmp_path):
    clip = make_clip()
    _train(make_model(), [clip], tmp_path, steps=4)
    base = load_model(tmp_path)
    encoder_before = {k: v.clone() for k, v in base.encoder.state_dict().items()}
    other = make_clip(seed=5)
    other.face = other.face * 0.5 + 0.3  # data with other statistics must not refit the normaliser
    (tmp_path / "state.pt").unlink()  # a new run, not a resumed one
    _, result, _ = _train(base, [other], tmp_path, steps=3, train_encoder=False)
    tuned = load_model(tmp_path)
    assert np.array_equal(tuned.face_norm.mean, base.face_norm.mean)
    assert all(torch.equal(v, encoder_before[k]) for k, v in tuned.encoder.state_dict().items())
    training = tuned.card["training"]
    assert training["face"]["steps_done"] == 3 and training["history"][0]["steps_done"] == 4
