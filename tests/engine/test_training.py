"""Training: a tiny model overfits one sequence and samples it back; SGDiff head; resume."""
import json

import numpy as np
import pytest
import torch

from engine.core.channels import ARKIT_LAYOUT
from engine.core.motion import Constraints
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.learning.training import TrainConfig, Trainer, lip_aperture_mm, sgdiff_mask
from engine.models.checkpoint import load_model
from engine.speech.phonemes import ARPABET_PHONES, lip_aperture_proxy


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


def test_lip_aperture_mm_is_the_phoneme_proxy_in_torch():
    rng = np.random.default_rng(3)
    face = rng.uniform(0, 1, (2, 7, len(ARKIT_LAYOUT.face))).astype(np.float32)
    expected = lip_aperture_proxy(face.reshape(-1, face.shape[2]), ARKIT_LAYOUT.face).reshape(2, 7)
    got = lip_aperture_mm(torch.from_numpy(face), ARKIT_LAYOUT.face).numpy()
    assert np.allclose(got, expected, atol=1e-5)
    assert (expected == 0).any() and (expected > 1).any()  # both the clipped and the open case


@pytest.mark.parametrize("option", ["aperture_weight", "shut_aperture_weight"])
def test_aperture_losses_add_a_weighted_term_to_the_face_loss(make_model, make_clip, tmp_path, option):
    clip = make_clip()
    trainer = Trainer(make_model(), [clip], [clip], TrainConfig(batch=8, augment=0.0), tmp_path, log=lambda _: None)
    torch.nn.init.normal_(trainer.model.face.out.weight, std=0.5)  # predictions away from the targets
    batch = trainer.val.batch(8)

    def loss_at(weight: float) -> float:
        setattr(trainer.cfg, option, weight)
        torch.manual_seed(0)
        with torch.no_grad():
            return float(trainer.loss(batch, train=False))

    base, five, ten = loss_at(0.0), loss_at(5.0), loss_at(10.0)
    assert five > base + 1e-4
    assert np.isclose(ten - base, 2 * (five - base), rtol=1e-4)


def test_shut_aperture_loss_leaves_open_lips_alone(make_model, make_clip, tmp_path):
    clip = make_clip()
    clip.face[:, 0] = 0.5 + 0.3 * clip.face[:, 0]  # the jaw always open,
    clip.face[:, 1] = 0.0  # the lips never sealed
    trainer = Trainer(make_model(), [clip], [clip], TrainConfig(batch=8, augment=0.0), tmp_path, log=lambda _: None)
    torch.nn.init.normal_(trainer.model.face.out.weight, std=0.5)
    batch = trainer.val.batch(8)
    losses = []
    for option in ("shut_aperture_weight", "aperture_weight"):
        setattr(trainer.cfg, option, 10.0)
        torch.manual_seed(0)
        with torch.no_grad():
            losses.append(float(trainer.loss(batch, train=False)))
    trainer.cfg.aperture_weight = trainer.cfg.shut_aperture_weight = 0.0
    torch.manual_seed(0)
    with torch.no_grad():
        base = float(trainer.loss(batch, train=False))
    assert losses[0] == pytest.approx(base, abs=1e-6) and losses[1] > losses[0] + 1e-4


def test_lip_gap_geometry_replaces_the_proxy(make_model, make_clip, tmp_path):
    gap = {"rest": [0.0, 0.0, 1.0], "deltas": {"jawOpen": [0.0, -3.0, 4.0], "mouthSmile_L": [2.0, 0.0, 0.0]}}
    clip = make_clip()
    trainer = Trainer(make_model(), [clip], [clip], TrainConfig(lip_gap=gap), tmp_path, log=lambda _: None)
    face = torch.tensor([[[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 1.0]]])  # jawOpen, mouthClose, mouthSmile_L
    expected = [1.0, np.hypot(3.0, 5.0), np.linalg.norm([2.0, -1.5, 3.0])]  # mouthClose has no delta here
    assert np.allclose(trainer._lip_gap_mm()(face)[0].numpy(), expected, atol=1e-3)


def test_a_run_can_stop_partway_through_its_schedule(make_model, make_clip, tmp_path):
    _, result, logs = _train(make_model(), [make_clip()], tmp_path, steps=10, stop_at=4, log_every=2)
    assert result["steps"] == 4 and load_model(tmp_path).card["training"]["face"]["steps_done"] == 4
    last = json.loads(logs[-1])
    assert last["step"] == 4
    # The rate follows the 10-step schedule: the step-4 update used 3e-3 * (1 + cos(pi * 3 / 10)) / 2.
    assert last["lr"] == pytest.approx(3e-3 * 0.5 * (1 + np.cos(np.pi * 3 / 10)))


def test_frame_phone_ids_follow_the_metrics_frames():
    from engine.research.datasets import frame_phone_ids
    from engine.speech.phonemes import ARPABET_PHONES

    ids = frame_phone_ids([("SIL", 0.0, 0.1), ("M", 0.1, 0.2), ("AA1", 0.2, 0.4), ("??", 0.4, 0.5)], 16)
    name = {i: p for i, p in enumerate(ARPABET_PHONES)}
    assert [name.get(i, "-") for i in ids] == ["SIL"] * 3 + ["M"] * 3 + ["AA"] * 6 + ["-"] * 4


def _phone_clip(make_clip):
    from engine.research.datasets import frame_phone_ids

    clip = make_clip()
    # Phones alternate with the clip's loud and quiet stretches, as the jaw does.
    loud = clip.face[:, 0] > clip.face[:, 0].mean()
    phones, start = [], 0
    for t in range(1, clip.n_frames + 1):
        if t == clip.n_frames or loud[t] != loud[start]:
            phones.append(("AA" if loud[start] else "M", start / 30.0, t / 30.0))
            start = t
    clip.phones = frame_phone_ids(phones, clip.n_frames)
    return clip


def test_phone_loss_is_a_weighted_term_that_trains_and_resumes(make_model, make_clip, tmp_path):
    clip = _phone_clip(make_clip)
    trainer = Trainer(make_model(), [clip], [clip], TrainConfig(batch=8, augment=0.0, phone_weight=1.0), tmp_path,
                      log=lambda _: None)
    batch = trainer.val.batch(8)
    assert (batch[5] >= 0).all()

    def loss_at(weight: float) -> float:
        trainer.cfg.phone_weight = weight
        torch.manual_seed(0)
        with torch.no_grad():
            return float(trainer.loss(batch, train=False))

    base, one, two = loss_at(0.0), loss_at(1.0), loss_at(2.0)
    assert one > base + 0.5  # an untrained read-out of 41 phones: about log(41) nats
    assert np.isclose(two - base, 2 * (one - base), rtol=1e-4)

    def phone_ce() -> float:
        with torch.no_grad():
            return float(trainer._phone_loss(trainer._features(batch[0], False), batch[5]))

    before = phone_ce()
    _, result, _ = _train(trainer.model, [clip], tmp_path, steps=60, phone_weight=1.0)
    state = torch.load(tmp_path / "state.pt", weights_only=True)
    trainer = Trainer(trainer.model, [clip], [clip], TrainConfig(batch=8, augment=0.0, phone_weight=1.0, steps=60),
                      tmp_path, log=lambda _: None)
    trainer._resume()
    assert torch.equal(trainer.trainable["phone_head"].weight, state["phone_head"]["weight"])
    assert phone_ce() < 0.5 * before  # the encoder and read-out learned which frames are M and AA


def test_bilabial_frames_weigh_more_in_the_phone_loss(make_model, make_clip, tmp_path):
    clip = _phone_clip(make_clip)
    trainer = Trainer(make_model(), [clip], [clip], TrainConfig(batch=8, augment=0.0, phone_weight=1.0,
                                                                bilabial_phone_weight=4.0), tmp_path, log=lambda _: None)
    batch = trainer.val.batch(8)
    phones = batch[5]
    with torch.no_grad():
        feats = trainer._features(batch[0], False)
        logits = trainer.trainable["phone_head"](feats.transpose(1, 2)).transpose(1, 2)
        weighted = float(trainer._phone_loss(feats, phones))
    is_m = phones == ARPABET_PHONES.index("M")
    assert is_m.any() and (~is_m).any()
    per_frame = torch.nn.functional.cross_entropy(logits[phones >= 0], phones[phones >= 0], reduction="none")
    w = 1.0 + 3.0 * is_m[phones >= 0].float()
    assert np.isclose(weighted, float((w * per_frame).sum() / w.sum()), rtol=1e-5)


def test_phone_loss_needs_a_trained_encoder(make_model, make_clip, tmp_path):
    clip = _phone_clip(make_clip)
    for cfg in (TrainConfig(phone_weight=1.0, train_encoder=False), TrainConfig(part="head", phone_weight=1.0),
                TrainConfig(bilabial_phone_weight=4.0)):
        with pytest.raises(ValueError, match="phone_weight"):
            Trainer(make_model(), [clip], [clip], cfg, tmp_path, log=lambda _: None)


def test_the_folder_holds_the_weight_average_and_training_resumes_from_the_raw_weights(make_model, make_clip,
                                                                                         tmp_path):
    clip = make_clip()
    trainer, _, _ = _train(make_model(), [clip], tmp_path, steps=6, save_every=6, ema=0.99)
    raw = {name: p.detach().clone() for name, p in trainer._averaged()}
    average = {name: t.clone() for name, t in trainer.average.items()}
    net = {f"net.{k}": v for k, v in load_model(tmp_path).face.state_dict().items()}
    state = torch.load(tmp_path / "state.pt", weights_only=True)
    moved = 0
    for name in raw:
        if name.startswith("net."):
            assert torch.equal(net[name], average[name]) and torch.equal(state["raw"][name], raw[name])
            moved += int(not torch.equal(average[name], raw[name]))
    assert moved > 0  # six steps with a decay of at most 0.99: the average lags the raw weights

    resumed = Trainer(make_model(), [clip], [clip], trainer.cfg, tmp_path, log=lambda _: None)
    resumed._resume()
    for name, p in resumed._averaged():
        assert torch.equal(p, raw[name]) and torch.equal(resumed.average[name], average[name])


def test_the_weight_average_ramps_up_from_a_short_memory(make_model, make_clip, tmp_path):
    trainer = Trainer(make_model(), [make_clip()], [], TrainConfig(ema=0.999), tmp_path, log=lambda _: None)
    name, p = next(iter(trainer._averaged()))
    before = trainer.average[name].clone()
    with torch.no_grad():
        p.add_(1.0)
    trainer.step = 1  # the first step's decay is 1 / 5: the average moves most of the way
    trainer._update_average()
    assert torch.allclose(trainer.average[name], before + 0.8)


def test_open_vowel_aperture_loss_weighs_only_open_vowel_frames(make_model, make_clip, tmp_path):
    clip = _phone_clip(make_clip)  # AA on the loud frames, M on the quiet ones
    trainer = Trainer(make_model(), [clip], [clip], TrainConfig(batch=8, augment=0.0), tmp_path, log=lambda _: None)
    torch.nn.init.normal_(trainer.model.face.out.weight, std=0.5)  # predictions away from the targets
    batch = trainer.val.batch(8)

    def loss_at(weight: float, phones: torch.Tensor) -> float:
        trainer.cfg.open_aperture_weight = weight
        torch.manual_seed(0)
        with torch.no_grad():
            return float(trainer.loss((*batch[:5], phones, *batch[6:]), train=False))

    phones = batch[5]
    base, five, ten = (loss_at(w, phones) for w in (0.0, 5.0, 10.0))
    assert five > base + 1e-4 and np.isclose(ten - base, 2 * (five - base), rtol=1e-4)
    # With the AA frames relabelled M the term vanishes: it weighs open-vowel frames only.
    closed = torch.where(phones == ARPABET_PHONES.index("AA"), ARPABET_PHONES.index("M"), phones)
    assert loss_at(10.0, closed) == pytest.approx(loss_at(0.0, closed), abs=1e-6)


def test_channel_weights_scale_their_channels_in_the_face_loss(make_model, make_clip, tmp_path):
    clip = make_clip()
    model = make_model()
    name = model.layout.face[1]

    def loss_with(weights: dict) -> float:
        trainer = Trainer(model, [clip], [clip], TrainConfig(batch=8, augment=0.0, channel_weights=weights),
                          tmp_path, log=lambda _: None)
        torch.nn.init.normal_(trainer.model.face.out.weight, std=0.5, generator=torch.Generator().manual_seed(1))
        torch.manual_seed(0)
        with torch.no_grad():
            return float(trainer.loss(trainer.val.batch(8), train=False))

    plain, one, three, five = loss_with({}), loss_with({name: 1.0}), loss_with({name: 3.0}), loss_with({name: 5.0})
    assert np.isclose(plain, one, rtol=1e-6)  # weight 1 is the plain mean
    assert three > plain + 1e-4 and np.isclose(five - plain, 2 * (three - plain), rtol=1e-4)  # linear in the weight
    with pytest.raises(ValueError, match="lacks: noSuchShape"):
        Trainer(model, [clip], [clip], TrainConfig(channel_weights={"noSuchShape": 2.0}), tmp_path, log=lambda _: None)


def _teacher_setup(make_model, make_clip, tmp_path, emotion="neutral"):
    """A grown model (one more channel, the emotion input) and the model it grew from as its teacher."""
    from dataclasses import replace

    from engine.core.emotion import emotion_features
    from engine.models.checkpoint import save_model
    from engine.models.extend import with_emotion
    from engine.models.model import Normaliser

    base = make_model()
    save_model(base, tmp_path / "teacher")
    grown = with_emotion(base, ("browOuterUp_L",), Normaliser(np.array([0.1], np.float32), np.array([0.2], np.float32)))
    grown.card["training"] = {"face": {"config": {}, "steps_done": 1}}  # trained: its normalisation stays
    clip = make_clip()
    n = clip.face.shape[0]
    clip = replace(clip, face=np.concatenate([clip.face, np.full((n, 1), 0.1, np.float32)], 1),
                   emotion=emotion_features([emotion] * n, np.ones(n)))
    return grown, clip


def _loss(trainer) -> float:
    torch.manual_seed(0)
    with torch.no_grad():
        return float(trainer.loss(trainer.val.batch(8), train=False))


def test_a_teacher_is_learnt_on_neutral_frames_alone(make_model, make_clip, tmp_path):
    def losses(emotion):
        grown, clip = _teacher_setup(make_model, make_clip, tmp_path, emotion)
        plain = Trainer(grown, [clip], [clip], TrainConfig(batch=8, augment=0.0, train_encoder=False, emotion_drop=0.0),
                        tmp_path / "plain", log=lambda _: None)
        taught = Trainer(grown, [clip], [clip], TrainConfig(batch=8, augment=0.0, train_encoder=False, emotion_drop=0.0,
                                                            teacher=str(tmp_path / "teacher"), teacher_weight=2.0),
                         tmp_path / "taught", log=lambda _: None)
        at_start = _loss(plain), _loss(taught)
        torch.nn.init.normal_(grown.face.out.weight, std=0.5, generator=torch.Generator().manual_seed(1))
        return at_start, (_loss(plain), _loss(taught))

    (plain, taught), (plain_moved, taught_moved) = losses("neutral")
    assert np.isclose(plain, taught, rtol=1e-6)  # a grown model predicts its start's speech channels on neutral frames
    assert taught_moved > plain_moved + 1e-3  # moved away from them, it pays for it
    (_, _), (angry_plain, angry_taught) = losses("angry")
    assert np.isclose(angry_plain, angry_taught, rtol=1e-6)  # an emotion's frames are the student's own


def test_a_teacher_must_hear_what_the_student_hears(make_model, make_clip, tmp_path):
    from engine.models.checkpoint import save_model

    grown, clip = _teacher_setup(make_model, make_clip, tmp_path)
    with pytest.raises(ValueError, match="frozen encoder"):
        Trainer(grown, [clip], [clip], TrainConfig(teacher=str(tmp_path / "teacher"), teacher_weight=1.0),
                tmp_path / "a", log=lambda _: None)
    other = make_model()
    torch.nn.init.normal_(next(other.encoder.parameters()), generator=torch.Generator().manual_seed(2))
    save_model(other, tmp_path / "other")
    with pytest.raises(ValueError, match="audio encoder"):
        Trainer(grown, [clip], [clip], TrainConfig(train_encoder=False, teacher=str(tmp_path / "other"), teacher_weight=1.0),
                tmp_path / "b", log=lambda _: None)


def test_snapshots_are_kept_every_so_many_steps(make_model, make_clip, tmp_path):
    _train(make_model(), [make_clip()], tmp_path, steps=6, save_every=5, keep_every=4)
    assert sorted(p.name for p in (tmp_path / "snapshots").iterdir()) == ["step_4"]
    kept = load_model(tmp_path / "snapshots" / "step_4")
    assert kept.card["training"]["face"]["steps_done"] == 4
