"""Grow a trained model for fine-tuning: more face channels and a per-frame emotion input, with
every new weight zero, so the grown model samples exactly as the one it came from until it trains.

The new entries of a weight are the ones past the old shape on each axis: the new face channels
come after the old ones (the first layer's input columns, the output layer's rows) and the
emotion columns after the audio features (every infusion's projection), which is where
ConvUNet1d puts them.
"""
from __future__ import annotations

import numpy as np
import torch

from ..core.channels import ChannelLayout
from ..core.emotion import EMOTION_DIM
from .model import Normaliser, TalkingHeadModel, face_unet, head_unet


def _grown(old: torch.nn.Module, new: torch.nn.Module) -> None:
    """Copy `old`'s weights into the leading block of `new`'s; zero everything else."""
    old_state = old.state_dict()
    with torch.no_grad():
        for key, target in new.state_dict().items():
            target.zero_()
            if key not in old_state:  # a layer of its own (the direct emotion path)
                continue
            source = old_state[key]
            if source.dim() != target.dim() or any(s > t for s, t in zip(source.shape, target.shape)):
                raise ValueError(f"{key}: {tuple(source.shape)} does not fit in {tuple(target.shape)}")
            target[tuple(slice(0, s) for s in source.shape)] = source


def _start_offsets(net, offsets: np.ndarray | None) -> None:
    if offsets is None:
        return
    offsets = np.asarray(offsets, np.float32)
    if offsets.shape != (EMOTION_DIM, net.config["out_dim"]) or np.any(offsets[-1] != 0):
        raise ValueError("emotion offsets must be (EMOTION_DIM, out_dim) with a zero last row")
    with torch.no_grad():
        net.emotion_out.weight.copy_(torch.from_numpy(offsets.T)[:, :, None])


def fit_emotion_offsets(features: np.ndarray, values: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """(EMOTION_DIM, C) least-squares offsets of normalised `values` ((N, C)) on the emotion
    columns of `features` ((N, EMOTION_DIM)) with an intercept; the 'given' row 0, and columns
    where `keep` ((C,) bool) is False left at 0 (for the deeper layers to learn)."""
    design = np.concatenate([features[:, :-1], np.ones((features.shape[0], 1), np.float32)], axis=1)
    solution, *_ = np.linalg.lstsq(design.astype(np.float64), values.astype(np.float64), rcond=None)
    offsets = np.zeros((EMOTION_DIM, values.shape[1]), np.float32)
    offsets[:-1] = solution[:-1]
    if keep is not None:
        offsets[:, ~np.asarray(keep, bool)] = 0.0
    return offsets


def _network_config(net) -> dict:
    ignored = ("in_dim", "out_dim", "audio_dim", "n_styles", "emotion_dim")
    return {k: v for k, v in net.config.items() if k not in ignored}


def with_emotion(model: TalkingHeadModel, new_channels: tuple[str, ...] = (),
                 new_norm: Normaliser | None = None, face_offsets: np.ndarray | None = None,
                 head_offsets: np.ndarray | None = None) -> TalkingHeadModel:
    """A copy of `model` whose face also writes `new_channels` (normalised with `new_norm`,
    their mean and spread) and whose networks read EMOTION_DIM emotion values per frame (a model
    that reads them already keeps its emotion weights and only gains the channels).

    `face_offsets` ((EMOTION_DIM, face channels), normalised units) and `head_offsets`
    ((EMOTION_DIM, 3)) start the networks' direct emotion path (emotion_out) where a fit to the
    training targets puts it (fit_emotion_offsets); without them it starts at zero. Their last
    row, the 'given' column's, must be 0, so that neutral and an unspecified emotion sample
    exactly as `model`."""
    if model.emotion_dim and (face_offsets is not None or head_offsets is not None):
        raise ValueError("this model already reads an emotion: its direct path is trained, not started")
    clash = set(new_channels) & set(model.layout.face)
    if clash:
        raise ValueError(f"the model already writes {sorted(clash)}")
    n_new = len(new_channels)
    if n_new and (new_norm is None or new_norm.mean.shape != (n_new,)):
        raise ValueError("new channels need their normalisation statistics")
    layout = ChannelLayout(model.layout.kind, tuple(model.layout.face) + tuple(new_channels), model.layout.head)
    n_face = len(layout.face)
    face = face_unet(n_face, model.encoder.out_dim, len(model.styles), emotion_dim=EMOTION_DIM,
                     **_network_config(model.face))
    _grown(model.face, face)
    _start_offsets(face, face_offsets)
    head = None
    if model.head is not None:
        head = head_unet(model.encoder.out_dim, emotion_dim=EMOTION_DIM, **_network_config(model.head))
        _grown(model.head, head)
        _start_offsets(head, head_offsets)
    face_norm = model.face_norm
    if n_new:
        face_norm = Normaliser(np.concatenate([model.face_norm.mean, new_norm.mean]).astype(np.float32),
                               np.concatenate([model.face_norm.std, new_norm.std]).astype(np.float32))
    card = {k: v for k, v in model.card.items() if k not in ("metrics",)}
    return TalkingHeadModel(layout, model.encoder, face, face_norm, head, model.head_norm, list(model.styles),
                            model.default_style, card)
