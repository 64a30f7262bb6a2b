"""Model folders: `weights.safetensors` plus `card.json`. No pickle is ever involved.

The card records what a user and the loader need: format version, channel layout, frame rate,
normalisation statistics, audio front end, architecture hyper-parameters, styles, sampler
defaults, training data and steps, and measured metrics.
"""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import torch

from ..core.channels import ChannelLayout
from ..core.emotion import EMOTIONS
from ..core.errors import UserError
from ..core.safe_paths import resolve_inside
from ..core.timing import MODEL_FPS
from .card import FORMAT, FORMAT_VERSION, WEIGHTS_NAME, read_card, write_card
from .card_schema import CardError, check_card
from .encoders import WAV2VEC2_FILES, build_encoder
from .model import Normaliser, TalkingHeadModel, face_unet, head_unet

# The denoisers a card may describe (face + head); the default model's have 1.3 million.
MAX_NETWORK_PARAMETERS = 50_000_000
WAV2VEC2_SUBFOLDER = "wav2vec2"  # where save_model puts a wav2vec2 front end that lay elsewhere


def _sha256(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def save_model(model: TalkingHeadModel, folder: str | os.PathLike, extra_card: dict | None = None) -> Path:
    """Write the model atomically enough that a crash never leaves a half-written weights file."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {f"{name}.{key}": value.detach().contiguous().clone()
               for name, module in model.modules().items() for key, value in module.state_dict().items()}
    tmp = folder / (WEIGHTS_NAME + ".tmp")
    save_file(tensors, str(tmp), metadata={"format": FORMAT})
    os.replace(tmp, folder / WEIGHTS_NAME)
    card = dict(model.card)
    card.update(extra_card or {})
    card.update({
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "layout": model.layout.to_json(),
        "fps": MODEL_FPS,
        "encoder": _bundled_encoder(model.encoder, folder),
        "face": {"config": model.face.config, "norm": model.face_norm.to_json()},
        "head": None if model.head is None else {"config": model.head.config, "norm": model.head_norm.to_json()},
        "styles": list(model.styles),
        "default_style": model.default_style,
        "weights": WEIGHTS_NAME,
        "weights_sha256": _sha256(folder / WEIGHTS_NAME),
    })
    # The emotions, in the order of the conditioning columns, for a model that reads them.
    card.pop("emotions", None)
    if model.emotion_dim:
        card["emotions"] = list(EMOTIONS)
    write_card(folder, card)
    model.card = card
    return folder


def _bundled_encoder(encoder, folder: Path) -> dict:
    """The encoder's config as the card records it. A wav2vec2 folder is named relative to the model
    folder (the only place a card may send the loader); one that lies elsewhere is linked, or
    copied, into it first, and the encoder reads from there from now on."""
    config = encoder.config()
    if config["kind"] != "wav2vec2":
        return config
    real_folder = Path(os.path.realpath(folder))
    if not encoder.path.is_relative_to(real_folder):
        target = resolve_inside(real_folder, WAV2VEC2_SUBFOLDER, "wav2vec2 folder")
        target.mkdir(exist_ok=True)
        for name in WAV2VEC2_FILES:
            if (encoder.path / name).is_file():
                _link_or_copy(encoder.path / name, target / name)
        encoder.path = target
    return {**config, "path": encoder.path.relative_to(real_folder).as_posix()}


def _link_or_copy(source: Path, target: Path) -> None:
    target.unlink(missing_ok=True)
    try:
        os.link(source, target)  # base-960h is 360 MB: no second copy on the same disk
    except OSError:
        shutil.copyfile(source, target)


def _encoder_config(card: dict, folder: Path) -> dict:
    """The card's audio front end with a wav2vec2 folder resolved inside the model folder (a relative
    path is taken from it, '~' and links are followed), so a card cannot make transformers read elsewhere."""
    config = card["encoder"]
    if config.get("kind") != "wav2vec2":
        return config
    where = "wav2vec2 folder named by the model card (it must lie inside the model folder)"
    return {**config, "path": str(resolve_inside(folder, os.path.expanduser(config["path"]), where))}


def _load_tensors(path: Path, expected_sha: str | None) -> dict[str, torch.Tensor]:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not path.is_file():
        raise UserError(f"The model weights {path} are missing.")
    if expected_sha and _sha256(path) != expected_sha:
        raise UserError(f"The model weights {path} are damaged or incomplete (checksum mismatch).")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError):
        raise UserError(f"The model weights {path} are damaged and cannot be read.") from None


def load_model(folder: str | os.PathLike) -> TalkingHeadModel:
    """Load and check a model folder; every problem is a UserError with one sentence."""
    folder = Path(folder)
    card = read_card(folder)
    try:
        check_card(card)
    except CardError as error:
        raise UserError(f"The model card in {folder} is invalid: {error}.") from None
    styles = list(card["styles"])
    if not styles:
        raise UserError(f"The model card in {folder} names no speaking style.")
    _check_network_size(card, folder)
    try:
        layout, encoder, face, head = _networks(card, build_encoder(_encoder_config(card, folder)))
        face_norm = Normaliser.from_json(card["face"]["norm"])
        head_norm = Normaliser.from_json(card["head"]["norm"]) if head is not None else Normaliser.identity(3)
    except UserError:
        raise
    except (KeyError, TypeError, ValueError):
        raise UserError(f"The model card in {folder} is incomplete or inconsistent.") from None
    tensors = _load_tensors(weights_path(folder, card), card.get("weights_sha256"))
    default_style = card.get("default_style") or styles[0]
    if default_style not in styles:
        raise UserError(f"The model card in {folder} is incomplete or inconsistent.")
    model = TalkingHeadModel(layout, encoder, face, face_norm, head, head_norm, styles, default_style, card)
    for name, module in model.modules().items():
        prefix = name + "."
        state = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        expected = module.state_dict()
        if set(state) != set(expected) or any(state[k].shape != expected[k].shape for k in expected):
            raise UserError(f"The weights in {folder} do not match the architecture its card describes.")
        if not all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point()):
            raise UserError(f"The weights in {folder} contain non-finite values (NaN or Inf).")
        module.load_state_dict(state)
    if not (_fits(face_norm, len(layout.face)) and _fits(head_norm, 3)):
        raise UserError(f"The normalisation statistics in {folder} do not fit its channel layout.")
    return model.eval()


def _networks(card: dict, encoder):
    """The card's channel layout and untrained networks around `encoder`."""
    layout = ChannelLayout.from_json(card["layout"])
    ignored = ("in_dim", "out_dim", "audio_dim", "n_styles")  # the layout and the encoder fix them
    face = face_unet(len(layout.face), encoder.out_dim, len(card["styles"]),
                     **{k: v for k, v in card["face"]["config"].items() if k not in ignored})
    head = None
    if card.get("head"):
        head = head_unet(encoder.out_dim, **{k: v for k, v in card["head"]["config"].items() if k not in ignored})
    return layout, encoder, face, head


class _SizeProbe:
    """Stands in for the encoder when the denoisers are sized: the schema bounds a mel encoder
    (at most 34 million parameters), a wav2vec2 encoder's size is its folder's."""

    def __init__(self, out_dim: int):
        self.out_dim = out_dim


def _check_network_size(card: dict, folder: Path) -> None:
    """Build the denoisers on torch's meta device (no memory) and refuse a card whose parameters
    exceed MAX_NETWORK_PARAMETERS, before the real networks are allocated."""
    probe = _SizeProbe(card["encoder"].get("out_dim", 64))
    try:
        with torch.device("meta"):
            networks = [m for m in _networks(card, probe)[1:] if isinstance(m, torch.nn.Module)]
    except UserError:
        raise
    except (KeyError, TypeError, ValueError, RuntimeError):
        raise UserError(f"The model card in {folder} is incomplete or inconsistent.") from None
    count = sum(p.numel() for m in networks for p in m.parameters())
    if count > MAX_NETWORK_PARAMETERS:
        raise UserError(f"The model card in {folder} describes networks of {count / 1e6:.0f} million parameters, "
                        f"more than the {MAX_NETWORK_PARAMETERS / 1e6:.0f} million allowed.")


def weights_path(folder: Path, card: dict) -> Path:
    """The card's weights file, which must lie inside the model folder (the message never says
    whether a refused path exists)."""
    return resolve_inside(folder, card.get("weights", WEIGHTS_NAME), "model weights file named by the card")


def _fits(norm: Normaliser, size: int) -> bool:
    """Finite statistics of the layout's size with a positive spread (known values are divided by it)."""
    return (norm.mean.shape == (size,) and norm.std.shape == (size,) and bool(np.isfinite(norm.mean).all())
            and bool(np.isfinite(norm.std).all()) and bool((norm.std > 0).all()))
