"""Training recipes (configs/*.json or *.toml) and the training data of each dataset kind.

A recipe file:
  {"description": "...", "dataset": "vocaset" | "hdtf" | "corpus", "part": "face" | "head",
   "train": {TrainConfig fields},
   "model": {"encoder": {...}, "face": {U-Net overrides}, "head": {U-Net overrides}, "with_head": true},
   "data": {"max_clips": null, "smooth_sigma": 2.0, "pose_norm": "paper" | "fit",
            "space": "vertex" | "flame", "n_expression": 50},
   "small": {the same sections, merged over the full recipe by --small}}
The full recipe is the paper-scale run (a GPU or several); "small" is a CPU-sized version of
the same recipe, for trying it out and for tests.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..core.errors import UserError

DATASET_KINDS = ("vocaset", "hdtf", "corpus")
SECTIONS = ("train", "model", "data")
DATA_KEYS = ("max_clips", "smooth_sigma", "pose_norm", "space", "n_expression")
MODEL_KEYS = ("encoder", "face", "head", "with_head")


@dataclass
class Recipe:
    description: str = ""
    dataset: str | None = None
    part: str | None = None
    train: dict = field(default_factory=dict)
    model: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _read(path: Path) -> dict:
    if not path.is_file():
        raise UserError(f"The training config {path} does not exist.")
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            return tomllib.loads(path.read_text())
        return json.loads(path.read_text())
    except (UnicodeDecodeError, ValueError) as error:
        raise UserError(f"The training config {path} cannot be parsed ({str(error).splitlines()[0]}).") from None


def load_recipe(path: str | Path, small: bool = False) -> Recipe:
    """Read and check a recipe; `small` merges its "small" section over it."""
    from ..learning.training import TrainConfig

    path = Path(path)
    raw = _read(path)
    if not isinstance(raw, dict):
        raise UserError(f"The training config {path} is not a JSON/TOML object.")
    if small:
        if "small" not in raw:
            raise UserError(f"The training config {path} has no 'small' section.")
        raw = _merge(raw, raw["small"])
    allowed = {"train": {f.name for f in fields(TrainConfig)} - {"part"}, "model": set(MODEL_KEYS),
               "data": set(DATA_KEYS)}
    for key in raw:
        if key not in ("description", "dataset", "part", "small") + SECTIONS:
            raise UserError(f"The training config {path} has an unknown setting '{key}'.")
    for section in SECTIONS:
        unknown = set(raw.get(section, {})) - allowed[section]
        if unknown:
            raise UserError(f"The training config {path} has an unknown setting '{section}.{sorted(unknown)[0]}'.")
    if raw.get("part") not in (None, "face", "head"):
        raise UserError(f"The training config {path} names an unknown part {raw['part']!r} (face or head).")
    return Recipe(raw.get("description", ""), raw.get("dataset"), raw.get("part"),
                  dict(raw.get("train", {})), dict(raw.get("model", {})), dict(raw.get("data", {})))


def training_data(kind: str, folder: str | Path, part: str, data: dict | None = None,
                  styles: list[str] | None = None, flame=None):
    """(training Clips, validation Clips, style names, face ChannelLayout or None) of a dataset.

    `data` is a recipe's data section (max_clips, smooth_sigma, space, n_expression). The layout
    is None when the data has no face channels (HDTF poses for the head model). `styles`
    continues a model: its style list is kept (clips of other styles are left out). VOCASET in
    FLAME space (space "flame") is fitted with `flame`, the user's FLAME model.
    """
    data = data or {}
    max_clips = data.get("max_clips")
    if kind == "vocaset":
        from . import vocaset

        if part == "head":
            raise UserError("VOCASET has no head motion: train the head model on HDTF.")
        if data.get("space", "vertex") == "flame":
            from ..flame.layout import flame_layout

            if flame is None:
                raise UserError("This recipe fits VOCASET into FLAME space: pass --flame FILE (your FLAME model).")
            layout = flame_layout(int(data.get("n_expression", 50)))
            train, val, styles = vocaset.training_clips(folder, max_clips, styles, flame, layout)
            return train, val, styles, layout
        train, val, styles = vocaset.training_clips(folder, max_clips, styles)
        return train, val, styles, vocaset.VERTEX_LAYOUT
    if kind == "hdtf":
        from . import hdtf

        sigma = data.get("smooth_sigma")
        return hdtf.training_clips(folder, part, max_clips, hdtf.SMOOTH_SIGMA if sigma is None else sigma, styles)
    if kind == "corpus":
        from ..core.channels import ARKIT_LAYOUT, ChannelLayout
        from .datasets import corpus_files, load_corpus

        manifest, _ = corpus_files(folder)
        train, val, styles = load_corpus(folder, max_clips, styles=styles)
        channels = manifest.get("face_channels")
        return train, val, styles, ChannelLayout("arkit", tuple(channels)) if channels else ARKIT_LAYOUT
    raise UserError(f"Unknown dataset kind {kind!r} (known: {', '.join(DATASET_KINDS)}).")
