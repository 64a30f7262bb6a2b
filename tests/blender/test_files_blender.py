"""Files: an older .blend still opens and works, paths relative to the .blend, no stray writes, no network.

- fixtures/compat_v1.blend was saved by an earlier version of the extension
  (tools/make_compat_fixture.py, Blender 4.5); copied to another folder it must open in a new
  Blender with its takes, settings and relative audio intact, and Activate, Regenerate Range,
  Generate and saving must work on it; the saved file must reopen with all of it in a third
  process.
- A sandboxed Blender with a temporary HOME, TMPDIR and working folder records, with an audit
  hook (sys.addaudithook) and by listing those folders, every file written and every socket or
  child process opened while the extension is enabled and an animator generates, regenerates,
  saves and runs the batch command. Writes may only go to the chosen .blend and output paths and
  the extension's user folder; no network and no child process at all, except the dependency
  installer, which starts only with Blender's online access on.
"""
import json
import shutil
from pathlib import Path

import pytest

from extension_sandbox import ADDON_ID, ADDON_MODULE, run_blender_snippet
from robustness_support import blender
from snippets import DEMO_CLIP, SINGLE_THREAD, save_tiny_model

pytestmark = pytest.mark.blender

FIXTURES = Path(__file__).resolve().parent / "fixtures"
MANIFEST = json.loads((FIXTURES / "compat_v1.json").read_text())


def test_the_fixture_stays_small():
    assert (FIXTURES / "compat_v1.blend").stat().st_size < 2_000_000


_COMPAT = r"""
bpy.ops.wm.open_mainfile(filepath=COPY)
scene = bpy.context.scene
settings = scene.threediface
head = bpy.data.objects[M["character"]]
out = {"settings": {"model_id": settings.model_id, "takes": settings.takes, "seed": settings.seed,
                    "guidance": round(settings.guidance, 6), "steps": settings.steps, "audio_source": settings.audio_source,
                    "sound_strip": settings.sound_strip, "audio_file": settings.audio_file,
                    "range": [settings.range_start, settings.range_end],
                    "character": settings.character.name if settings.character else None},
       "takes": takes_of(head), "active": addon.app.takes.assigned_take(head).name,
       "parents": {name: bridge_takes.take_metadata(bpy.data.actions[name]).get("parent") for name in takes_of(head)},
       "own": [[a.name, a.use_fake_user] for a in bpy.data.actions if not bridge_takes.is_take(a)],
       "strip_audio": addon.app.scene.audio_placement(scene).path}
active = bpy.data.actions[out["active"]]
frames, values, types = curves(active)[("KEY", JAW, 0)]
out["key"] = [float(values[frames == 30][0]), int(types[frames == 30][0])]
out["frames"] = [float(frames[0]), float(frames[-1])]

# Regenerate around the old file's key: it comes back exactly, the rest outside is identical.
out["regenerate"] = call(bpy.ops.threediface.regenerate_range, range_start=25, range_end=35)
new = bpy.data.actions[takes_of(head)[-1]]
before, after = curves(active), curves(new)
out["outside_equal"] = all(np.array_equal(v[1][(v[0] < 25) | (v[0] > 35)], after[k][1][(v[0] < 25) | (v[0] > 35)])
                           for k, v in before.items())
out["key_after"] = float(after[("KEY", JAW, 0)][1][after[("KEY", JAW, 0)][0] == 30][0])
out["neck_mode_curves"] = sorted({k[1] for k in after if k[0] == "OBJECT"})
out["activate"] = call(bpy.ops.threediface.activate_take, take="Keeper")
out["active_after"] = addon.app.takes.assigned_take(head).name
out["generate"] = call(bpy.ops.threediface.generate)
out["takes_after"] = takes_of(head)
settings.audio_source = "FILE"  # the saved "//compat_speech.wav" field, relative to this copy
out["file_audio"] = addon.app.scene.audio_placement(scene).path
settings.audio_source = "STRIP"
bpy.ops.wm.save_as_mainfile(filepath=RESAVED)
emit(out)
"""

_REOPEN = r"""
bpy.ops.wm.open_mainfile(filepath=RESAVED)
scene = bpy.context.scene
head = bpy.data.objects[M["character"]]
strip = scene.sequence_editor.strips_all[scene.threediface.sound_strip]
emit({"takes": takes_of(head), "active": addon.app.takes.assigned_take(head).name,
      "seed": scene.threediface.seed, "range": [scene.threediface.range_start, scene.threediface.range_end],
      "strip_path": strip.sound.filepath, "audio": addon.app.scene.audio_placement(scene).path,
      "own": [a.name for a in bpy.data.actions if not bridge_takes.is_take(a)]})
"""


def test_a_file_from_an_older_version_opens_and_works_from_another_folder(tmp_path):
    project = tmp_path / "moved project"
    project.mkdir()
    for name in ("compat_v1.blend", "compat_speech.wav"):
        shutil.copy(FIXTURES / name, project / name)
    tiny = save_tiny_model(tmp_path / "tiny")
    resaved = project / "resaved.blend"
    out = blender(_COMPAT, tiny, COPY=str(project / "compat_v1.blend"), RESAVED=str(resaved), M=MANIFEST)
    audio = str(project / "compat_speech.wav")
    assert out["settings"] == MANIFEST["settings"]
    assert out["takes"] == MANIFEST["takes"] and out["active"] == MANIFEST["active"]
    assert out["parents"] == MANIFEST["parents"]
    assert out["own"] == [["Animator Face", True]]
    assert out["strip_audio"] == audio, "the strip's // path must resolve against the .blend's new folder"
    assert out["file_audio"] == audio
    assert out["key"] == [MANIFEST["key"]["value"], MANIFEST["key"]["type"]]
    assert out["frames"] == MANIFEST["take_frames"]
    assert out["regenerate"][0] == ["FINISHED"] and out["outside_equal"]
    assert out["key_after"] == MANIFEST["key"]["value"]
    assert out["neck_mode_curves"] == ['pose.bones["neck"].rotation_euler']  # the old file's XYZ neck
    assert out["activate"][0] == ["FINISHED"] and out["active_after"] == "Keeper"
    assert out["generate"][0] == ["FINISHED"]
    old = MANIFEST["takes"]
    assert out["takes_after"][:3] == old and len(out["takes_after"]) == 5
    assert out["takes_after"][3:] == ["CompatHead Take 4", "CompatHead Take 5"], "serials continue the old file's"

    again = blender(_REOPEN, tiny, RESAVED=str(resaved), M=MANIFEST)
    assert again["takes"] == out["takes_after"] and again["active"] == out["takes_after"][-1]
    assert again["seed"] == MANIFEST["settings"]["seed"] and again["range"] == MANIFEST["settings"]["range"]
    assert again["strip_path"] == "//compat_speech.wav" and again["audio"] == audio
    assert again["own"] == ["Animator Face"]


# --- No stray writes, no network ----------------------------------------------------------------

_AUDITED = r"""
import os, shutil, sys, contextlib, io
events = []
phase = ["start"]
_WRITING = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
_PATH_EVENTS = {"os.rename": 1, "os.replace": 1, "shutil.copyfile": 1, "shutil.move": 1, "os.mkdir": 0,
                "os.remove": 0, "os.rmdir": 0, "os.truncate": 0, "os.symlink": 1, "os.link": 1}
_NETWORK = {"socket.connect", "socket.getaddrinfo", "socket.gethostbyname", "socket.gethostbyaddr", "socket.sendto",
            "socket.bind", "urllib.Request", "http.client.connect", "ftplib.connect", "smtplib.connect"}
_PROCESSES = {"subprocess.Popen", "os.system", "os.posix_spawn", "os.spawn", "os.exec", "os.fork", "os.startfile"}

def _audit(event, args):
    if event == "open":
        path, mode, flags = args
        writes = any(c in mode for c in "wax+") if isinstance(mode, str) else bool((flags or 0) & _WRITING)
        if writes and isinstance(path, (str, bytes, os.PathLike)):
            events.append([phase[0], "write", os.path.abspath(os.fsdecode(path))])
    elif event in _PATH_EVENTS and isinstance(args[_PATH_EVENTS[event]], (str, bytes, os.PathLike)):
        events.append([phase[0], "write", os.path.abspath(os.fsdecode(args[_PATH_EVENTS[event]]))])
    elif event in _NETWORK:
        events.append([phase[0], "network", f"{event} {args!r}"[:300]])
    elif event in _PROCESSES:
        events.append([phase[0], "process", f"{event} {args!r}"[:300]])

sys.addaudithook(_audit)

def listing():
    # Every file under the sandbox's HOME, TMPDIR and working folder, and the test folder.
    found = {}
    for root in {os.environ["HOME"], os.environ["TMPDIR"], os.getcwd(), WORK}:
        for folder, _, names in os.walk(root):
            for name in names:
                path = os.path.join(folder, name)
                try:
                    found[path] = os.stat(path).st_mtime_ns
                except OSError:
                    pass
    return found

phase[0] = "install"
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=False) == {"FINISHED"}
files_before = listing()
phase[0] = "enable"
bpy.ops.preferences.addon_enable(module=ADDON_MODULE)
addon = sys.modules[ADDON_MODULE]
user_folder = bpy.utils.extension_path_user(ADDON_MODULE, create=False)

phase[0] = "set up"
shutil.copytree(TINY_MODEL, addon.app.models_folder.user_models_folder() / "tiny")
bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene
scene.render.fps = 24
bpy.ops.threediface.add_demo_head()
settings = scene.threediface
settings.model_id, settings.steps, settings.takes = "tiny", 2, 1
bpy.ops.wm.save_as_mainfile(filepath=PROJECT + "/scene.blend")
bpy.ops.threediface.add_sound_strip(filepath="//speech.wav")
phase[0] = "generate"
assert bpy.ops.threediface.generate() == {"FINISHED"}
phase[0] = "regenerate"
key = bpy.data.objects["3DiFACE_DemoHead"].data.shape_keys.key_blocks["jawOpen"]
key.value = 0.7
key.keyframe_insert("value", frame=20)
assert bpy.ops.threediface.regenerate_range(range_start=10, range_end=30) == {"FINISHED"}
phase[0] = "save"
bpy.ops.wm.save_mainfile()
phase[0] = "batch"
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    batch_status = addon.batch_command.main(["generate", "--blend", PROJECT + "/scene.blend", "--out", OUT + "/batch.blend",
                                   "--takes", "1", "--steps", "1"])
files_after = listing()

phase[0] = "installer, online access off"
refused = ""
try:
    addon.app.dependencies.start_install(["threediface-probe==1.0"])
except addon.engine.core.errors.UserError as error:
    refused = str(error)
phase[0] = "installer, online access on"
bpy.context.preferences.system.use_online_access = True
run = addon.app.dependencies.start_install(["threediface-probe==1.0"], index_url="https://127.0.0.1:9/simple")
addon.app.dependencies.cancel_install(run)
changed = sorted(path for path, stamp in files_after.items() if files_before.get(path) != stamp)
emit({"events": events, "changed": changed, "user_folder": user_folder, "batch": batch_status, "refused": refused,
      "extensions_folder": bpy.utils.user_resource("EXTENSIONS"),
      "online_after": bpy.app.online_access})
"""


def test_nothing_is_written_outside_the_chosen_files_and_nothing_goes_online(tmp_path):
    tiny = save_tiny_model(tmp_path / "tiny")
    work, project, out_folder = tmp_path / "work", tmp_path / "work" / "project", tmp_path / "work" / "out"
    for folder in (work / "home", work / "tmp", project):
        folder.mkdir(parents=True)
    shutil.copy(DEMO_CLIP, project / "speech.wav")
    names = {"TINY_MODEL": str(tiny), "WORK": str(work), "PROJECT": str(project), "OUT": str(out_folder),
             "ADDON_MODULE": ADDON_MODULE}
    header = "".join(f"{k} = {v!r}\n" for k, v in names.items())
    run = run_blender_snippet(header + _AUDITED, install=False, timeout=300,
                              env={**SINGLE_THREAD, "HOME": str(work / "home"), "TMPDIR": str(work / "tmp")})
    out = run.result
    assert out["batch"] == 0
    user_folder = out["user_folder"]
    # The chosen files (and the output's folder, made for it), the extension's user folder (and its
    # parents, made for it) and Blender's own extension bookkeeping next to it.
    # scene.blend1 is Blender's backup of the chosen file when it saves over it (Save Versions).
    allowed = (str(project / "scene.blend"), str(project / "scene.blend1"), str(out_folder / "batch.blend"),
               str(out_folder))
    blender_cache = out["extensions_folder"] + "/.cache"

    def allowed_write(path: str) -> bool:
        return (path in allowed or path.startswith(user_folder + "/") or user_folder.startswith(path + "/")
                or path == user_folder or path == blender_cache or path.startswith(blender_cache + "/"))

    checked = [e for e in out["events"] if e[0] not in ("install", "installer, online access on")]
    stray = [e for e in checked if e[1] == "write" and not allowed_write(e[2])]
    assert not stray, f"writes outside the chosen files and the extension's user folder: {stray[:10]}"
    assert not [p for p in out["changed"] if not allowed_write(p)], out["changed"]
    assert str(project / "scene.blend") in out["changed"] and str(out_folder / "batch.blend") in out["changed"]
    assert not [e for e in checked if e[1] in ("network", "process")], "no network and no child process at run time"
    assert not [e for e in out["events"] if e[1] == "network" and e[0] == "install"]
    assert "Online access is off" in out["refused"]
    installer = [e for e in out["events"] if e[0] == "installer, online access on"]
    assert [e for e in installer if e[1] == "process" and "pip" in e[2]], "the installer runs pip when allowed"
    assert out["online_after"] is True
    assert ADDON_ID in user_folder
