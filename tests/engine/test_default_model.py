"""The shipped default model: it loads, generates, and keeps its measured lip-sync quality.

A regression guard on 12 held-out utterances (held-out voice and sentences, copied from the
synthetic corpus into tests/data/heldout): the bilabial-closure and open-vowel shares must stay
at or above what the shipped model reached when it was trained (see its card and README).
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

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "assets" / "models" / "default"
HELD_OUT = ROOT / "tests" / "data" / "heldout"
# Measured on these 12 clips with the card's sampler (tools/quality.py scoring), mean over three
# seed sets (seed = clip index + 0, 1000, 2000), at s = 1: closure 0.918 (sets 0.932, 0.932, 0.888),
# open vowels 0.972 (0.958, 0.958, 1.0); at s = 0.5: closure 0.883 (0.932, 0.918, 0.798), open
# 0.932 (0.958, 0.900, 0.938). Single sets swing that much on so few clips, so the guard holds the
# mean, set a little lower so float differences between machines do not trip it, while a real
# loss of lip-sync does: the model shipped before this one opens 0.871 at s = 0.5.
SEED_SETS = (0, 1000, 2000)
# guidance s -> (minimum closure share, minimum open-vowel share)
GUARDS = {1.0: (0.90, 0.95), 0.5: (0.86, 0.90)}


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return load_model(MODEL)


@pytest.fixture(scope="module")
def clips():
    return load_split(HELD_OUT, "test")


def test_default_model_card_describes_what_ships(model):
    card = json.loads((MODEL / "card.json").read_text())
    assert card["layout"]["kind"] == "arkit" and model.head is not None
    assert card["default_style"] in model.styles
    assert card["training"]["face"]["steps_done"] > 0 and card["training"]["head"]["steps_done"] > 0
    assert "held_out_synthetic" in card["metrics"]
    size = sum(p.stat().st_size for p in MODEL.iterdir())
    assert size < 30e6


@pytest.mark.parametrize("guidance", sorted(GUARDS))
def test_default_model_keeps_its_lip_sync_on_held_out_speech(model, clips, guidance):
    assert len(clips) == 12
    steps = model.card["sampler"]["steps"]
    aperture, sets = DemoHeadAperture(model.layout.face), []
    for offset in SEED_SETS:
        faces, heads = generate_faces(model, clips, lambda i: SampleSettings(steps=steps, guidance=guidance, seed=i + offset))
        assert all(np.isfinite(f).all() and np.isfinite(h).all() for f, h in zip(faces, heads))
        sets.append(lip_sync_scores(aperture, clips, faces))
    closure, opened = (float(np.mean([s[key] for s in sets])) for key in ("bilabial_closure_share", "open_vowel_share"))
    min_closure, min_open = GUARDS[guidance]
    assert closure >= min_closure, sets
    assert opened >= min_open, sets
    # Heads move: the SGDiff model was trained, it does not sit at the mean pose.
    assert np.mean([h.std(axis=0).mean() for h in heads]) > 1e-3


def test_closure_recipe_measures_the_demo_heads_lip_gap(model):
    gap = json.loads(CLOSURE_RECIPE.read_text())["train"]["lip_gap"]
    aperture = DemoHeadAperture(model.layout.face)
    assert np.allclose(gap["rest"], aperture.rest * 1000, atol=1e-3)
    deltas = np.array([gap["deltas"].get(c, [0.0, 0.0, 0.0]) for c in model.layout.face])
    assert np.allclose(deltas, aperture.deltas * 1000, atol=1e-3)


def test_shipped_card_records_every_stage_of_make_model():
    """`make model` finds every stage of the shipped model done, with the settings it trains with."""
    closure, run = json.loads(CLOSURE_RECIPE.read_text())["train"], {"seed": SEED, "ema": EMA}
    assert stage_done(MODEL, "face", 4000, train_encoder=True, lr=0.001, phone_weight=PHONE_WEIGHT,
                      bilabial_phone_weight=BILABIAL_PHONE_WEIGHT, **run)
    assert stage_done(MODEL, "head", 1500, lr=0.001, **run)
    assert stage_done(MODEL, "face", 1500, train_encoder=False, window=30, **run)
    assert stage_done(MODEL, "face", closure["stop_at"], **closure, **run)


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
