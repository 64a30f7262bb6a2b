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

from engine.checkpoint import load_model
from engine.datasets import load_split
from engine.sampling import SampleSettings
from tools.quality import DemoHeadAperture, generate_faces, lip_sync_scores

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "assets" / "models" / "default"
HELD_OUT = ROOT / "tests" / "data" / "heldout"
# Measured on these 12 clips with the card's sampler at the default s = 1 (tools/quality.py
# scoring): closure 0.863, open vowels 0.921; set a little lower so float differences between
# machines do not trip the guard, while a real loss of lip-sync does.
MIN_CLOSURE_SHARE = 0.83
MIN_OPEN_VOWEL_SHARE = 0.89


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


def test_default_model_keeps_its_lip_sync_on_held_out_speech(model, clips):
    assert len(clips) == 12
    steps = model.card["sampler"]["steps"]
    faces, heads = generate_faces(model, clips, lambda i: SampleSettings(steps=steps, guidance=1.0, seed=i))
    assert all(np.isfinite(f).all() and np.isfinite(h).all() for f, h in zip(faces, heads))
    scores = lip_sync_scores(DemoHeadAperture(model.layout.face), clips, faces)
    assert scores["bilabial_closure_share"] >= MIN_CLOSURE_SHARE, scores
    assert scores["open_vowel_share"] >= MIN_OPEN_VOWEL_SHARE, scores
    # Heads move: the SGDiff model was trained, it does not sit at the mean pose.
    assert np.mean([h.std(axis=0).mean() for h in heads]) > 1e-3
