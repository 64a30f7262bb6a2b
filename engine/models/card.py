"""A model folder's card (card.json): the file names, reading it (as JSON for a listing, checked
for format and version for loading) and writing it atomically. Torch-free: the Model list reads
cards at Blender's start-up."""
from __future__ import annotations

import json
import os
from pathlib import Path

from ..core.errors import UserError
from ..core.safe_paths import regular_file, resolve_inside

CARD_NAME = "card.json"
WEIGHTS_NAME = "weights.safetensors"
FORMAT = "3diface-model"
FORMAT_VERSION = 1
MAX_CARD_BYTES = 64 << 20  # the default card is 55 KiB; a vertex layout's names and statistics about 1 MiB
DEFAULT_MODEL_FOLDER = Path(__file__).resolve().parents[2] / "assets" / "models" / "default"
# The models shipped with the extension, by id: the default (speech and emotion) and the speech
# model it was grown from (24 speech channels, no emotion; its lips are a little surer on an
# unheard voice from the audio alone: docs/emotion.md).
BUNDLED_MODEL_FOLDERS = {"default": DEFAULT_MODEL_FOLDER, "speech": DEFAULT_MODEL_FOLDER.parent / "speech"}
# Ids of models once shipped, and the bundled model that replaces each: a scene saved with one
# generates with its successor. The emotion model became the default (docs/emotion.md).
RETIRED_MODEL_IDS = {"emotion": "default"}


def read_card_json(folder: str | os.PathLike) -> object:
    """The parsed card.json of `folder`; UserError unless it is a plain JSON file inside the folder
    (not a FIFO that would block, not a link to a file elsewhere, not huge)."""
    path = regular_file(resolve_inside(Path(folder), CARD_NAME, "model card"), "model card", MAX_CARD_BYTES)
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise UserError(f"The model card {path} is damaged and cannot be read.") from None


def read_card(folder: str | os.PathLike) -> dict:
    """The card of a model folder, checked for format and version."""
    folder = Path(folder)
    card_path = folder / CARD_NAME
    if not folder.is_dir():
        raise UserError(f"The model folder {folder} does not exist.")
    if not os.path.lexists(card_path):
        raise UserError(f"The model folder {folder} has no {CARD_NAME}.")
    regular_file(card_path, "model card", MAX_CARD_BYTES)  # a FIFO would block, /dev/zero never end
    try:
        card = json.loads(card_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise UserError(f"The model card {card_path} is damaged and cannot be read.") from None
    if not isinstance(card, dict) or card.get("format") != FORMAT:
        raise UserError(f"{card_path} is not a 3DiFACE model card.")
    version = card.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise UserError(f"The model in {folder} was made by a newer version of 3DiFACE (format {version}); "
                        "please update the extension.")
    return card


def write_card(folder: Path, card: dict) -> None:
    """card.json written whole or not at all (a temporary file, then one rename)."""
    temporary = folder / (CARD_NAME + ".tmp")
    temporary.write_text(json.dumps(card, indent=2))
    os.replace(temporary, folder / CARD_NAME)
