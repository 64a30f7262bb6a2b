"""The shipped default model's emotions (assets/models/default): it loads, reads every emotion,
and a lip-sync guard per emotion on 6 held-out utterances (tests/data/heldout: held-out voice
and sentences).

Measured on these 6 clips (intensity 1, seed = clip index, the card's sampler), closure / open:
every emotion 0.881 / 0.842, sad and afraid open 0.875 (session 11's emotion model: neutral,
happy, angry and disgusted 0.798 / 0.842, sad 0.762, surprised 0.881, afraid 0.714; session
10's model and guard: neutral 0.714 / 0.842; the first model, before the tongue and the
shape-weighted runs: neutral 0.917 / 0.958; before the lip guard of engine.generation.lip_guard
anger closed 0.405). The guard sits below those (one of the few bilabials more or less moves a
share by about 0.1 here), so it catches a model or sampler that loses its lips under an emotion,
not the run-to-run spread. The issue's bound (within 0.03 of neutral) is measured on the
held-out split: docs/emotion.md.
"""
from pathlib import Path

import numpy as np
import pytest
import torch

from engine.core.emotion import EMOTIONS, HEAD_ENERGY, emotion_shapes
from engine.generation.lip_guard import GAP_OPEN, GAP_SHUT, LIP_PARTING_SHAPES, pause_interior
from engine.models.checkpoint import load_model
from engine.research.datasets import load_split
from tools.emotion_quality import emotion_takes, scores_on

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "assets" / "models" / "default"
# the least closure and open-vowel shares on the 6 clips, for every emotion
MIN_CLOSURE, MIN_OPEN = 0.6, 0.75


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return load_model(MODEL)


@pytest.fixture(scope="module")
def clips():
    return load_split(ROOT / "tests" / "data" / "heldout", "test")[:6]


@pytest.fixture(scope="module")
def takes(model, clips):
    steps = model.card["sampler"]["steps"]
    return {e: emotion_takes(model, clips, e, 1.0, steps) for e in EMOTIONS}


def test_the_emotion_model_reads_every_emotion(model):
    assert model.emotion_dim == 7 and model.card["emotions"] == list(EMOTIONS)
    assert len(model.layout.face) == 37 and model.layout.face[-1] == "tongueOut" and model.head is not None


@pytest.mark.parametrize("emotion", EMOTIONS)
def test_lip_sync_holds_under_each_emotion(model, clips, takes, emotion):
    faces, heads = takes[emotion]
    assert all(np.isfinite(f).all() and np.isfinite(h).all() for f, h in zip(faces, heads))
    scores = scores_on(model.layout.face, clips, faces)
    assert scores["bilabial_closure_share"] >= MIN_CLOSURE, scores
    assert scores["open_vowel_share"] >= MIN_OPEN, scores


@pytest.mark.parametrize("emotion", ["angry", "surprised"])
def test_an_emotion_raises_the_shapes_of_its_action_units(model, takes, emotion):
    index = {c: i for i, c in enumerate(model.layout.face)}
    delta = np.concatenate(takes[emotion][0]).mean(0) - np.concatenate(takes["neutral"][0]).mean(0)
    brows_and_lids = [s for s in emotion_shapes(emotion) if s.startswith(("brow", "eye"))]
    assert brows_and_lids and all(delta[index[s]] > 0.1 for s in brows_and_lids), delta


@pytest.mark.parametrize("emotion", ["angry", "surprised"])
def test_where_the_neutral_take_shuts_the_lips_the_emotion_keeps_them_shut(model, clips, takes, emotion):
    # Same seed: the neutral take is the emotional take's twin (engine.generation.lip_guard).
    index = {c: i for i, c in enumerate(model.layout.face)}
    lips = [index[s] for s in LIP_PARTING_SHAPES]
    others = [i for c, i in index.items() if c not in LIP_PARTING_SHAPES]
    shut, opened, paused = [], [], []
    for face in takes["neutral"][0]:
        gap = torch.from_numpy(face[:, index["jawOpen"]] - face[:, index["mouthClose"]])
        shut.append(gap < GAP_SHUT)
        opened.append(gap > GAP_OPEN)
        paused.append(pause_interior((gap < GAP_SHUT).unsqueeze(0))[0] > 0)
    shut, opened, paused = (torch.cat(v).numpy() for v in (shut, opened, paused))
    closing = shut & ~paused  # shut in speech, not inside a pause
    neutral, emotional = (np.concatenate(takes[e][0]) for e in ("neutral", emotion))
    assert closing.sum() > 30 and opened.sum() > 50 and paused.sum() > 20
    np.testing.assert_allclose(emotional[closing][:, lips], neutral[closing][:, lips], atol=1e-5)
    # Elsewhere the emotion is its own: the jaw's energy on open syllables, and the other shapes everywhere.
    assert np.abs(emotional[opened][:, lips] - neutral[opened][:, lips]).max() > 0.05
    assert np.abs(emotional[closing][:, others] - neutral[closing][:, others]).max() > 0.1


@pytest.mark.parametrize("emotion", ["sad", "angry"])
def test_the_head_moves_by_the_emotions_energy(takes, emotion):
    def motion(heads):
        return np.mean([h.std(axis=0).mean() for h in heads])

    ratio = motion(takes[emotion][1]) / motion(takes["neutral"][1])
    assert ratio == pytest.approx(HEAD_ENERGY[emotion], abs=0.1)


def test_style_from_reference_keeps_the_emotion_on_top_of_the_references_style(model, clips, takes):
    from engine.core.emotion import EmotionCurve
    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.reference_style import reference_style
    from engine.generation.settings import SampleSettings

    index = {c: i for i, c in enumerate(model.layout.face)}
    reference = np.concatenate(takes["neutral"][0][1:3])[:, :len(index)].copy()
    reference[:, index["browDown_L"]] += 0.2  # a speaker who frowns a little anyway
    style = reference_style(reference, 30.0, model.layout.face, head=np.concatenate(takes["neutral"][1][1:3]))
    u = clips[0]
    n = u.face.shape[0]

    def take(emotion):
        request = GenerationRequest(u.samples, 30.0, n, SampleSettings(steps=model.card["sampler"]["steps"], seed=0),
                                    emotion=EmotionCurve.constant(emotion, 1.0, n), reference=style)
        return run(GenerationJob(model, request))[0]

    neutral, angry = take("neutral"), take("angry")
    brows = [index["browDown_L"], index["browDown_R"]]
    assert (angry.face[:, brows].mean() - neutral.face[:, brows].mean()) > 0.3  # anger's brow lowerer on top
    ratio = angry.head.std(axis=0).mean() / neutral.head.std(axis=0).mean()
    assert ratio == pytest.approx(HEAD_ENERGY["angry"], abs=0.15)


def test_the_tongue_shows_on_th_and_dh(model, clips, takes):
    from tools.corpus.emotion_layers import phone_mask
    from engine.speech.phonemes import BILABIALS

    k = model.layout.face.index("tongueOut")
    on, off, shut = [], [], []
    for u, face in zip(clips, takes["neutral"][0]):
        n = face.shape[0]
        dental = phone_mask(u.phones, {"TH", "DH"}, n, 30.0, 0.01) > 0.5
        closure = phone_mask(u.phones, BILABIALS, n, 30.0, 0.01) > 0.5
        on.append(face[dental, k])
        off.append(face[~dental, k])
        shut.append(face[closure, k])
    on, off, shut = (np.concatenate(v) for v in (on, off, shut))
    assert on.size >= 4 and on.mean() > 0.08 and on.mean() > 4 * off.mean(), (on.mean(), off.mean())
    assert shut.mean() < 0.03  # never between closed lips
