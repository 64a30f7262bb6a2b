"""Crafted and hostile files through the installed extension, as a user would meet them (issue 22).

Add FLAME Head with a crafted .pkl or .npz (sparse matrices pointing out of range, terabyte
headers, zip bombs, 0 faces, a FIFO or a link to /dev/zero), Generate with a damaged model card
(absurd sizes, a weights entry that is a number, null, absolute or outside the model folder),
and audio that is a FIFO, a link loop, a link to /dev/zero, absurd samples or longer than the
Maximum Audio Length preference. Every case must end in one ERROR sentence with the expected
words, leave bpy.data as it was (robustness_support.fingerprint) and leave every file of the
test's folders and the user's models folder as it was (fs_fingerprint.tree_state). All cases run
in one Blender process, so the suite stays fast.
"""
import io
import os
import pickle
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import soundfile

from model_tampering import edit_card
from robustness_support import blender
from snippets import DEMO_CLIP, save_tiny_model, speech_like
from synthetic_flame import synthetic_flame

pytestmark = pytest.mark.blender

TESTS_FOLDER = str(Path(__file__).resolve().parents[1])


def assert_one_sentence(label: str, message: str) -> None:
    assert message and "\n" not in message and "Traceback" not in message, (label, message)
    assert message.endswith("."), (label, message)
    assert not re.search(r"[.!?] +[A-Z]", message), (label, message)


# --- Crafted FLAME files ------------------------------------------------------------------------

def _dense(arrays):
    return {k: (v.toarray() if hasattr(v, "toarray") else v) for k, v in arrays.items()}


def _npz_declaring(path, arrays, name, shape):
    """An .npz whose member `name` has an .npy header declaring `shape` but holds 64 bytes."""
    np.savez(path, **{k: v for k, v in _dense(arrays).items() if k != name})
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": shape})
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr(f"{name}.npy", header.getvalue() + b"\0" * 64)


def _pickle(path, content):
    path.write_bytes(pickle.dumps(content, protocol=2))


def write_flame_files(folder: Path) -> dict[str, str]:
    arrays = synthetic_flame(small=True)
    out_of_range = arrays["J_regressor"].copy()
    out_of_range.indices[2] = 10**9  # scipy's toarray() would write far outside the matrix
    no_data = arrays["J_regressor"].copy()
    del no_data.__dict__["data"]
    paths = {name: folder / f"{name}.{'npz' if 'npz' in name else 'pkl'}" for name in FLAME_CASES}
    _pickle(paths["sparse_out_of_range"], {**arrays, "J_regressor": out_of_range})
    _pickle(paths["sparse_without_data"], {**arrays, "J_regressor": no_data})
    _pickle(paths["zero_faces"], {**arrays, "f": np.zeros((0, 3), np.uint32)})
    _npz_declaring(paths["npz_terabyte_header"], arrays, "shapedirs", (10**9, 3, 400))
    np.savez_compressed(paths["npz_bomb"], **_dense(arrays), padding=np.zeros(4 << 20))  # 32 MiB of zeros
    os.mkfifo(paths["fifo"])
    paths["link_to_dev_zero"].symlink_to("/dev/zero")
    return {name: str(path) for name, path in paths.items()}


FLAME_CASES = {
    "sparse_out_of_range": "J_regressor is a damaged sparse matrix (its indices point outside its shape",
    "sparse_without_data": "J_regressor is a damaged sparse matrix (it has no data)",
    "zero_faces": "f has 0 faces, not between 1 and 200000",
    "npz_terabyte_header": "its entry shapedirs declares the shape (1000000000, 3, 400)",
    "npz_bomb": "its entry padding unpacks to 32 MiB, more than the 4 MiB allowed",
    "fifo": "is a named pipe (FIFO), not a regular file",
    "link_to_dev_zero": "is a device, not a regular file",
}


# --- Damaged model cards ------------------------------------------------------------------------

def write_models(root: Path, secret: Path) -> dict[str, str]:
    """Damaged copies of the tiny model by name; `secret` is a loadable weights file outside them."""
    tiny = save_tiny_model(root / "tiny")
    changes = {
        "huge_channels": lambda c: c["face"]["config"].update(ch=1000, mults=[1, 16]),
        "negative_size": lambda c: c["head"]["config"].update(res_blocks=-4),
        "weights_a_number": lambda c: c.update(weights=7),
        "weights_null": lambda c: c.update(weights=None),
        "weights_absolute": lambda c: c.update(weights=str(secret)),
        # Rewritten in Blender to a relative path from the installed folder to `secret` (and to a
        # name beside it that does not exist).
        "weights_outside": lambda c: c.pop("weights_sha256"),
        "weights_outside_missing": lambda c: c.pop("weights_sha256"),
    }
    found = {}
    for name, change in changes.items():
        folder = root / name
        shutil.copytree(tiny, folder)
        edit_card(folder, change)
        found[name] = str(folder)
    return found


MODEL_CASES = {
    "huge_channels": "million parameters, more than the 50 million allowed",
    "negative_size": "is invalid: head.config.res_blocks is -4, less than 0",
    "weights_a_number": "is invalid: weights is 7, not text",
    "weights_null": "is invalid: weights is null, not text",
    "weights_absolute": "is invalid: weights is an absolute path",
    "weights_outside": "is outside",
    "weights_outside_missing": "is outside",
}


# --- Hostile audio -------------------------------------------------------------------------------

def write_audio(folder: Path) -> dict[str, str]:
    paths = {name: folder / f"{name}.wav" for name in AUDIO_CASES}
    os.mkfifo(paths["fifo"])
    paths["symlink_loop"].symlink_to(paths["symlink_loop"])
    paths["link_to_dev_zero"].symlink_to("/dev/zero")
    huge = speech_like(1.0, 16000)
    huge[300] = 1e30
    soundfile.write(paths["samples_of_1e30"], huge, 16000, subtype="FLOAT")
    soundfile.write(paths["two_hours_at_100_hz"], np.zeros(2 * 3600 * 100, np.int16), 100, subtype="PCM_16")
    soundfile.write(paths["over_the_preference"], speech_like(8.0, 16000), 16000)
    return {name: str(path) for name, path in paths.items()}


AUDIO_CASES = {
    "fifo": "is a named pipe (FIFO), not a regular file",
    "symlink_loop": "is a link that points back to itself",
    "link_to_dev_zero": "is a device, not a regular file",
    "samples_of_1e30": "is damaged: it holds samples as large as 1e+30",
    "two_hours_at_100_hz": "lasts 120 minutes, longer than the limit of 30 minutes (raise Maximum Audio Length",
    "over_the_preference": "lasts 0.1333 minutes, longer than the limit of 0.1 minutes (raise Maximum Audio Length",
}


_SNIPPET = r"""
import json, sys
sys.path.insert(0, TESTS_FOLDER)
from fs_fingerprint import tree_changes, tree_state

models_folder = addon.app.models_folder.user_models_folder()
for name, folder in MODELS.items():
    shutil.copytree(folder, models_folder / name, dirs_exist_ok=True)
for name, target in (("weights_outside", SECRET), ("weights_outside_missing", SECRET + ".not-there")):
    card_path = models_folder / name / "card.json"
    card = json.loads(card_path.read_text())
    card["weights"] = os.path.relpath(target, models_folder / name)
    card_path.write_text(json.dumps(card))
prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
out = {"flame": {}, "models": {}, "audio": {}}

def attempt(group, label, operator, **kwargs):
    trees = {root: tree_state(root) for root in (FOLDER, str(models_folder))}
    before = fingerprint()
    status, message = call(operator, **kwargs)
    changes = [change for root, state in trees.items() for change in tree_changes(state, tree_state(root))]
    out[group][label] = [status, message, fingerprint() == before, changes]

# Add FLAME Head: an empty scene, which a refused file must leave empty.
# A 4 MiB entry budget (512 MiB in the extension) makes a 32 MiB zip bomb enough to prove the check.
addon.engine.flame.model.MAX_FLAME_ENTRY_BYTES = 4 << 20
for label, path in FLAME.items():
    bpy.ops.wm.read_homefile(use_empty=True)
    attempt("flame", label, bpy.ops.threediface.add_flame_head, filepath=path)

scene = fresh_scene()
head, rig = add_head()
scene.threediface.character = head
bpy.ops.threediface.add_sound_strip(filepath=CLIP)
for label in MODELS:
    scene.threediface.model_id = label
    attempt("models", label, bpy.ops.threediface.generate)

scene.threediface.model_id = "tiny"
scene.threediface.audio_source = "FILE"
for label, path in AUDIO.items():
    scene.threediface.audio_file = path
    prefs.max_audio_minutes = 0.1 if label == "over_the_preference" else 30.0  # the preference's least: 6 s
    attempt("audio", label, bpy.ops.threediface.generate)
prefs.max_audio_minutes = 30.0
scene.threediface.audio_file = AUDIO["over_the_preference"]
out["within_the_preference"] = call(bpy.ops.threediface.generate)
emit(out)
"""


@pytest.fixture(scope="module")
def security_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("security")
    secret = folder / "secret.safetensors"
    models = write_models(tmp_path_factory.mktemp("models"), secret)
    shutil.copy(Path(models["negative_size"]) / "weights.safetensors", secret)  # loadable, were it allowed
    (folder / "flame").mkdir()
    (folder / "audio").mkdir()
    flame = write_flame_files(folder / "flame")
    audio = write_audio(folder / "audio")
    tiny = save_tiny_model(tmp_path_factory.mktemp("tiny") / "tiny")
    return blender(_SNIPPET, tiny, timeout=400, FOLDER=str(folder), TESTS_FOLDER=TESTS_FOLDER, CLIP=str(DEMO_CLIP),
                   SECRET=str(secret), FLAME=flame, MODELS=models, AUDIO=audio)


def _assert_refused(group: str, cases: dict, result) -> None:
    assert sorted(result[group]) == sorted(cases), "a case did not run"
    for label, (status, message, scene_unchanged, file_changes) in result[group].items():
        assert status == ["ERROR"], (label, status, message)
        assert_one_sentence(label, message)
        assert cases[label] in message, (label, message)
        assert scene_unchanged, f"{label}: bpy.data changed"
        assert file_changes == [], f"{label}: files changed: {file_changes}"


def test_crafted_flame_files_are_one_sentence_and_blender_survives(security_run):
    _assert_refused("flame", FLAME_CASES, security_run)


def test_damaged_model_cards_are_refused_before_the_network_is_built(security_run):
    _assert_refused("models", MODEL_CASES, security_run)
    outside = security_run["models"]["weights_outside"][1]
    missing = security_run["models"]["weights_outside_missing"][1]
    # Whether the refused path exists must not show: the sentences differ only in the names.
    mask = lambda text: re.sub(r"'[^']*'", "'NAME'", re.sub(r"/\S*/weights_outside(_missing)?", "FOLDER", text))
    assert mask(outside) == mask(missing), (outside, missing)


def test_hostile_audio_gets_its_true_sentence_and_the_length_preference_reaches_the_loader(security_run):
    _assert_refused("audio", AUDIO_CASES, security_run)
    assert security_run["within_the_preference"] == [["FINISHED"], ""], "the same clip within the limit must generate"
