"""The models folder, takes and the preview under attack or bad luck: one sentence, nothing else touched.

Every case runs through the installed extension (operators as a user or a script calls them, the
`blender --command threediface preview` entry through cli.main) and must end with one sentence
(an ERROR report or an `error: ...` line) and leave unchanged: every file of the sandbox user
folder and of a temporary tree with a decoy model folder outside the models folder
(fs_fingerprint.tree_state before and after), bpy.data (robustness_support.fingerprint) and the
saved .blend on disk. The cases that succeed (deleting a damaged model, a model with a file that
cannot be deleted yet, a preview) must change only what they name.
"""
import os
import shutil
from pathlib import Path

import pytest

from robustness_support import blender
from snippets import DEMO_CLIP, save_tiny_model
from test_bad_input_blender import assert_one_sentence

pytestmark = pytest.mark.blender

TESTS = str(Path(__file__).resolve().parents[1])  # fs_fingerprint lives there


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")


def _tree_with_decoy(root: Path, tiny: Path) -> Path:
    """`root` with a real model folder (a decoy with a card.json) that no operator may touch."""
    shutil.copytree(tiny, root / "decoy" / "victim")
    (root / "decoy" / "notes.txt").write_text("the animator's own notes\n")
    return root / "decoy" / "victim"


# The prelude of both snippets: the file-system fingerprint of the two trees and locking a path so
# that it cannot be renamed or deleted (chattr +i as root, who ignores permissions; else chmod).
_FILES = r"""
import contextlib, io, subprocess, sys
sys.path.insert(0, TESTS)
from fs_fingerprint import tree_changes, tree_state
USER = os.environ["BLENDER_USER_RESOURCES"]
models = addon.app.models_folder.user_models_folder()

def trees():
    return {"user": tree_state(USER), "tree": tree_state(TREE)}

def changes(before, after):
    return [f"{part}: {change}" for part in before for change in tree_changes(before[part], after[part])]

def lock(path):
    if os.geteuid() == 0:
        return subprocess.run(["chattr", "+i", path], capture_output=True).returncode == 0
    os.chmod(os.path.dirname(path), 0o500)
    return True

def unlock(path):
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", path], capture_output=True)
    else:
        os.chmod(os.path.dirname(path), 0o755)
"""

_MODELS = _FILES + r"""
out = {"cases": {}}
learn = addon.operators.learn_style
BLEND, LIBRARY = TREE + "/scene.blend", TREE + "/library.blend"
OUTSIDE = os.path.relpath(DECOY, models)  # '../../..' up to the decoy model folder

# The extension's user folder holds a model beside the models folder; the models folder holds
# damaged cards, links out and in, a hidden folder and models the cases lock.
shutil.copytree(TINY_MODEL, models.parent / "victim")
for name in ("damaged", "list_card", "fifo_card", ".hidden", "locked", "stubborn", "spare"):
    shutil.copytree(TINY_MODEL, models / name)
(models / "damaged" / "card.json").write_text('{"format": ')
(models / "list_card" / "card.json").write_text("[1, 2, 3]")
os.remove(models / "fifo_card" / "card.json")
os.mkfifo(models / "fifo_card" / "card.json")
os.symlink(DECOY, models / "link_out")
os.symlink(models / "tiny", models / "alias")
os.makedirs(models / "stubborn" / "sub")
with open(models / "stubborn" / "sub" / "kept.bin", "wb") as handle:
    handle.write(b"cannot go yet")

# A library with a take, and the scene every case starts from (the demo head, a take, the tiny model).
scene = fresh_scene()
head, rig = add_head()
scene.threediface.character = head
bpy.ops.threediface.add_sound_strip(filepath=CLIP)
assert bpy.ops.threediface.generate() == {"FINISHED"}
group = bpy.data.collections.new("Head")
scene.collection.children.link(group)
group.objects.link(head)
group.objects.link(rig)
LIBRARY_TAKE = bpy.data.actions[takes_of(head)[0]].name = "Library Take"  # not a name this file has
bpy.ops.wm.save_as_mainfile(filepath=LIBRARY)
scene = fresh_scene()
head, rig = add_head()
scene.threediface.character = head
bpy.ops.threediface.add_sound_strip(filepath=CLIP)
assert bpy.ops.threediface.generate() == {"FINISHED"}
bpy.ops.wm.save_as_mainfile(filepath=BLEND)

def reopen(model_id="tiny"):
    # The saved file, with the scene's model id as a crafted .blend would carry it.
    bpy.ops.wm.open_mainfile(filepath=BLEND)
    if bpy.context.scene.threediface.model_id != model_id:
        bpy.context.scene.threediface.model_id = model_id
        bpy.ops.wm.save_as_mainfile(filepath=BLEND)
        bpy.ops.wm.open_mainfile(filepath=BLEND)
    return bpy.context.scene

def attempt(label, operator, **kwargs):
    before, scene_before, disk = trees(), fingerprint(), file_state(BLEND)
    status, message = call(getattr(bpy.ops.threediface, operator), **kwargs)
    out["cases"][label] = [status, message, changes(before, trees()), fingerprint() == scene_before,
                           file_state(BLEND) == disk]

# Items 1 and 2: ids that leave the models folder, as arguments and as a scene's saved model id.
reopen()
for label, operator, model_id in (("delete_beside_the_models_folder", "delete_model", "../victim"),
                                  ("delete_outside_the_user_folder", "delete_model", OUTSIDE),
                                  ("delete_through_a_model", "delete_model", "tiny/../../victim"),
                                  ("delete_the_models_folder", "delete_model", "."),
                                  ("delete_its_parent", "delete_model", ".."),
                                  ("delete_an_absolute_folder", "delete_model", DECOY),
                                  ("rename_beside_the_models_folder", "rename_model", "../victim"),
                                  ("rename_an_absolute_folder", "rename_model", DECOY)):
    attempt(label, operator, model_id=model_id, **({"new_name": "Taken"} if operator == "rename_model" else {}))
reopen("../victim")
attempt("delete_a_saved_id_beside_the_models_folder", "delete_model")
reopen(OUTSIDE)
attempt("rename_a_saved_id_outside", "rename_model", new_name="Taken")
reopen(OUTSIDE)
attempt("generate_with_a_saved_id_outside", "generate")

# Item 9: links, hidden and odd names, damaged cards.
reopen()
for label, operator, model_id, new_name in (("delete_a_link_out", "delete_model", "link_out", None),
                                            ("rename_a_link_out", "rename_model", "link_out", "Taken"),
                                            ("delete_a_link_to_another_model", "delete_model", "alias", None),
                                            ("delete_a_hidden_folder", "delete_model", ".hidden", None),
                                            ("delete_a_300_character_id", "delete_model", "y" * 300, None),
                                            ("rename_a_damaged_card", "rename_model", "damaged", "Mended"),
                                            ("rename_a_list_card", "rename_model", "list_card", "Listed"),
                                            ("rename_a_fifo_card", "rename_model", "fifo_card", "Piped"),
                                            ("rename_to_300_characters", "rename_model", "tiny", "x" * 300),
                                            ("rename_to_a_control_character", "rename_model", "tiny", "Bob\nAlice"),
                                            ("rename_onto_a_link", "rename_model", "tiny", "alias")):
    attempt(label, operator, model_id=model_id, **({"new_name": new_name} if new_name else {}))
out["listed"] = sorted(m.id for m in addon.app.models_folder.installed_models())

# Item 10 and 13: a take linked from another file, a library-override head.
def linked_take():
    scene = reopen()
    head = bpy.data.objects["3DiFACE_DemoHead"]
    with bpy.data.libraries.load(LIBRARY, link=True) as (source, target):
        target.actions = [LIBRARY_TAKE]
    head.data.shape_keys.animation_data.action = target.actions[0]
    return target.actions[0].name
name = linked_take()
attempt("rename_a_linked_take", "rename_take", take=name, new_name="Mine")
linked_take()
attempt("delete_the_active_linked_take", "delete_take")
name = linked_take()
attempt("delete_a_linked_take_by_name", "delete_take", take=name)
scene = reopen()
with bpy.data.libraries.load(LIBRARY, link=True) as (source, target):
    target.collections = ["Head"]
target.collections[0].override_hierarchy_create(scene, bpy.context.view_layer, do_fully_editable=True)
scene.threediface.character = next(o for o in bpy.data.objects if o.type == "MESH" and o.override_library)
attempt("generate_on_a_library_override_head", "generate")
override = scene.threediface.character  # what the sentence advises makes it work
bpy.ops.object.select_all(action="DESELECT")
override.select_set(True)
bpy.context.view_layer.objects.active = override
out["override_made_local"] = [call(bpy.ops.object.make_local, type="SELECT_OBDATA"), call(bpy.ops.threediface.generate)]

# Item 9: a model folder that cannot be renamed (nothing changes), a file that cannot be deleted
# (the model is gone from every list and scene at once; its trash goes on a later listing).
class Reports:
    # The operator's execute() on a stand-in instance: background Blender drops WARNING reports.
    def __init__(self, model_id):
        self.model_id, self.reports = model_id, []
    def report(self, kind, text):
        self.reports.append([sorted(kind)[0], text])

def delete_with_reports(model_id):
    stand_in = Reports(model_id)
    status = sorted(learn.THREEDIFACE_OT_delete_model.execute(stand_in, bpy.context))
    return status, stand_in.reports

scene = reopen("locked")
locked = str(models / "locked")
if lock(locked):
    try:
        before, scene_before, disk = trees(), fingerprint(), file_state(BLEND)
        status, reports = delete_with_reports("locked")
        out["cases"]["delete_a_folder_that_cannot_be_renamed"] = [
            ["ERROR"] if status == ["CANCELLED"] and [r[0] for r in reports] == ["ERROR"] else [status, reports],
            reports[0][1] if reports else "",
            changes(before, trees()), fingerprint() == scene_before, file_state(BLEND) == disk]
        out["locked_still_chosen"] = [scene.threediface.model_id,
                                      "locked" in [m.id for m in addon.app.models_folder.installed_models()]]
    finally:
        unlock(locked)
scene = reopen("stubborn")
stubborn = str(models / "stubborn" / "sub" / "kept.bin")
if lock(stubborn):
    trash = []
    try:
        status, reports = delete_with_reports("stubborn")
        trash = [p.name for p in models.iterdir() if p.name.startswith(".trash-")]
        out["stubborn"] = {"status": status, "reports": reports, "chosen": scene.threediface.model_id,
                           "listed": sorted(m.id for m in addon.app.models_folder.installed_models()),
                           "trash": [sorted(os.listdir(models / t)) for t in trash]}
    finally:
        for path in [stubborn] + [str(models / t / "sub" / "kept.bin") for t in trash]:  # where it lies now
            if os.path.exists(path):
                unlock(path)
    addon.app.models_folder.installed_models()  # a later listing removes the trash
    out["stubborn"]["trash_after_listing"] = sorted(p.name for p in models.iterdir() if p.name.startswith("."))

# A damaged model can still be deleted, and only its own folder goes.
reopen("damaged")
before = trees()
out["delete_damaged"] = [call(bpy.ops.threediface.delete_model), changes(before, trees()),
                         bpy.context.scene.threediface.model_id]
before = trees()
out["rename_spare"] = [call(bpy.ops.threediface.rename_model, model_id="spare", new_name="Spare Two"),
                       changes(before, trees())]
emit(out)
"""

EXPECTED_MODEL_ERRORS = {
    "delete_beside_the_models_folder": "may not contain '/'",
    "delete_outside_the_user_folder": "may not contain '/'",
    "delete_through_a_model": "may not contain '/'",
    "delete_the_models_folder": "or be '.' or '..'",
    "delete_its_parent": "or be '.' or '..'",
    "delete_an_absolute_folder": "Only models in the extension's user folder",
    "rename_beside_the_models_folder": "may not contain '/'",
    "rename_an_absolute_folder": "Only models in the extension's user folder",
    "delete_a_saved_id_beside_the_models_folder": "The model id '../victim' may not contain '/'",
    "rename_a_saved_id_outside": "may not contain '/'",
    "generate_with_a_saved_id_outside": "is outside",
    "delete_a_link_out": "is a link to another folder",
    "rename_a_link_out": "is a link to another folder",
    "delete_a_link_to_another_model": "'alias' is a link to another folder",
    "delete_a_hidden_folder": "The model '.hidden' is not installed",
    "delete_a_300_character_id": "The model id is 300 characters long; use at most 120",
    "rename_a_damaged_card": "is damaged and cannot be read",
    "rename_a_list_card": "is not a JSON object, so the model cannot be renamed",
    "rename_a_fifo_card": "is a named pipe (FIFO), not a regular file",
    "rename_to_300_characters": "The model name is 300 characters long; use at most 120",
    "rename_to_a_control_character": "The model name may not contain control characters",
    "rename_onto_a_link": "There is already a model named 'alias'",
    "rename_a_linked_take": "is linked from 'library.blend' and cannot be renamed here; make it local or rename it",
    "delete_the_active_linked_take": "is linked from 'library.blend' and cannot be deleted here; make it local or delete",
    "delete_a_linked_take_by_name": "is linked from 'library.blend' and cannot be deleted here",
    "generate_on_a_library_override_head": "is a library override, but its shape keys '3DiFACE_DemoHead_Keys' are "
                                           "library data that cannot be animated here; make its mesh local",
    "delete_a_folder_that_cannot_be_renamed": "The model 'locked' could not be deleted (",
}


@pytest.fixture(scope="module")
def models_run(tiny_model, tmp_path_factory):
    tree = tmp_path_factory.mktemp("tree")
    decoy = _tree_with_decoy(tree, tiny_model)
    return blender(_MODELS, tiny_model, timeout=400, TESTS=TESTS, TREE=str(tree), DECOY=str(decoy),
                   CLIP=str(DEMO_CLIP))


def test_no_model_id_reaches_outside_the_models_folder_and_bad_ones_are_one_sentence(models_run):
    cases = models_run["cases"]
    expected = dict(EXPECTED_MODEL_ERRORS)
    if "delete_a_folder_that_cannot_be_renamed" not in cases:
        expected.pop("delete_a_folder_that_cannot_be_renamed")  # no way to lock a folder here
    assert sorted(cases) == sorted(expected), "a case did not run"
    for label, (status, message, file_changes, scene_unchanged, blend_unchanged) in cases.items():
        assert status == ["ERROR"], (label, status, message)
        assert_one_sentence(label, message)
        assert expected[label] in message, (label, message)
        assert file_changes == [], (label, file_changes)
        assert scene_unchanged, f"{label}: bpy.data changed"
        assert blend_unchanged, f"{label}: the .blend on disk changed"


def test_a_library_override_head_animates_once_its_mesh_is_made_local_as_the_sentence_says(models_run):
    made_local, generated = models_run["override_made_local"]
    assert made_local == [["FINISHED"], ""] and generated == [["FINISHED"], ""], models_run["override_made_local"]


def test_the_listing_shows_no_link_out_and_no_hidden_folder(models_run):
    listed = models_run["listed"]
    assert "link_out" not in listed and ".hidden" not in listed and "tiny" in listed and "alias" in listed
    assert "damaged" not in listed and "list_card" not in listed and "fifo_card" not in listed


def test_a_model_folder_that_cannot_be_renamed_stays_whole_and_chosen(models_run):
    if "locked_still_chosen" not in models_run:
        pytest.skip("this file system cannot lock a folder (chattr +i)")
    assert models_run["locked_still_chosen"] == ["locked", True]


def test_a_file_that_cannot_be_deleted_leaves_only_unlisted_trash_that_a_later_listing_removes(models_run):
    stubborn = models_run.get("stubborn")
    if stubborn is None:
        pytest.skip("this file system cannot lock a file (chattr +i)")
    assert stubborn["status"] == ["FINISHED"]
    [(kind, text)] = stubborn["reports"]
    assert kind == "WARNING" and "some of its files could not be removed yet" in text
    assert_one_sentence("stubborn", text)
    assert stubborn["chosen"] == "default", "a scene still selects the deleted model"
    assert "stubborn" not in stubborn["listed"]
    assert stubborn["trash"] == [["sub"]], "the trash holds what could not go"
    assert stubborn["trash_after_listing"] == [".hidden"], "the later listing left trash behind"


def test_deleting_a_damaged_model_removes_only_its_folder_and_renaming_only_moves_its_own(models_run):
    (status, message), file_changes, chosen = models_run["delete_damaged"]
    assert status == ["FINISHED"], message
    assert chosen == "default"
    assert file_changes and all(change.startswith("user: removed ") and "/models/damaged" in change
                                for change in file_changes), file_changes
    (status, message), file_changes = models_run["rename_spare"]
    assert status == ["FINISHED"], message
    moved = {change.split("/models/")[1].split("/")[0] for change in file_changes}
    assert moved == {"spare", "Spare Two"}, file_changes


# --- The preview command: an output folder it cannot use is one `error:` line, nothing half-written.

_PREVIEW = _FILES + r"""
BLEND = TREE + "/scene.blend"
scene = fresh_scene(frame_end=24)
head, rig = add_head()
scene.threediface.character = head
bpy.ops.threediface.add_sound_strip(filepath=CLIP)
assert bpy.ops.threediface.generate(range_start=1, range_end=24) == {"FINISHED"}
plain = bpy.data.objects.new("Plain", bpy.data.meshes.new("Plain"))
scene.collection.objects.link(plain)
bpy.ops.wm.save_as_mainfile(filepath=BLEND)
with open(TREE + "/a-file", "w") as handle:
    handle.write("in the way")
for name in ("sheet-taken/contact_sheet.png", "video-taken/preview.mp4"):
    os.makedirs(TREE + "/" + name)
os.makedirs(TREE + "/older")
for name in ("contact_sheet.png", "preview.mp4"):
    with open(TREE + "/older/" + name, "w") as handle:
        handle.write("the previous preview")

def run(argv):
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = addon.batch_command.main(argv)
    return status, stderr.getvalue()

# The size guard refuses 33 pixels for a video before anything renders; without it the render
# really fails (H.264's width must be even) after the contact sheet is done, as other failures would.
import importlib
importlib.import_module(addon.__name__ + ".app.preview").check_preview_size = lambda size, video: size
out = {}
for label, (out_dir, extra) in CASES.items():
    before, disk = trees(), file_state(BLEND)
    status, stderr = run(["preview", "--blend", BLEND, "--out-dir", out_dir.replace("{TREE}", TREE),
                          "--frames", "2", "--size", "32"] + extra)
    out[label] = [status, stderr, changes(before, trees()), file_state(BLEND) == disk]
emit(out)
"""

PREVIEW_CASES = {
    "out_dir_is_a_file": (("{TREE}/a-file", []), "The output folder '{TREE}/a-file' cannot be written: "
                                                  "'{TREE}/a-file' is not a writable folder"),
    "out_dir_under_a_file": (("{TREE}/a-file/preview", []), "cannot be written: '{TREE}/a-file' is not a writable folder"),
    "out_dir_empty": (("", []), "The output folder is empty"),
    "out_dir_with_a_nul": (("{TREE}/pre\x00view", []), "The output folder contains a NUL character"),
    "out_dir_unwritable": (("/sys/threediface-preview/out", []), "The output folder '/sys/threediface-preview/out'"),
    "contact_sheet_name_is_a_folder": (("{TREE}/sheet-taken", []), "contact_sheet.png' is in the way of the preview"),
    "video_name_is_a_folder": (("{TREE}/video-taken", ["--video"]), "preview.mp4' is in the way of the preview"),
    "character_without_shape_keys": (("{TREE}/plain", ["--character", "Plain"]),
                                     "'Plain' has no shape keys, so there is no face to preview"),
    # H.264 needs an even width: the video fails after the contact sheet rendered (guard bypassed above).
    "render_fails_into_a_new_folder": (("{TREE}/odd/size", ["--size", "33", "--video"]), "Rendering the preview failed ("),
    "render_fails_over_an_older_preview": (("{TREE}/older", ["--size", "33", "--video"]), "Rendering the preview failed ("),
}


@pytest.fixture(scope="module")
def preview_run(tiny_model, tmp_path_factory):
    tree = tmp_path_factory.mktemp("preview-tree")
    _tree_with_decoy(tree, tiny_model)
    cases = {label: argv for label, (argv, _) in PREVIEW_CASES.items()}
    cases["fresh_nested_folder"] = ("{TREE}/new/deeper", ["--video"])
    cases["sheet_only_folder"] = ("{TREE}/sheet-only", [])
    return blender(_PREVIEW, tiny_model, timeout=400, TESTS=TESTS, TREE=str(tree), CLIP=str(DEMO_CLIP),
                   CASES=cases), tree


def test_every_unusable_preview_folder_is_one_error_line_and_writes_nothing(preview_run):
    out, tree = preview_run
    for label, (_, fragment) in PREVIEW_CASES.items():
        status, stderr, file_changes, blend_unchanged = out[label]
        lines = stderr.strip().splitlines()
        assert status == 1 and len(lines) == 1 and lines[0].startswith("error: "), (label, stderr)
        assert_one_sentence(label, lines[0].removeprefix("error: "))
        assert fragment.replace("{TREE}", str(tree)) in lines[0], (label, lines[0])
        assert file_changes == [], (label, file_changes)
        assert blend_unchanged, f"{label}: the .blend on disk changed"
    assert not os.path.exists("/sys/threediface-preview")


def test_a_preview_without_video_writes_exactly_the_contact_sheet(preview_run):
    out, _ = preview_run
    status, stderr, file_changes, blend_unchanged = out["sheet_only_folder"]
    assert status == 0, stderr
    assert file_changes == ["tree: added sheet-only", "tree: added sheet-only/contact_sheet.png"], file_changes
    assert blend_unchanged


def test_a_preview_into_a_new_folder_writes_exactly_its_two_files(preview_run):
    out, _ = preview_run
    status, stderr, file_changes, blend_unchanged = out["fresh_nested_folder"]
    assert status == 0, stderr
    assert file_changes == ["tree: added new", "tree: added new/deeper", "tree: added new/deeper/contact_sheet.png",
                            "tree: added new/deeper/preview.mp4"], file_changes
    assert blend_unchanged
