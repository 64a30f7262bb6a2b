"""Small models and clips shared by the engine tests."""
import numpy as np
import pytest

from engine.core.channels import ChannelLayout
from engine.learning.training import Clip
from engine.models.model import TalkingHeadModel

LAYOUT = ChannelLayout("arkit", ("jawOpen", "mouthClose", "mouthSmile_L"))
TINY_FACE = {"ch": 16, "mults": [1, 2], "res_blocks": 1}
TINY_HEAD = {"ch": 8, "mults": [1, 2, 2], "res_blocks": 1}


def tiny_model(styles=("a", "b"), with_head=True) -> TalkingHeadModel:
    return TalkingHeadModel.create(LAYOUT, list(styles), face_config=TINY_FACE, head_config=TINY_HEAD,
                                   with_head=with_head).eval()


def synthetic_clip(seconds=2.0, seed=0, style=0) -> Clip:
    """Audio bursts whose loudness drives jawOpen: a learnable audio -> motion relation."""
    rng = np.random.default_rng(seed)
    n = int(seconds * 30)
    env = (np.sin(np.arange(n) / 30.0 * 2 * np.pi * 2.0 + rng.uniform(0, 6)) > 0).astype(np.float32)
    samples = np.repeat(env, 16000 // 30 + 1)[: int(seconds * 16000)]
    samples = (samples * np.sin(np.arange(samples.size) * 2 * np.pi * 220 / 16000) * 0.5).astype(np.float32)
    face = np.stack([env * 0.8, 1 - env, np.full(n, 0.2)], 1).astype(np.float32)
    t = np.arange(n) / 30.0
    head = np.stack([0.05 * np.sin(t), 0.03 * np.cos(0.7 * t), 0.01 * np.sin(1.3 * t)], 1).astype(np.float32)
    return Clip(samples, face, head, style)


@pytest.fixture
def make_model():
    return tiny_model


@pytest.fixture
def make_clip():
    return synthetic_clip
