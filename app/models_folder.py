"""The models an animator can choose: the shipped default and their own installed models.

- "default" and "speech": the models shipped with the extension in assets/models
  (engine.models.card.BUNDLED_MODEL_FOLDERS). An id once bundled ("emotion", now the default)
  names its successor (RETIRED_MODEL_IDS), so a scene saved with it still generates.
- Installed models: every folder with a card.json under the extension's user folder
  bpy.utils.extension_path_user(ADDON_PACKAGE, path="models") (it survives extension upgrades);
  the folder name is the model's id. A relative id never names anything outside that folder
  (engine.core.safe_paths.resolve_inside), whether it comes from an operator or a saved .blend;
  hidden names (a deleted model's trash folder among them) are not models.
- Any other folder with a card.json, named by its absolute path (scripts and the batch command).

Listing reads the card JSON only, so drawing the Model panel never imports torch. Loading goes
through the engine (imported lazily) and is cached per folder, keyed by the card and weights
modification times, so a retrained model in the same folder is picked up.
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import bpy

from ..engine.core.channels import ChannelLayout
from ..engine.core.errors import UserError
from ..engine.core.safe_paths import resolve_inside
from ..engine.models.card import BUNDLED_MODEL_FOLDERS, CARD_NAME, RETIRED_MODEL_IDS, WEIGHTS_NAME, read_card_json
from .extension import ADDON_PACKAGE
from .user_preferences import cpu_threads

DEFAULT_MODEL_ID = "default"
TRASH_PREFIX = ".trash-"  # a deleted model's folder until its files are gone (hidden: never listed)


@dataclass(frozen=True)
class InstalledModel:
    id: str  # "default", a folder name in the user models folder, or an absolute folder path
    folder: Path
    name: str  # shown in the UI
    layout: ChannelLayout
    description: str


def user_models_folder() -> Path:
    return Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="models", create=True))


def user_model_path(model_id: str) -> Path:
    """The real folder a relative model id names inside the user models folder; UserError when
    the id (through '..' or a link) leaves it, or names a hidden folder."""
    root = user_models_folder()
    folder = resolve_inside(root, model_id, "model")
    if folder.relative_to(os.path.realpath(root)).parts[0].startswith("."):
        raise UserError(f"The model '{model_id}' is not installed.")
    return folder


def is_user_model(model: InstalledModel) -> bool:
    """True for a model directly in the user models folder (the ones Rename and Delete act on)."""
    return model.folder.parent == Path(os.path.realpath(user_models_folder()))


def remove_trash(only: Path | None = None) -> bool:
    """Remove deleted models' trash folders (or just `only`); True when nothing of them is left."""
    root = user_models_folder()
    trash = [only] if only is not None else [entry for entry in root.iterdir() if entry.name.startswith(TRASH_PREFIX)]
    for folder in trash:
        shutil.rmtree(folder, ignore_errors=True)  # what cannot go now goes on a later listing
    return not any(os.path.lexists(folder) for folder in trash)


def _user_candidates() -> list[tuple[str, Path]]:
    """(id, real folder) of every visible entry of the user models folder that stays inside it."""
    found = []
    for entry in sorted(user_models_folder().iterdir()):
        if entry.name.startswith("."):
            continue
        try:
            found.append((entry.name, user_model_path(entry.name)))
        except UserError:  # a link out of the models folder is not a model
            continue
    return found


def _read_listing_card(folder: Path) -> dict | None:
    try:
        card = read_card_json(folder)
    except UserError:
        return None
    return card if isinstance(card, dict) and isinstance(card.get("layout"), dict) else None


def _describe(model_id: str, folder: Path, card: dict) -> InstalledModel | None:
    try:
        layout = ChannelLayout.from_json(card["layout"])
    except (KeyError, TypeError, ValueError):
        return None
    name = "Default" if model_id == DEFAULT_MODEL_ID else str(card.get("name") or folder.name)
    styles = card.get("styles") or []
    description = (f"{folder}: {len(layout.face)} {layout.kind} face channels"
                   + (", head motion" if card.get("head") else "")
                   + (f", {len(styles)} speaking styles" if len(styles) > 1 else "")
                   + (", emotions" if card.get("emotions") else ""))
    return InstalledModel(model_id, folder, name, layout, description)


def installed_models() -> list[InstalledModel]:
    """The default model (when shipped) and every installed user model, default first."""
    found = []
    remove_trash()
    # A user folder named like a bundled model, or like one once bundled, is shadowed by it
    # (find_model looks there first).
    shadowed = {*BUNDLED_MODEL_FOLDERS, *RETIRED_MODEL_IDS}
    candidates = list(BUNDLED_MODEL_FOLDERS.items()) + [c for c in _user_candidates() if c[0] not in shadowed]
    for model_id, folder in candidates:
        card = _read_listing_card(folder)
        described = card and _describe(model_id, folder, card)
        if described:
            found.append(described)
    return found


def find_model(model_id: str) -> InstalledModel:
    """The model named by `model_id` (an installed id or a folder path), or a UserError."""
    if not model_id:
        raise UserError("Choose a model in the Model panel.")
    model_id = RETIRED_MODEL_IDS.get(model_id, model_id)
    if model_id in BUNDLED_MODEL_FOLDERS:
        folder = BUNDLED_MODEL_FOLDERS[model_id]
        if not (folder / CARD_NAME).is_file():
            raise UserError(f"The {model_id} model is not installed ({folder} has no {CARD_NAME}); choose another model.")
    elif os.path.isabs(model_id):
        folder = Path(model_id)
    else:
        folder = user_model_path(model_id)
    card = _read_listing_card(folder)
    if card is None:
        raise UserError(f"The model '{model_id}' is not installed: {folder} has no readable {CARD_NAME}.")
    described = _describe(model_id, folder, card)
    if described is None:
        raise UserError(f"The model card in {folder} has no valid channel layout.")
    return described


_loaded: dict[Path, tuple[tuple, object]] = {}


def _change_key(folder: Path) -> tuple:
    return tuple((folder / name).stat().st_mtime_ns if (folder / name).exists() else None
                 for name in (CARD_NAME, WEIGHTS_NAME))


def load(model: InstalledModel):
    """The engine's TalkingHeadModel for `model`, loaded once and reused until its files change.
    Sets torch's CPU thread count from the preferences first (every job loads its model here)."""
    import torch  # only when a model is really needed: never at Blender start

    from ..engine.models.checkpoint import load_model

    if threads := cpu_threads():
        torch.set_num_threads(threads)
    folder = model.folder.resolve()
    key = _change_key(folder)
    cached = _loaded.get(folder)
    if cached is not None and cached[0] == key:
        return cached[1]
    loaded = load_model(folder)
    if loaded.layout != model.layout:
        raise UserError(f"The model in {folder} changed while it was being loaded; try again.")
    _loaded[folder] = (key, loaded)
    return loaded


def forget_loaded_models() -> None:
    """Drop cached models (unregister), so disabling the extension frees their memory."""
    _loaded.clear()
