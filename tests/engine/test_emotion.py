"""Emotion: the names and curves, the networks' emotion input, the sampler and pipeline reading
it, cards with and without it, and the corpus layers that keep the lips' speech shapes."""
import json

import numpy as np
import pytest
import torch

from engine.core.channels import ARKIT_EMOTION_CHANNELS, ARKIT_EXPRESSIVE_CHANNELS, ARKIT_SPEECH_CHANNELS
from engine.core.emotion import (AU_SHAPES, EMOTION_DIM, EMOTIONS, EXPRESSED, PROTOTYPES, EmotionCurve,
                                 curve_from_keys, emotion_features, emotion_shapes)
from engine.core.errors import UserError
from engine.generation import sampling
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.models.card_schema import CardError, check_card
from engine.models.checkpoint import load_model, save_model
from engine.models.extend import with_emotion
from engine.models.model import Normaliser
from engine.rigs.conventions import ARKIT_CHANNELS


def test_every_au_shape_is_an_arkit_channel_and_every_emotion_shape_is_written():
    shapes = {s for names in AU_SHAPES.values() for s in names}
    assert shapes <= set(ARKIT_CHANNELS)
    assert set(ARKIT_EMOTION_CHANNELS) <= shapes  # no new channel without an AU that drives it
    assert shapes <= set(ARKIT_EXPRESSIVE_CHANNELS)
    assert PROTOTYPES["happy"] == (6, 12) and PROTOTYPES["afraid"] == (1, 2, 4, 5, 7, 20, 26)
    assert set(PROTOTYPES) == set(EMOTIONS)


def test_features_hold_each_frames_intensity_in_its_emotions_column():
    f = emotion_features(["neutral", "happy", "sad"], [1.0, 0.5, 0.25])
    assert f.shape == (3, EMOTION_DIM)
    assert (f[:, -1] == 1).all() and (f[0, :-1] == 0).all()
    assert f[1, EXPRESSED.index("happy")] == 0.5 and f[2, EXPRESSED.index("sad")] == 0.25
    assert f[1].sum() == 1.5


def test_keys_hold_the_emotion_and_run_the_intensity_linearly():
    curve = curve_from_keys([(10, "angry", 1.0), (0, "happy", 0.0)], 16)
    assert curve.names[:10] == ("happy",) * 10 and curve.names[10:] == ("angry",) * 6
    assert curve.intensity[5] == pytest.approx(0.5) and curve.intensity[15] == 1.0
    assert curve.summary() == "happy 0-0.9, angry 1"
    with pytest.raises(UserError, match="between 0 and 1"):
        EmotionCurve.constant("happy", 1.5, 4)
    with pytest.raises(UserError, match="Unknown emotion"):
        curve_from_keys([(0, "smug", 1.0)], 4)


def _grown(make_model):
    base = make_model()
    grown = with_emotion(base, ("browOuterUp_L",), Normaliser(np.array([0.1], np.float32), np.array([0.2], np.float32)))
    return base, grown


def test_a_grown_model_samples_exactly_as_the_model_it_grew_from(make_model, make_clip):
    base = make_model()
    grown = with_emotion(base)  # the emotion input alone: the same channels, so the same noise
    clip = make_clip()
    n = clip.face.shape[0]
    settings = SampleSettings(takes=2, seed=3, guidance=0.5)
    a = run(GenerationJob(base, GenerationRequest(clip.samples, 30.0, n, settings)))
    b = run(GenerationJob(grown, GenerationRequest(clip.samples, 30.0, n, settings,
                                                   emotion=EmotionCurve.constant("angry", 1.0, n))))
    for x, y in zip(a, b):
        assert np.array_equal(x.face, y.face) and np.array_equal(x.head, y.head)


def test_grown_channels_leave_the_old_ones_as_they_were(make_model):
    base, grown = _grown(make_model)
    torch.manual_seed(0)
    x, t, audio = torch.randn(2, 40, 3), torch.tensor([100, 900]), torch.randn(2, 40, base.encoder.out_dim)
    style, emotion = base.style_vector(None, 2), torch.rand(2, 40, EMOTION_DIM)
    with torch.no_grad():
        old = base.face(x, t, audio, style)
        new = grown.face(torch.cat([x, torch.randn(2, 40, 1)], 2), t, audio, style, emotion)
    assert torch.equal(old, new[..., :3]) and torch.equal(new[..., 3], torch.zeros(2, 40))
    assert grown.face_norm.mean[-1] == np.float32(0.1) and np.array_equal(grown.face_norm.mean[:3], base.face_norm.mean)


def test_the_emotion_curve_reaches_both_networks_on_every_step(make_model, make_clip, monkeypatch):
    _, model = _grown(make_model)
    clip = make_clip()
    n = clip.face.shape[0]
    curve = curve_from_keys([(0, "happy", 1.0), (n - 1, "sad", 0.5)], n)
    seen = []
    original = sampling._guided

    def spy(net, x, t, audio, style, scale, batched=True, emotion=None):
        seen.append((net is model.face, emotion))
        return original(net, x, t, audio, style, scale, batched, emotion)

    monkeypatch.setattr(sampling, "_guided", spy)
    run(GenerationJob(model, GenerationRequest(clip.samples, 30.0, n, SampleSettings(steps=3, guidance=0.5),
                                               emotion=curve)))
    assert len(seen) == 6 and {face for face, _ in seen} == {True, False}
    expected = torch.from_numpy(curve.features())
    for _, emotion in seen:
        assert emotion.shape[1:] == expected.shape  # the clip's frames, model grid = scene grid at 30 fps
        assert torch.allclose(emotion[0], expected)


def test_emotion_changes_a_trained_networks_prediction_but_keys_stay_exact(make_model, make_clip):
    _, model = _grown(make_model)
    torch.nn.init.normal_(model.face.out.weight, std=0.3)
    for infusion in [model.face.inp_audio, *model.face.down_audio, *model.face.up_audio]:
        torch.nn.init.normal_(infusion.proj.weight, std=0.5)
    clip = make_clip()
    n = clip.face.shape[0]
    from engine.core.motion import Constraints

    c = Constraints.empty(n, len(model.layout.face))
    c.face_mask[20, 0] = True
    c.face_values[20, 0] = 0.37
    takes = {}
    for name in ("neutral", "surprised"):
        request = GenerationRequest(clip.samples, 30.0, n, SampleSettings(seed=1), constraints=c,
                                    emotion=EmotionCurve.constant(name, 1.0, n))
        takes[name] = run(GenerationJob(model, request))[0]
        assert takes[name].face[20, 0] == np.float32(0.37)
    assert np.abs(takes["neutral"].face - takes["surprised"].face).max() > 1e-3


def test_a_model_without_emotion_refuses_an_emotion_but_runs_neutral(make_model, make_clip):
    model, clip = make_model(), make_clip()
    n = clip.face.shape[0]
    run(GenerationJob(model, GenerationRequest(clip.samples, 30.0, n, emotion=EmotionCurve.constant("neutral", 1.0, n))))
    with pytest.raises(UserError, match="no emotion input"):
        GenerationJob(model, GenerationRequest(clip.samples, 30.0, n, emotion=EmotionCurve.constant("sad", 0.5, n)))
    with pytest.raises(UserError, match="clip length"):
        GenerationJob(model, GenerationRequest(clip.samples, 30.0, n, emotion=EmotionCurve.constant("sad", 0.5, n - 1)))


def test_cards_with_emotion_save_load_and_are_bounded(make_model, tmp_path):
    _, grown = _grown(make_model)
    save_model(grown, tmp_path / "m")
    card = json.loads((tmp_path / "m" / "card.json").read_text())
    assert card["emotions"] == list(EMOTIONS) and card["face"]["config"]["emotion_dim"] == EMOTION_DIM
    assert load_model(tmp_path / "m").emotion_dim == EMOTION_DIM
    for change, message in ((lambda c: c["face"]["config"].update(emotion_dim=3), "not 0 or 7"),
                            (lambda c: c["face"]["config"].update(emotion_dim=10_000), "more than 7"),
                            (lambda c: c.update(emotions=["happy"]), "emotions is"),
                            (lambda c: c.pop("emotions"), "emotions is missing")):
        bad = json.loads(json.dumps(card))
        change(bad)
        with pytest.raises(CardError, match=message):
            check_card(bad)


def test_an_old_card_without_emotion_loads_and_runs(make_model, make_clip, tmp_path):
    save_model(make_model(), tmp_path / "old")
    card = json.loads((tmp_path / "old" / "card.json").read_text())
    assert "emotions" not in card and "emotion_dim" not in card["face"]["config"]
    model, clip = load_model(tmp_path / "old"), make_clip()
    assert model.emotion_dim == 0
    assert run(GenerationJob(model, GenerationRequest(clip.samples, 30.0, 10)))[0].face.shape == (10, 3)


def test_the_corpus_layers_keep_closures_sealed_and_show_the_aus():
    from tools.corpus.emotion_layers import apply_emotion, offset_matrix
    from tools.quality import DemoHeadAperture

    n = 60
    face = np.zeros((n, len(ARKIT_SPEECH_CHANNELS)), np.float32)
    jaw, close = ARKIT_SPEECH_CHANNELS.index("jawOpen"), ARKIT_SPEECH_CHANNELS.index("mouthClose")
    face[:, jaw] = 0.3
    face[20:30, close] = 0.3  # a sealed M on frames 20-29
    phones = [("AA", 0.0, 20 / 30), ("M", 20 / 30, 30 / 30), ("AA", 1.0, 2.0)]
    aperture = DemoHeadAperture(ARKIT_EXPRESSIVE_CHANNELS)
    base = aperture(np.pad(face, ((0, 0), (0, len(ARKIT_EXPRESSIVE_CHANNELS) - len(ARKIT_SPEECH_CHANNELS)))))
    for emotion in EXPRESSED:
        features = EmotionCurve.constant(emotion, 1.0, n).features()
        out, _ = apply_emotion(face, np.zeros((n, 3), np.float32), phones, features, 30.0, ARKIT_SPEECH_CHANNELS,
                               np.random.default_rng(0))
        gap = aperture(out)
        assert np.allclose(gap[21:29], base[21:29], atol=0.05), emotion  # the closure as speech made it
        index = {c: i for i, c in enumerate(ARKIT_EXPRESSIVE_CHANNELS)}
        for shape in set(emotion_shapes(emotion)) - {"jawOpen", "mouthPress_L", "mouthPress_R",
                                                      "mouthLowerDown_L", "mouthLowerDown_R"}:
            assert out[:, index[shape]].mean() > 0.1, (emotion, shape)
    assert offset_matrix()[-1].sum() == 0  # the "given" column adds nothing


def test_regenerating_a_range_with_an_emotion_curve_keeps_the_frames_outside_and_the_keys(make_model, make_clip):
    from engine.core.motion import Constraints

    _, model = _grown(make_model)
    for net in (model.face, model.head):
        for infusion in [net.inp_audio, *net.down_audio, *net.up_audio]:
            torch.nn.init.normal_(infusion.proj.weight, std=0.5)
    torch.nn.init.normal_(model.face.out.weight, std=0.3)
    clip = make_clip()
    fps, n = 24.0, 48
    source = run(GenerationJob(model, GenerationRequest(clip.samples, fps, n, SampleSettings(seed=2))))[0]
    c = Constraints.empty(n, len(model.layout.face))
    outside = np.ones(n, bool)
    outside[16:32] = False
    c.face_mask[outside] = True
    c.face_values[outside] = source.face[outside]
    c.head_mask[outside] = True
    c.head_values[outside] = source.head[outside]
    c.face_mask[24, 1] = True
    c.face_values[24, 1] = 0.61  # an animator's key inside the range
    curve = curve_from_keys([(0, "neutral", 1.0), (20, "disgusted", 1.0), (40, "afraid", 0.7)], n)
    take = run(GenerationJob(model, GenerationRequest(clip.samples, fps, n, SampleSettings(seed=9), constraints=c,
                                                      emotion=curve)))[0]
    assert np.array_equal(take.face[outside], source.face[outside])
    assert np.array_equal(take.head[outside], source.head[outside])
    assert take.face[24, 1] == np.float32(0.61)
    assert not np.array_equal(take.face[16:32], source.face[16:32])


def test_the_direct_emotion_path_starts_at_the_fitted_offsets_and_fades_with_the_noise(make_model):
    from engine.models.extend import fit_emotion_offsets

    rng = np.random.default_rng(0)
    names = rng.choice(EMOTIONS, 4000)
    features = emotion_features(names, rng.uniform(0, 1, 4000))
    true = np.zeros((EMOTION_DIM, 3), np.float32)
    true[EXPRESSED.index("happy"), 2] = 1.5
    values = features @ true + 0.2 + 0.01 * rng.standard_normal((4000, 3))
    offsets = fit_emotion_offsets(features, values, keep=np.array([True, False, True]))
    assert offsets[EXPRESSED.index("happy"), 2] == pytest.approx(1.5, abs=0.01)
    assert np.abs(offsets[:, :2]).max() < 0.01 and (offsets[-1] == 0).all()
    base = make_model()
    grown = with_emotion(base, face_offsets=offsets)
    x, audio = torch.zeros(1, 8, 3), torch.zeros(1, 8, base.encoder.out_dim)
    happy = torch.from_numpy(emotion_features(["happy"] * 8, np.ones(8)))[None]
    neutral = torch.from_numpy(emotion_features(["neutral"] * 8, np.ones(8)))[None]
    style = base.style_vector(None, 1)
    with torch.no_grad():
        shift = {t: (grown.face(x, torch.tensor([t]), audio, style, happy)
                     - grown.face(x, torch.tensor([t]), audio, style, neutral))[0, :, 2].mean().item() for t in (0, 999)}
    assert shift[999] == pytest.approx(1.5, rel=0.01)  # pure noise: x_t says nothing, the offset is all
    assert abs(shift[0]) < 0.01  # nearly clean: x_t already shows it


def test_the_lip_guard_takes_the_twins_lips_where_it_shuts_them_and_the_emotions_elsewhere():
    from engine.generation.lip_guard import GAP_OPEN, GAP_SHUT, LipGuard, needs_guard

    class Norm:  # channel units = normalised values, so the test reads ARKit weights directly
        mean, std = np.zeros(4), np.ones(4)

    guard = LipGuard.build(torch.zeros(3, EMOTION_DIM), ["jawOpen", "mouthClose", "browDown_L", "mouthPress_L"], Norm())
    neutral = torch.tensor([[[0.0, 0.0, 0.0, 0.3], [GAP_OPEN + 0.1, 0.0, 0.0, 0.3],
                             [(GAP_SHUT + GAP_OPEN) / 2, 0.0, 0.0, 0.3]]])
    emotional = torch.tensor([[[0.5, 0.5, 0.5, 0.1], [0.9, 0.1, 0.5, 0.1], [0.5, 0.5, 0.5, 0.1]]])
    out = guard(emotional, neutral)
    assert out[0, 0].tolist() == pytest.approx([0.0, 0.0, 0.5, 0.3])  # shut: the twin's jaw, its press at least
    assert out[0, 1].tolist() == pytest.approx([0.9, 0.1, 0.5, 0.1])  # open, and wider than the twin: the emotion's
    assert 0.0 < out[0, 2, 0] < 0.5  # in between: part way
    assert 0.1 < out[0, 2, 3] < 0.3
    pressing = emotional.clone()
    pressing[..., 3] = 0.6
    assert guard(pressing, neutral)[0, 0, 3] == pytest.approx(0.6)  # pressing harder than the twin is the emotion's
    assert guard.neutral[:, -1].eq(1).all() and guard.neutral[:, :-1].eq(0).all()  # neutral, given
    assert LipGuard.build(torch.zeros(3, EMOTION_DIM), ["browDown_L"], Norm()) is None
    assert not needs_guard(None) and not needs_guard(EmotionCurve.constant("neutral", 1.0, 5))
    assert not needs_guard(EmotionCurve.constant("angry", 0.0, 5))
    assert needs_guard(curve_from_keys([(0, "neutral", 1.0), (3, "happy", 0.5)], 5))


def test_a_long_shut_run_of_the_twin_is_a_pause_whose_inside_is_the_emotions():
    from engine.generation.lip_guard import PAUSE_FRAMES, PAUSE_MARGIN, pause_interior

    shut = torch.zeros(1, 70, dtype=torch.bool)
    shut[0, 5:10] = True  # a bilabial closure
    start, end = 20, 20 + PAUSE_FRAMES + 10  # a pause
    shut[0, start:end] = True
    shut[0, 60:] = True  # a pause running off the window's end
    inside = pause_interior(shut)[0]
    assert inside[:start + PAUSE_MARGIN].eq(0).all() and inside[end - PAUSE_MARGIN:60 + PAUSE_MARGIN].eq(0).all()
    assert inside[start + PAUSE_MARGIN] > 0 and inside[(start + end) // 2] == 1 and inside[-1] == 1
    rise = inside[start:(start + end) // 2]
    assert (rise[1:] >= rise[:-1]).all()  # the emotion's lips come in gradually
    short = torch.zeros(1, 30, dtype=torch.bool)
    short[0, 5:5 + PAUSE_FRAMES - 1] = True  # one frame short of a pause: a held closure
    assert not pause_interior(short).any()


def test_the_lip_guard_opens_a_vowel_at_least_as_the_twin_does_times_the_emotions_jaw_energy():
    from engine.generation.lip_guard import LipGuard

    class Norm:
        mean, std = np.zeros(2), np.ones(2)

    guard = LipGuard.build(torch.zeros(20, EMOTION_DIM), ["jawOpen", "mouthClose"], Norm())
    neutral = torch.zeros(1, 20, 2)
    neutral[0, :, 0] = 0.4  # an open vowel on every frame
    emotional = neutral * 1.2  # a jaw that opens a fifth wider ...
    emotional[0, 5, 0] = 0.2  # ... except on one frame, where it half closes
    out = guard(emotional, neutral)
    assert out[0, 5, 0] == pytest.approx(0.48, abs=1e-3)  # lifted to the twin's gap times 1.2
    assert torch.equal(out[0, :5], emotional[0, :5])  # wider elsewhere: untouched
    low = neutral * 0.8  # a quieter jaw (sadness) is held to its own energy, not the twin's
    assert torch.allclose(guard(low, neutral), low)


def test_the_tongue_shows_on_th_and_dh_only():
    from tools.corpus.tongue import DENTAL_PEAK, tongue_out

    phones = [("DH", 0.0, 0.1), ("AH0", 0.1, 0.3), ("TH", 0.5, 0.64), ("IY", 0.64, 0.8), ("M", 1.2, 1.3)]
    out = tongue_out(phones, 45, 30.0, 1.0)
    assert np.isclose(out[17:19].max(), DENTAL_PEAK["TH"])  # the middle of TH (0.57 s)
    assert np.isclose(out[1:3].max(), DENTAL_PEAK["DH"])  # DH's, less far forward
    assert out[30:].max() < 1e-3 and out[9] < out[2]  # nothing on M, falling off after DH
    assert np.allclose(tongue_out(phones, 45, 30.0, 1.3), 1.3 * out)  # the speaker's gain


def test_head_energy_holds_the_emotional_heads_spread_to_the_twins_times_the_emotions_gain():
    from engine.core.emotion import HEAD_ENERGY, emotion_features
    from engine.generation.head_energy import HeadEnergy

    n = 40
    names = ["sad"] * n
    energy = HeadEnergy.build(torch.from_numpy(emotion_features(names, np.ones(n))))
    assert energy.gain[:, 0].tolist() == pytest.approx([HEAD_ENERGY["sad"]] * n)
    assert energy.neutral[:, -1].eq(1).all() and energy.neutral[:, :-1].eq(0).all()
    t = torch.linspace(0, 6.0, n)
    neutral = torch.stack([torch.sin(t), 0.5 * torch.cos(t), 0.2 * torch.sin(2 * t)], -1).unsqueeze(0)
    emotional = 0.3 + 2.0 * neutral.roll(5, dims=1)  # its own posture and timing, twice the motion
    out = energy(emotional, neutral)
    assert torch.allclose(out.mean(dim=1), emotional.mean(dim=1), atol=1e-5)  # the posture is the emotion's
    assert torch.allclose(out.std(dim=1), HEAD_ENERGY["sad"] * neutral.std(dim=1), atol=1e-5)
    assert torch.allclose(torch.corrcoef(torch.stack([out[0, :, 0], emotional[0, :, 0]]))[0, 1], torch.tensor(1.0))
    still = torch.zeros(1, n, 3)  # a window with no motion to scale stays as it is
    assert torch.equal(energy(still, neutral), still)
    neutral_curve = HeadEnergy.build(torch.from_numpy(emotion_features(["happy"] * n, np.zeros(n))))
    assert neutral_curve.gain.eq(1).all()  # intensity 0: neutral's motion
