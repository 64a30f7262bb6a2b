"""The shipped models (the default, and the speech model it was grown from): they load,
generate, and keep their measured lip-sync quality.

A regression guard on 12 held-out utterances (held-out voice and sentences, copied from the
synthetic corpus into tests/data/heldout): the bilabial-closure and open-vowel shares must stay
at or above what each shipped model reached when it was trained (see its card and README).
"""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from engine.generation.settings import SampleSettings
from engine.models.checkpoint import load_model
from engine.research.datasets import load_split
from tools.quality import DemoHeadAperture, generate_faces, lip_sync_scores
from tools.train_default import BILABIAL_PHONE_WEIGHT, CLOSURE_RECIPE, EMA, PHONE_WEIGHT, SEED, stage_done, start_stage
from tools.train_emotion import SHIPPED_RUNS, matched, stage_settings

ROOT = Path(__file__).resolve().parents[2]
MODELS = {name: ROOT / "assets" / "models" / name for name in ("default", "speech")}
MODEL = MODELS["default"]
HELD_OUT = ROOT / "tests" / "data" / "heldout"
# Measured on these 12 clips with the card's sampler (tools/quality.py scoring), mean over three
# seed sets (seed = clip index + 0, 1000, 2000):
# - the speech model, at s = 1: closure 0.918 (sets 0.932, 0.932, 0.888), open vowels 0.972
#   (0.958, 0.958, 1.0); at s = 0.5: closure 0.883 (0.932, 0.918, 0.798), open 0.932 (0.958,
#   0.900, 0.938); the model shipped before it opened 0.871 at s = 0.5;
# - the default (grown from it for emotion), at s = 1: closure 0.895 (0.918, 0.899, 0.867), open
#   0.925 (0.921, 0.979, 0.875); at s = 0.5: closure 0.874 (0.885, 0.870, 0.867), open 0.874
#   (0.838, 0.938, 0.847). Below the speech model on these clips of the held-out voice (on all 150
#   held-out clips, three seed sets at s = 1: closure 0.895 against 0.902, open 0.940 against
#   0.948; docs/emotion.md).
# Single sets swing that much on so few clips, so a guard holds the mean, set a little lower so
# float differences between machines do not trip it, while a real loss of lip-sync does.
SEED_SETS = (0, 1000, 2000)
# model -> guidance s -> (minimum closure share, minimum open-vowel share)
GUARDS = {"default": {1.0: (0.88, 0.91), 0.5: (0.86, 0.86)},
          "speech": {1.0: (0.90, 0.95), 0.5: (0.86, 0.90)}}


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return load_model(MODEL)


@pytest.fixture(scope="module")
def models(model):
    return {"default": model, "speech": load_model(MODELS["speech"])}


@pytest.fixture(scope="module")
def clips():
    return load_split(HELD_OUT, "test")


@pytest.mark.parametrize("name", sorted(MODELS))
def test_shipped_model_cards_describe_what_ships(models, name):
    model, card = models[name], json.loads((MODELS[name] / "card.json").read_text())
    assert card["layout"]["kind"] == "arkit" and model.head is not None
    assert card["default_style"] in model.styles
    assert card["training"]["face"]["steps_done"] > 0 and card["training"]["head"]["steps_done"] > 0
    assert "held_out_synthetic" in card["metrics"]
    assert bool(model.emotion_dim) == (name == "default")
    size = sum(p.stat().st_size for p in MODELS[name].iterdir())
    assert size < 30e6


@pytest.mark.parametrize("name, guidance", [(n, g) for n in sorted(GUARDS) for g in sorted(GUARDS[n])])
def test_shipped_models_keep_their_lip_sync_on_held_out_speech(models, clips, name, guidance):
    assert len(clips) == 12
    model = models[name]
    steps = model.card["sampler"]["steps"]
    aperture, sets = DemoHeadAperture(model.layout.face), []
    for offset in SEED_SETS:
        faces, heads = generate_faces(model, clips, lambda i: SampleSettings(steps=steps, guidance=guidance, seed=i + offset))
        assert all(np.isfinite(f).all() and np.isfinite(h).all() for f, h in zip(faces, heads))
        sets.append(lip_sync_scores(aperture, clips, faces))
    closure, opened = (float(np.mean([s[key] for s in sets])) for key in ("bilabial_closure_share", "open_vowel_share"))
    min_closure, min_open = GUARDS[name][guidance]
    assert closure >= min_closure, sets
    assert opened >= min_open, sets
    # Heads move: the SGDiff model was trained, it does not sit at the mean pose.
    assert np.mean([h.std(axis=0).mean() for h in heads]) > 1e-3


def test_closure_recipe_measures_the_demo_heads_lip_gap(models):
    gap = json.loads(CLOSURE_RECIPE.read_text())["train"]["lip_gap"]
    speech = models["speech"].layout.face  # the channels the recipe was written for
    aperture = DemoHeadAperture(speech)
    assert np.allclose(gap["rest"], aperture.rest * 1000, atol=1e-3)
    deltas = np.array([gap["deltas"].get(c, [0.0, 0.0, 0.0]) for c in speech])
    assert np.allclose(deltas, aperture.deltas * 1000, atol=1e-3)
    # Of the channels the default grew, only the tongue moves the demo head's lips, and the emotion
    # runs' aperture loss (this recipe's) does not count it: a known gap (docs/emotion.md).
    grown = [c for c in models["default"].layout.face if c not in speech]
    moving = [c for c, d in zip(grown, DemoHeadAperture(grown).deltas) if np.abs(d).max() > 1e-6]
    assert moving == ["tongueOut"] and "tongueOut" not in gap["deltas"]


@pytest.mark.parametrize("name", sorted(MODELS))
def test_shipped_cards_record_every_stage_of_make_model(name):
    """`make model` finds every stage of each shipped model done, with the settings it trains with:
    the speech model's (tools.train_default), then for the default every emotion run
    (tools.train_emotion --recipe shipped)."""
    closure, run, folder = json.loads(CLOSURE_RECIPE.read_text())["train"], {"seed": SEED, "ema": EMA}, MODELS[name]
    assert stage_done(folder, "face", 4000, train_encoder=True, lr=0.001, phone_weight=PHONE_WEIGHT,
                      bilabial_phone_weight=BILABIAL_PHONE_WEIGHT, **run)
    assert stage_done(folder, "head", 1500, lr=0.001, **run)
    assert stage_done(folder, "face", 1500, train_encoder=False, window=30, **run)
    assert stage_done(folder, "face", closure["stop_at"], **closure, **run)
    for part, ran, settings in SHIPPED_RUNS:
        done = stage_done(folder, part, ran, **matched(stage_settings(part, settings, ROOT)), **run)
        assert done == (name == "default"), (name, part, ran, settings)


def test_a_new_stage_does_not_resume_the_finished_one(tmp_path):
    def card_with_latest_face_run(config):
        (tmp_path / "card.json").write_text(json.dumps({"training": {"face": {"config": config, "steps_done": 250}}}))
        (tmp_path / "state.pt").write_bytes(b"state")

    closure = json.loads(CLOSURE_RECIPE.read_text())["train"]
    card_with_latest_face_run({"window": 30, "train_encoder": False})  # the finished U-Net pass
    start_stage(tmp_path, "face", **closure)
    assert not (tmp_path / "state.pt").exists()
    card_with_latest_face_run(closure)  # an interrupted closure stage
    start_stage(tmp_path, "face", **closure)
    assert (tmp_path / "state.pt").exists()
