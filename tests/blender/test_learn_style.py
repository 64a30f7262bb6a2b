"""Learn Style in a sandboxed Blender: the demo head's animated take + a sound strip -> a personalised
model in the user folder that the model list shows; bad inputs; cancel; rename and delete; the
saved model reloads in a new Blender process and generates takes."""
from pathlib import Path

import numpy as np
import pytest

from snippets import COMMON_PRELUDE, run_snippet, save_tiny_model

pytestmark = pytest.mark.blender

SECONDS = 34.0  # audio; the animation covers frames 1-816 at 24 fps (34 s)


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    pytest.importorskip("torch")
    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny", styles=("voiceA", "voiceB"))


@pytest.fixture(scope="module")
def speech(tmp_path_factory) -> Path:
    """Tone bursts: two syllables a second."""
    import soundfile

    t = np.arange(int(SECONDS * 16000)) / 16000.0
    wave = 0.4 * np.sin(2 * np.pi * 220 * t) * (np.sin(2 * np.pi * 2.0 * t) > 0)
    path = tmp_path_factory.mktemp("speech") / "speech.wav"
    soundfile.write(path, wave.astype(np.float32), 16000)
    return path


_PRELUDE = COMMON_PRELUDE + r"""
import json
learn = addon.app.learn_style

def fresh_scene():
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, 816
    scene.threediface.model_id, scene.threediface.steps, scene.threediface.takes = "tiny", 3, 1
    bpy.ops.threediface.add_demo_head()
    head = bpy.data.objects["3DiFACE_DemoHead"]
    scene.threediface.character = head
    return scene, head
"""

_LEARN = r"""
scene, head = fresh_scene()
out = {}
out["no_audio"] = call(bpy.ops.threediface.learn_style)
call(bpy.ops.threediface.add_sound_strip, filepath=SPEECH, frame_start=1)
out["not_animated"] = call(bpy.ops.threediface.learn_style)

# The character's own animation: a take with a wide jaw on every syllable and a broad smile.
layout = addon.app.models_folder.find_model("tiny").layout
binding = addon.bridge.binding.bind_character(head, layout)
t = np.arange(816) / 24.0
face = np.zeros((816, len(layout.face)), np.float32)
face[:, layout.face.index("jawOpen")] = 0.7 * (np.sin(2 * np.pi * 2.0 * t) > 0)
face[:, layout.face.index("mouthSmile_L")] = face[:, layout.face.index("mouthSmile_R")] = 0.5
motion = addon.engine.core.motion.Motion(24.0, face, np.zeros((816, 3), np.float32))
addon.bridge.takes.write_take(binding, motion, 1, "Animator take", {})

scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, 1, 240
out["too_short"] = call(bpy.ops.threediface.learn_style)
scene.use_preview_range = False

# A character with other shape keys than the model's.
bpy.ops.mesh.primitive_cube_add()
cube = bpy.context.active_object
for name in ("Basis", "jawOpen", "Grin", "Frown"):
    cube.shape_key_add(name=name)
scene.threediface.character = cube
out["mismatch"] = call(bpy.ops.threediface.learn_style)
scene.threediface.character = head

# Cancel: a session stepped a little and closed leaves nothing behind.
before = sorted(p.name for p in addon.app.models_folder.user_models_folder().iterdir())
session = learn.start_session(learn.make_plan(bpy.context, "Cancelled", "DEFAULT", 50))
session.advance(0.0); session.advance(0.0); session.advance(0.0)
out["cancel_running"] = learn._running is session and not session.done
session.close()
out["cancel_left"] = [sorted(p.name for p in addon.app.models_folder.user_models_folder().iterdir()) == before,
                      learn._running is None]

out["learn"] = call(bpy.ops.threediface.learn_style, style_name="Bob's Style", params="style_out", steps=4)
out["chosen"] = scene.threediface.model_id
out["listed"] = [m.name for m in addon.app.models_folder.installed_models()]
folder = addon.app.models_folder.user_models_folder() / out["chosen"]
card = json.loads((folder / "card.json").read_text())
out["card"] = {"name": card["name"], "styles": card["styles"], "default_style": card["default_style"],
               "base": card["base_model"]["styles"], "frames": card["personalisation"]["frames"],
               "reference_s": card["personalisation"]["reference_s"], "steps": card["personalisation"]["steps_done"],
               "params": card["personalisation"]["config"]["params"]}
shutil.copytree(folder, OUT_DIR)

from layout_probe import RecordingLayout
from types import SimpleNamespace
layout = RecordingLayout()
addon.panels.style_panel.THREEDIFACE_PT_style.draw(SimpleNamespace(layout=layout), bpy.context)
out["panel"] = {"texts": layout.texts, "operators": layout.operators}

out["rename_default"] = call(bpy.ops.threediface.rename_model, model_id="default", new_name="x")
out["rename"] = call(bpy.ops.threediface.rename_model, new_name="Bobby")
out["after_rename"] = [scene.threediface.model_id, addon.app.models_folder.find_model("Bobby").name]
out["delete"] = call(bpy.ops.threediface.delete_model, model_id="Bobby")
out["after_delete"] = [scene.threediface.model_id, [m.id for m in addon.app.models_folder.installed_models()]]
emit(out)
"""

_REUSE = r"""
shutil.copytree(SAVED, addon.app.models_folder.user_models_folder() / "Bob")
scene, head = fresh_scene()
call(bpy.ops.threediface.add_sound_strip, filepath=SPEECH, frame_start=1)
scene.frame_end = 96
scene.threediface.model_id = "Bob"
out = {"listed": [m.id for m in addon.app.models_folder.installed_models()]}
out["generate"] = call(bpy.ops.threediface.generate)
takes = addon.bridge.takes.list_takes(head.data.shape_keys)
out["takes"] = [addon.bridge.takes.take_metadata(a)["model"] for a in takes]
model = addon.app.models_folder.load(addon.app.models_folder.find_model("Bob"))
out["styles"] = [model.default_style, len(model.styles)]
emit(out)
"""


def _blender(code: str, tiny_model: Path, speech: Path, **names):
    return run_snippet(_PRELUDE, code, tiny_model, timeout=240, SPEECH=str(speech), **names).result


def test_learn_style_saves_a_listed_model_that_reloads_in_a_new_blender(tiny_model, speech, tmp_path):
    saved = tmp_path / "saved"
    out = _blender(_LEARN, tiny_model, speech, OUT_DIR=str(saved))
    assert out["no_audio"][0] == ["ERROR"] and "sound strip" in out["no_audio"][1]
    assert out["not_animated"][0] == ["ERROR"] and "is not animated" in out["not_animated"][1]
    assert out["too_short"][0] == ["ERROR"] and "at least 30 s" in out["too_short"][1] and "10.0 s" in out["too_short"][1]
    assert out["mismatch"][0] == ["ERROR"] and "do not match" in out["mismatch"][1]
    assert out["cancel_running"] and out["cancel_left"] == [True, True]

    assert out["learn"] == [["FINISHED"], ""]
    assert out["chosen"] == "Bob_s Style" and "Bob's Style" in out["listed"]
    card = out["card"]
    assert card["name"] == "Bob's Style" and card["styles"] == ["voiceA", "voiceB", "Bob's Style"]
    assert card["default_style"] == "Bob's Style" and card["base"] == ["voiceA", "voiceB"]
    assert card["frames"] == [1, 816] and card["steps"] <= 4 and card["params"] == "style_out"
    assert card["reference_s"]["train"] + card["reference_s"]["val"] == pytest.approx(34.0, abs=0.05)

    assert out["panel"]["operators"] == ["threediface.learn_style", "threediface.rename_model",
                                         "threediface.delete_model"]
    assert "Bob's Style" in out["panel"]["texts"] and "From frames 1-816 (at least 30 s with audio)" in out["panel"]["texts"]

    assert out["rename_default"][0] == ["ERROR"] and "not the default model" in out["rename_default"][1]
    assert out["rename"] == [["FINISHED"], ""] and out["after_rename"] == ["Bobby", "Bobby"]
    # Deleting the personalised model leaves the bundled models and the test's own model.
    assert out["delete"] == [["FINISHED"], ""] and out["after_delete"][0] == "default"
    assert sorted(out["after_delete"][1]) == ["default", "speech", "tiny"]

    again = _blender(_REUSE, tiny_model, speech, SAVED=str(saved))
    assert "Bob" in again["listed"]
    assert again["generate"] == [["FINISHED"], ""] and again["takes"] == ["Bob"]
    assert again["styles"] == ["Bob's Style", 3]
