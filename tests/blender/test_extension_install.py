"""The extension as a user gets it: built by Blender's builder, installed from the zip, enabled,
disabled and enabled again, with torch left unloaded and the dependency installer working offline."""
import zipfile

import pytest

from extension_sandbox import (REPO_ROOT, extension_zip, make_wheel, run_blender_ext,
                               run_blender_snippet, run_in_blender)
from import_closure import extension_closure

pytestmark = pytest.mark.blender

EXPECTED_OPERATORS = {"threediface.install_dependencies", "threediface.check_device"}
EXPECTED_PANELS = {"THREEDIFACE_PT_main"}


def test_blender_validator_accepts_source_and_zip():
    for source in (REPO_ROOT, extension_zip()):
        result = run_blender_ext("validate", str(source))
        assert result.returncode == 0, result.stdout + result.stderr


def test_the_zip_holds_exactly_the_modules_the_extension_imports():
    names = zipfile.ZipFile(extension_zip()).namelist()
    shipped = {name for name in names if name.endswith(".py")}
    reached = {path.as_posix() for path in extension_closure(REPO_ROOT)}
    assert not reached - shipped, "imported by the extension but left out of the zip (blender_manifest.toml)"
    assert not shipped - reached, "in the zip but never imported: add it to paths_exclude_pattern"
    assert {"blender_manifest.toml", "assets/models/default/card.json"} <= set(names)
    top_level = {name.split("/")[0] for name in names}
    assert not top_level & {"tests", "tools", "requirements", "configs", "docs", ".ci", ".git", ".venv",
                            ".venv45", "out", "data", "build", "Makefile", "pytest.ini", ".gitignore"}
    assert not [name for name in names if "__pycache__" in name or name.endswith(".pyc")]
    assert not [name for name in names if "/" in name and name.endswith("README.md")]


_CYCLE = r"""
import sys, time
from layout_probe import RecordingLayout
from types import SimpleNamespace

def registered():
    ops = {f"threediface.{name}" for name in dir(bpy.ops.threediface)}
    panels = {name for name in ("THREEDIFACE_PT_main",) if hasattr(bpy.types, name)}
    own = addon.preferences.classes + addon.operators.classes + addon.panels.classes
    return {"ops": sorted(ops), "panels": sorted(panels),
            "own_classes_registered": [cls.is_registered for cls in own],
            "prefs": type(bpy.context.preferences.addons[ADDON_MODULE].preferences).__name__
                     if ADDON_MODULE in bpy.context.preferences.addons else None,
            "site_packages_on_path": addon.app.dependencies.user_site_packages() in sys.path,
            "torch_loaded": "torch" in sys.modules}

def operator_texts():
    return {cls.bl_idname: [cls.bl_label, cls.bl_description] for cls in addon.operators.classes}

def drawn(draw, data=None):
    layout = RecordingLayout()
    draw(SimpleNamespace(layout=layout, **(data or {})), bpy.context)
    return {"texts": layout.texts, "operators": layout.operators, "props": layout.props}

enabled = registered()
texts = operator_texts()
panel_draw = drawn(addon.panels.main_panel.THREEDIFACE_PT_main.draw)
prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
prefs_draw = drawn(type(prefs).draw, {"wheel_dir": prefs.wheel_dir, "bl_rna": prefs.bl_rna})
pinned = addon.app.dependencies.DEPENDENCIES
addon.app.dependencies.DEPENDENCIES = pinned + (
    addon.app.dependencies.Dependency("threediface_absent", "threediface_absent==1.0", "a test"),)
panel_draw_missing = drawn(addon.panels.main_panel.THREEDIFACE_PT_main.draw)
addon.app.dependencies.DEPENDENCIES = pinned

bpy.ops.preferences.addon_disable(module=ADDON_MODULE)
disabled = registered()
bpy.ops.preferences.addon_enable(module=ADDON_MODULE)
enabled_again = registered()

# What Blender start-up pays: a first import of the package plus register(), timed.
bpy.ops.preferences.addon_disable(module=ADDON_MODULE)
for name in [name for name in sys.modules if name == ADDON_MODULE or name.startswith(ADDON_MODULE + ".")]:
    del sys.modules[name]
started = time.perf_counter()
bpy.ops.preferences.addon_enable(module=ADDON_MODULE)
enable_seconds = time.perf_counter() - started
addon = sys.modules[ADDON_MODULE]
# register() alone.
addon.unregister()
started = time.perf_counter()
addon.register()
register_seconds = time.perf_counter() - started

emit({"enable_seconds": enable_seconds, "register_seconds": register_seconds,
      "enabled": enabled, "disabled": disabled, "enabled_again": enabled_again,
      "enabled_fresh": registered(), "texts": texts, "panel_draw": panel_draw,
      "panel_draw_missing": panel_draw_missing,
      "prefs_draw": prefs_draw})
"""


def test_install_enable_disable_enable_cycle():
    outcome = run_in_blender(_CYCLE)
    for state in ("enabled", "enabled_again", "enabled_fresh"):
        seen = outcome[state]
        assert set(seen["ops"]) >= EXPECTED_OPERATORS
        assert set(seen["panels"]) == EXPECTED_PANELS
        assert seen["own_classes_registered"] and all(seen["own_classes_registered"])
        assert seen["prefs"] == "THREEDIFACE_AddonPreferences"
        assert seen["site_packages_on_path"]
        assert not seen["torch_loaded"], "enabling the extension imported torch"
    gone = outcome["disabled"]
    assert gone["ops"] == [] and gone["panels"] == [] and gone["prefs"] is None
    assert not any(gone["own_classes_registered"])
    assert not gone["site_packages_on_path"]
    assert outcome["enable_seconds"] < 1.0, "first import + register() took too long"
    assert outcome["register_seconds"] < 0.1, "register() took too long"
    for label, description in outcome["texts"].values():  # F3 search needs both
        assert label and description
    # The panel and preferences draw against Blender's real icon and operator lists; this test
    # env has every dependency, so the panel offers the device check rather than the installer.
    assert "threediface.check_device" in outcome["panel_draw"]["operators"]
    assert "preferences.addon_show" in outcome["panel_draw"]["operators"]
    missing = outcome["panel_draw_missing"]
    assert "Missing: threediface_absent" in missing["texts"]
    assert "threediface.install_dependencies" in missing["operators"]
    prefs_texts = " ".join(outcome["prefs_draw"]["texts"])
    for name in ("torch", "soundfile", "soxr", "safetensors"):
        assert name in prefs_texts
    assert {"wheel_dir", "index_url"} <= set(outcome["prefs_draw"]["props"])


def test_pinned_dependencies_match_the_development_environment():
    pins = run_in_blender("emit([d.requirement for d in addon.app.dependencies.DEPENDENCIES])")
    dev_pins = set((REPO_ROOT / "requirements" / "dev.txt").read_text().split())
    assert pins and set(pins) <= dev_pins


_INSTALLER = r"""
import importlib, os, sys
deps = addon.app.dependencies
prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
outcome = {"online_access": bpy.app.online_access}

def call(**kwargs):
    try:
        return sorted(bpy.ops.threediface.install_dependencies(**kwargs)), ""
    except RuntimeError as error:  # an operator's ERROR report surfaces as RuntimeError
        return ["CANCELLED"], str(error)

prefs.wheel_dir = ""
outcome["no_network"] = call(packages="threediface_probe==1.0")
prefs.wheel_dir = WHEELS
outcome["missing_wheel"] = call(packages="threediface_probe==9.9")
outcome["installed"] = call(packages="threediface_probe==1.0")
probe = importlib.import_module("threediface_probe")
outcome["answer"] = probe.ANSWER
outcome["inside_user_folder"] = os.path.realpath(probe.__file__).startswith(
    os.path.realpath(deps.user_site_packages()) + os.sep)
# The non-blocking path the modal operator takes: one run at a time, drawn while it runs, cancellable.
from layout_probe import RecordingLayout
from types import SimpleNamespace
run = deps.start_install(["threediface_probe==1.0"], wheel_dir=WHEELS)
outcome["tracked"] = deps.running_install() is run
try:
    deps.start_install(["threediface_probe==1.0"], wheel_dir=WHEELS)
    outcome["second_refused"] = False
except addon.engine.core.errors.UserError:
    outcome["second_refused"] = True
layout = RecordingLayout()
addon.panels.main_panel.THREEDIFACE_PT_main.draw(SimpleNamespace(layout=layout), bpy.context)
outcome["drawn_while_running"] = layout.texts
deps.cancel_install(run)
outcome["cancelled"] = [deps.running_install() is None, run.poll() is not None]
outcome["command"] = deps.pip_install_command(["x==1"], "/t", index_url="https://index.example/simple")
outcome["python"] = sys.executable
emit(outcome)
"""


def test_dependency_installer_works_offline_from_a_wheel_folder(tmp_path):
    make_wheel(tmp_path, "threediface_probe", "1.0", "ANSWER = 42\n")
    outcome = run_in_blender(_INSTALLER.replace("WHEELS", repr(str(tmp_path))), timeout=300)
    assert outcome["online_access"] is False  # the bpy module runs offline by default
    status, message = outcome["no_network"]
    assert status == ["CANCELLED"] and "Online access is off" in message
    status, message = outcome["missing_wheel"]
    assert status == ["CANCELLED"] and "Installing dependencies failed" in message, message
    assert outcome["installed"] == [["FINISHED"], ""]
    assert outcome["answer"] == 42 and outcome["inside_user_folder"]
    assert outcome["tracked"] and outcome["second_refused"]
    assert any("Installing dependencies" in text for text in outcome["drawn_while_running"])
    assert outcome["cancelled"] == [True, True]
    command = outcome["command"]
    assert command[:5] == [outcome["python"], "-I", "-m", "pip", "install"]
    assert command[command.index("--target") + 1] == "/t"
    assert command[command.index("--index-url") + 1] == "https://index.example/simple"
    assert "--no-index" not in command and command[-1] == "x==1"


_DEVICE = r"""
import sys
before = "torch" in sys.modules
bpy.ops.threediface.check_device()
import torch
expected = "cuda" if torch.cuda.is_available() else "mps" if torch.backends.mps.is_available() else "cpu"
emit({"before": before, "device": addon.app.dependencies.checked_compute_device().kind, "expected": expected})
"""


def test_check_device_names_the_device_torch_would_use():
    outcome = run_in_blender(_DEVICE)
    assert outcome["before"] is False
    assert outcome["device"] == outcome["expected"]


_THREADS = r"""
import torch
prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
registry = addon.app.models_folder
model = registry.find_model("default")
torch.set_num_threads(2)
out = {"default_pref": prefs.cpu_threads}
registry.load(model)
out["after_default"] = torch.get_num_threads()
prefs.cpu_threads = 3
registry.load(model)  # cached: the setting still applies
out["after_three"] = torch.get_num_threads()
prefs.cpu_threads = 0
registry.load(model)
out["after_zero"] = torch.get_num_threads()
emit(out)
"""


def test_the_cpu_threads_preference_sets_torchs_threads_when_a_model_loads():
    out = run_in_blender(_THREADS)
    assert out == {"default_pref": 1, "after_default": 1, "after_three": 3, "after_zero": 3}


_CLI = r"""
import contextlib, io
cli = addon.batch_command

def run(argv):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        status = cli.main(argv)
    return [status, out.getvalue()]

def probe_registration():
    # Blender warns about a duplicate id only while the extension's command is registered.
    bpy.utils.unregister_cli_command(bpy.utils.register_cli_command(cli.COMMAND_ID, lambda args: 0))

probe_registration()
bpy.ops.preferences.addon_disable(module=ADDON_MODULE)
probe_registration()
bpy.ops.preferences.addon_enable(module=ADDON_MODULE)
emit({"usage": run([]), "help": run(["--help"]), "unknown": run(["frobnicate"]),
      "deps": run(["deps"]), "deps_help": run(["deps", "--help"])})
"""


def test_batch_command_is_registered_and_lists_its_sub_commands():
    run = run_blender_snippet(_CLI)
    output = run.stdout + run.stderr
    assert output.count('registered duplicate command "threediface"') == 1
    outcome = run.result
    status, usage = outcome["usage"]
    assert status == 1 and "blender --command threediface" in usage and "deps" in usage
    assert outcome["help"][0] == 0
    status, text = outcome["unknown"]
    assert status == 1 and "unknown command 'frobnicate'" in text
    status, report = outcome["deps"]
    assert status == 0  # this environment has every dependency
    for name in ("torch", "soundfile", "soxr", "safetensors", "site-packages"):
        assert name in report
    assert outcome["deps_help"][0] == 0 and "--wheels" in outcome["deps_help"][1]


_RETIRED = r"""
import json, os
registry, users = addon.app.models_folder, addon.app.user_models
settings = bpy.context.scene.threediface
mine = registry.user_models_folder() / "emotion"  # an animator's own folder of that name
os.makedirs(mine, exist_ok=True)
default_card = registry.find_model("default").folder / "card.json"
(mine / "card.json").write_text(default_card.read_text())
settings.model_id = "emotion"  # what a scene saved with the former bundled emotion model holds
out = {"resolved": str(registry.find_model("emotion").folder), "default": str(registry.find_model("default").folder),
       "shown": settings.model, "listed": [m.id for m in registry.installed_models()],
       "new_folder": users.new_model_folder("emotion").name}
try:
    users.user_model_folder("emotion")
    out["delete"] = "allowed"
except addon.app.UserError as error:
    out["delete"] = str(error)
emit(out)
"""


def test_a_scene_saved_with_the_former_emotion_model_generates_with_the_default():
    out = run_in_blender(_RETIRED)
    assert out["resolved"] == out["default"] and out["shown"] == "default"
    assert out["listed"].count("default") == 1 and "emotion" not in out["listed"]  # shadowed, as bundled ids are
    assert out["new_folder"] == "emotion 2"  # Learn Style never writes a folder a retired id would shadow
    assert "not the default model" in out["delete"]
