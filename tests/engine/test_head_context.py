"""The head network's capped context on the shipped default model.

Regenerate Range shows the head network HEAD_CONTEXT_FRAMES known frames on each side instead of
its whole receptive field, which keeps the work independent of the clip length. This guards the
measured price: inside the range the head moves by less than HEAD_CONTEXT_TOLERANCE_RAD from
what the whole receptive field gives with the same noise.
"""
from pathlib import Path

import numpy as np
import pytest
import torch

from engine.generation.pipeline import HEAD_CONTEXT_FRAMES, GenerationJob, GenerationRequest, run
from engine.models.checkpoint import load_model
from engine.research.datasets import load_split
from tools.bench.regeneration import head_context_error
from tools.bench.settings import default_settings

ROOT = Path(__file__).resolve().parents[2]
HEAD_CONTEXT_TOLERANCE_RAD = 1e-3  # the price engine/generation/pipeline.py measured for its cap


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return load_model(ROOT / "assets" / "models" / "default")


def test_capped_head_context_changes_a_regenerated_range_by_less_than_the_tolerance(model):
    assert model.receptive_fields()[1] > HEAD_CONTEXT_FRAMES  # the cap is in effect
    audio = np.concatenate([u.samples for u in load_split(ROOT / "tests" / "data" / "heldout", "test")])
    n = int(audio.size / 16000 * 30)
    source = run(GenerationJob(model, GenerationRequest(audio, 30.0, n, default_settings(model, seed=3))))[0]
    err = head_context_error(model, audio, source, [(300, 360), (517, 577)], seeds=(0, 1))
    assert err["head_max_rad"] < HEAD_CONTEXT_TOLERANCE_RAD, err
    assert err["face_max"] < 1e-4, err  # the face window does not change; only float noise of the encoder
