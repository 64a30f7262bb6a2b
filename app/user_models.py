"""The animator's own models in the extension's user folder: a folder for a new one, and Rename and
Delete (never the shipped default model). Learn Style writes new models here."""
from __future__ import annotations

import json
import os
import re
import uuid
from pathlib import Path

import bpy

from ..engine.core.errors import UserError
from ..engine.core.safe_paths import check_folder_name, check_no_control_characters
from ..engine.models.card import CARD_NAME, read_card_json
from . import models_folder
from .scene import settings_of


def _folder_id(name: str) -> str:
    """A folder name for a model name: letters, digits, '-', '_' and spaces kept, the rest '_'."""
    cleaned = re.sub(r"[^\w\- ]", "_", name).strip(" .")
    return cleaned or "style"


def new_model_folder(name: str) -> Path:
    """A folder in the user models folder that does not exist yet, named after `name`."""
    root = models_folder.user_models_folder()
    base = _folder_id(name)
    candidate, n = root / base, 2
    # A bundled id, or one once bundled, would shadow the new model in the list (models_folder).
    shadowed = {*models_folder.BUNDLED_MODEL_FOLDERS, *models_folder.RETIRED_MODEL_IDS}
    while candidate.exists() or candidate.name in shadowed:
        candidate, n = root / f"{base} {n}", n + 1
    return candidate


def new_model_id(name: str) -> str:
    """The folder name a model named `name` gets, refused when it could not be a folder's name."""
    check_no_control_characters(name, "model name")
    return check_folder_name(_folder_id(name), "model name")


def user_model_folder(model_id: str) -> Path:
    """The folder of an installed user model that Rename and Delete may act on: a plain folder
    (not a link) directly in the user models folder; the default model and other folders are refused."""
    if (not model_id or model_id in models_folder.BUNDLED_MODEL_FOLDERS or model_id in models_folder.RETIRED_MODEL_IDS
            or os.path.isabs(model_id)):
        raise UserError("Only models in the extension's user folder can be renamed or deleted, "
                        "not the default model or another bundled one.")
    check_folder_name(model_id, "model id")  # no '../', no sub-folders: one entry of the models folder
    if (models_folder.user_models_folder() / model_id).is_symlink():
        raise UserError(f"The model '{model_id}' is a link to another folder, so it is not renamed or deleted here; "
                        "remove the link in your file manager.")
    folder = models_folder.user_model_path(model_id)
    if not os.path.lexists(folder / CARD_NAME):  # a damaged card may still be deleted
        raise UserError(f"There is no installed model '{model_id}'.")
    return folder


def _retarget_scenes(old_id: str, new_id: str) -> None:
    for scene in bpy.data.scenes:
        if settings_of(scene).model_id == old_id:
            settings_of(scene).model_id = new_id


def _renamed_card(folder: Path, new_name: str) -> str:
    """The model card of `folder` with its name set to `new_name`, as JSON text."""
    card = read_card_json(folder)
    if not isinstance(card, dict):
        raise UserError(f"The model card in {folder} is not a JSON object, so the model cannot be renamed.")
    return json.dumps(card | {"name": new_name}, indent=2)


def _failure(error: OSError) -> str:
    return error.strerror or type(error).__name__


def rename_user_model(model_id: str, new_name: str) -> str:
    """Rename an installed model (its folder and its card's name); returns the new model id.
    The new card is written beside the old one first, so a failure leaves the model as it was."""
    name = new_name.strip()
    if not name:
        raise UserError("A model needs a name that is not empty.")
    folder = user_model_folder(model_id)
    target = folder.parent / new_model_id(name)
    if target != folder and os.path.lexists(target):
        raise UserError(f"There is already a model named '{target.name}'.")
    text = _renamed_card(folder, name)
    pending = folder / f".{CARD_NAME}.new"
    try:
        pending.unlink(missing_ok=True)  # a stale one, or a planted link, is never written through
        with open(pending, "x") as handle:
            handle.write(text)
        if target != folder:
            folder.rename(target)
    except OSError as error:
        pending.unlink(missing_ok=True)
        raise UserError(f"The model '{model_id}' could not be renamed ({_failure(error)}); it is unchanged.") from None
    try:
        os.replace(target / pending.name, target / CARD_NAME)
    except OSError as error:
        raise UserError(f"The model '{model_id}' is now '{target.name}' but its card keeps the old name "
                        f"({_failure(error)}).") from None
    finally:  # the folder has its new name either way
        models_folder.forget_loaded_models()
        _retarget_scenes(model_id, target.name)
    return target.name


def delete_user_model(model_id: str) -> bool:
    """Delete an installed model; True when every file went. The folder first becomes a hidden
    trash folder in one rename, so the model is either still whole or gone from every list (and
    from every scene); trash that cannot be removed now is removed on a later listing."""
    folder = user_model_folder(model_id)
    trash = folder.parent / f"{models_folder.TRASH_PREFIX}{uuid.uuid4().hex}"
    try:
        folder.rename(trash)
    except OSError as error:
        raise UserError(f"The model '{model_id}' could not be deleted ({_failure(error)}); it is unchanged.") from None
    models_folder.forget_loaded_models()
    _retarget_scenes(model_id, models_folder.DEFAULT_MODEL_ID)
    return models_folder.remove_trash(trash)
