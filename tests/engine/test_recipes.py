"""Training recipes: every shipped config is valid, --small merges over it, mistakes are one sentence."""
import json
from pathlib import Path

import pytest

from engine.core.errors import UserError
from engine.learning.training import TrainConfig
from engine.research.recipes import load_recipe

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "configs").glob("*.json"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_shipped_recipes_are_valid_at_both_scales(path):
    full, small = load_recipe(path), load_recipe(path, small=True)
    assert full.dataset in ("vocaset", "hdtf") and full.part in ("face", "head")
    full_cfg, small_cfg = TrainConfig(**full.train), TrainConfig(**small.train)
    assert full_cfg.steps >= 100_000 and full_cfg.batch == 64 and full_cfg.lr == pytest.approx(1e-4)
    assert small_cfg.steps <= 20 and small_cfg.batch <= 8 and small.data["max_clips"] <= 8
    if full.part == "face":
        assert full.model["encoder"]["kind"] == "wav2vec2" and small.model["encoder"]["kind"] == "mel"
        assert small.model["face"]["ch"] < full.model["face"]["ch"] and small.model["face"]["mults"] == [1, 2]


def test_mistakes_in_a_recipe(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"train": {"stepz": 3}}))
    with pytest.raises(UserError, match=r"unknown setting 'train\.stepz'"):
        load_recipe(bad)
    bad.write_text("{not json")
    with pytest.raises(UserError, match="cannot be parsed"):
        load_recipe(bad)
    bad.write_text(json.dumps({"part": "face"}))
    with pytest.raises(UserError, match="no 'small' section"):
        load_recipe(bad, small=True)
    toml = tmp_path / "r.toml"
    toml.write_text('dataset = "corpus"\n[train]\nsteps = 7\n[small.train]\nsteps = 2\n')
    assert load_recipe(toml).train["steps"] == 7 and load_recipe(toml, small=True).train["steps"] == 2
