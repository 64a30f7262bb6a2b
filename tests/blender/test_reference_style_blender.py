"""Style from Reference through the installed extension: the Model section's option with a take
imported from a file as the reference, Regenerate Range with it, a refused reference, and the
batch command's --reference flags. The shipped default model animates the demo head to the demo
clip at 30 fps; the reference is a held-out clip's animation smiling 0.3 more and opening the jaw
1.6 times wider (an ARKit take JSON)."""
from pathlib import Path

import numpy as np
import pytest

from snippets import DEMO_CLIP, SCENE_PRELUDE, run_snippet

pytestmark = pytest.mark.blender
ROOT = Path(__file__).resolve().parents[2]

_CODE = SCENE_PRELUDE + r"""
from layout_probe import RecordingLayout
SMILE = fcurve_io.shape_key_data_path("mouthSmile_L")
JAW = fcurve_io.shape_key_data_path("jawOpen")
scene = fresh_scene(fps=30)
settings = scene.threediface
settings.model_id, settings.steps, settings.takes, settings.seed = "default", 10, 1, 0
head, rig = add_head()
settings.character = head
assert call(bpy.ops.threediface.add_sound_strip, filepath=CLIP, frame_start=1)[0] == ["FINISHED"]
out = {}

def generate():
    status = call(bpy.ops.threediface.generate)
    assert status[0] == ["FINISHED"], status
    return bpy.data.actions[takes_of(head)[-1]]

def record(action, *names):
    r = addon.app.takes.take_record(action)
    return [getattr(r, n) for n in names]

own = generate()
assert call(bpy.ops.threediface.import_take_file, filepath=REFERENCE)[0] == ["FINISHED"]
reference = bpy.data.actions[takes_of(head)[-1]]
settings.reference_style, settings.reference_source, settings.reference_action = True, 'ACTION', reference
styled = generate()
c_own, c_styled, c_ref = curves(own), curves(styled), curves(reference)
out["smile"] = [float(c[("KEY", SMILE, 0)][1].mean()) for c in (c_own, c_styled, c_ref)]
out["jaw_spread"] = [float(c[("KEY", JAW, 0)][1].std()) for c in (c_own, c_styled, c_ref)]
out["record"] = record(styled, "reference", "reference_strength")
out["own_record"] = record(own, "reference")

# Regenerate frames 40-80 of the styled take around a jawOpen key, with the reference on.
key = head.data.shape_keys
key.key_blocks["jawOpen"].value = 0.7
key.key_blocks["jawOpen"].keyframe_insert("value", frame=60)
before = curves(styled)
settings.range_start, settings.range_end = 40, 80
assert call(bpy.ops.threediface.regenerate_range)[0] == ["FINISHED"]
after = curves(bpy.data.actions[takes_of(head)[-1]])
out["outside_equal"] = unchanged_outside(before, after, 40, 80)
frames, values, _ = after[("KEY", JAW, 0)]
out["key"] = float(values[frames == 60][0])

# Too short a reference: refused in one sentence, nothing written.
settings.reference_whole, settings.reference_first, settings.reference_last = False, 1, 30
n_takes = len(takes_of(head))
out["refused"] = call(bpy.ops.threediface.generate)
settings.reference_first, settings.reference_last = 500, 700
out["outside"] = call(bpy.ops.threediface.generate)
out["takes_after_refusal"] = len(takes_of(head)) - n_takes
settings.reference_whole = True

layout = RecordingLayout()
addon.panels.model_panel.THREEDIFACE_PT_model.draw(SimpleNamespace(layout=layout), bpy.context)
out["panel"] = layout.props
layout = RecordingLayout()
addon.panels.takes_panel.THREEDIFACE_PT_takes.draw(SimpleNamespace(layout=layout), bpy.context)
out["rows"] = layout.texts

# The batch command: --reference FILE --reference-frames A B turn the option on with that file.
settings.reference_style = False
bpy.ops.wm.save_as_mainfile(filepath=f"{FOLDER}/in.blend")
out["batch"] = run_batch(["generate", "--blend", f"{FOLDER}/in.blend", "--out", f"{FOLDER}/out.blend",
                    "--reference", REFERENCE, "--reference-frames", "0", "120", "--reference-strength", "0.8"])
out["batch_bad"] = run_batch(["generate", "--blend", f"{FOLDER}/in.blend", "--out", f"{FOLDER}/bad.blend",
                        "--reference", REFERENCE, "--reference-frames", "0", "20"])
bpy.ops.wm.open_mainfile(filepath=f"{FOLDER}/out.blend")
head = bpy.data.objects["3DiFACE_DemoHead"]
latest = bpy.data.actions[takes_of(head)[-1]]
s = bpy.context.scene.threediface
out["batch_settings"] = [s.reference_style, s.reference_source, s.reference_whole, s.reference_first,
                         s.reference_last, round(s.reference_strength, 6)]
out["batch_record"] = record(latest, "reference", "reference_strength", "reference_seconds")
emit(out)
"""


def _reference_file(folder: Path) -> Path:
    from engine.core.motion import Motion
    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split
    from engine.rigs import livelink

    from tools.emotion_quality import corpus_face_on

    layout = load_model(ROOT / "assets" / "models" / "default").layout
    clips = load_split(ROOT / "tests" / "data" / "heldout", "test")[:2]
    # The corpus's speech channels on the model's layout (its emotion shapes at 0, still).
    face = corpus_face_on(np.concatenate([c.face for c in clips]), layout.face)
    face[:, layout.face.index("jawOpen")] *= 1.6
    for name in ("mouthSmile_L", "mouthSmile_R"):
        face[:, layout.face.index(name)] += 0.3
    motion = Motion(30.0, np.clip(face, 0, 1), np.concatenate([c.head for c in clips]))
    return livelink.write_take_json(folder / "reference.json", livelink.take_from_motion(motion, layout))


@pytest.fixture(scope="module")
def styled(tmp_path_factory):
    pytest.importorskip("torch")
    folder = tmp_path_factory.mktemp("reference")
    reference = _reference_file(folder)
    return run_snippet("", _CODE, None, timeout=900, CLIP=str(DEMO_CLIP), REFERENCE=str(reference),
                       FOLDER=str(folder)).result


def test_the_take_takes_the_references_smile_and_jaw(styled):
    own, with_reference, reference = styled["smile"]
    assert with_reference > own + 0.5 * (reference - own), styled["smile"]
    own, with_reference, reference = styled["jaw_spread"]
    assert abs(with_reference - reference) < abs(own - reference), styled["jaw_spread"]
    assert styled["record"][0].startswith("action '") and styled["record"][1] == 1.0
    assert styled["own_record"] == [""]


def test_regenerating_with_a_reference_keeps_keys_and_outside_frames(styled):
    assert styled["outside_equal"] and styled["key"] == pytest.approx(0.7, abs=1e-6)


def test_a_short_reference_or_frames_outside_the_keys_are_refused_and_nothing_is_written(styled):
    status, message = styled["refused"]
    assert status == ["ERROR"] and "needs 3 to 300 s of animation; this one holds 1.0 s" in message, styled["refused"]
    status, message = styled["outside"]
    assert status == ["ERROR"] and "frames 500-700 lie outside the keys of" in message, styled["outside"]
    assert styled["takes_after_refusal"] == 0


def test_the_panel_draws_the_reference_settings_and_the_takes_list_names_the_style(styled):
    assert {"reference_style", "reference_source", "reference_action", "reference_whole", "reference_first",
            "reference_last", "reference_strength"} <= set(styled["panel"])
    assert "seed 0, guidance 1, reference style" in styled["rows"] and "seed 0, guidance 1" in styled["rows"]


def test_the_batch_command_passes_the_reference_file_and_refuses_a_short_one(styled):
    status, text = styled["batch"]
    assert status == 0, text
    assert styled["batch_settings"] == [True, "FILE", False, 0, 120, 0.8]
    source, strength, seconds = styled["batch_record"]
    assert source.startswith("file '") and source.endswith("rows 0-120") and strength == pytest.approx(0.8)
    assert seconds == pytest.approx(121 / 30, abs=1e-3)
    status, text = styled["batch_bad"]
    assert status != 0 and "needs 3 to 300 s of animation; this one holds 0.7 s" in text, text
