"""Property-based tests (hypothesis) of the editing promises, in one sandboxed Blender.

Hypothesis drives the examples inside a single Blender process (one start-up for all of them).
Each example draws a frame rate, a scene start frame, a speech clip (length, sample rate, where
its strip starts), the neck bone's rotation mode, settings, the animator's keys on the take and
a range to regenerate (given as operator arguments, the Range fields or the preview range), and
checks:
- a Generate or Regenerate Range cancelled at a random step leaves the scene and the .blend on
  disk exactly as they were;
- takes are finite and cover the clip; the animator's own actions are never modified;
- Ctrl+Z after Generate and after Regenerate Range restores the previous state exactly;
- frames outside the regenerated range are identical to the source take, and every key of the
  animator's inside it is met exactly (as stored), in every new take.
"""
import pytest

from robustness_support import blender
from snippets import save_tiny_model

pytestmark = pytest.mark.blender

EXAMPLES = 40

_PROPERTIES = r"""
import traceback
import soundfile
from hypothesis import HealthCheck, Phase, given, note, settings, strategies as st

gen = addon.app.generate
ARKIT = list(addon.engine.core.channels.ARKIT_SPEECH_CHANNELS)
ROTATION = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
BASE = FOLDER + "/base.blend"

# The animator's file before 3DiFACE: the demo head with a face action and a body action.
scene = fresh_scene()
head, rig = add_head()
blocks = head.data.shape_keys.key_blocks
for frame, value in ((1, 0.2), (40, 0.7)):
    blocks["browInnerUp"].value = value
    blocks["browInnerUp"].keyframe_insert("value", frame=frame)
    blocks["cheekPuff"].value = 1 - value
    blocks["cheekPuff"].keyframe_insert("value", frame=frame)
head.data.shape_keys.animation_data.action.name = "Animator Face"
rig.pose.bones["head"].rotation_mode = "XYZ"
for frame, angle in ((1, 0.0), (30, 0.25)):
    rig.pose.bones["head"].rotation_euler = (angle, 0.0, -angle)
    rig.pose.bones["head"].keyframe_insert("rotation_euler", frame=frame)
rig.animation_data.action.name = "Animator Body"
bpy.ops.wm.save_as_mainfile(filepath=BASE)
OWN = ("Animator Face", "Animator Body")

def objects():
    return bpy.data.objects["3DiFACE_DemoHead"], bpy.data.objects["3DiFACE_DemoHead_Rig"]

def own_actions():
    # Their content; a take that replaces one gives it a fake user (kept on save) on purpose.
    return {name: {k: v for k, v in action_fingerprint(bpy.data.actions[name]).items() if k != "fake_user"}
            for name in OWN}

def own_actions_kept():
    return all(bpy.data.actions[name].use_fake_user or bpy.data.actions[name].users for name in OWN)

def cancel_at(mode, step, path):
    # What ESC or the Cancel button does after `step` timer ticks: the file must be as it was.
    before, disk = fingerprint(), file_state(path)
    session = gen.start_session(gen.make_plan(bpy.context, mode))
    for _ in range(step):
        session.advance(0.0)
    session.close()
    after = fingerprint()
    assert after == before, f"cancelling {mode} after {step} steps: " + fingerprint_diff(before, after)
    assert file_state(path) == disk and gen.running_session() is None

def new_takes(operator, before, **kwargs):
    assert operator('EXEC_DEFAULT', True, **kwargs) == {"FINISHED"}
    return [a.name for a in bpy.data.actions if bridge_takes.is_take(a) and a.name not in before]

def value_at(action_curves, target, frame):
    frames, values, _ = action_curves[target]
    return float(values[frames == frame][0])

examples = []

@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
@given(st.data())
def editing_promises(data):
    fps = data.draw(st.one_of(st.sampled_from([23.976, 24, 25, 29.97, 30, 50, 60]), st.integers(12, 120)), label="fps")
    bpy.ops.wm.open_mainfile(filepath=BASE)
    scene = bpy.context.scene
    set_fps(fps)
    scene.frame_start = data.draw(st.integers(-20, 40), label="frame_start")
    scene.frame_end = scene.frame_start + 400
    settings_ = scene.threediface
    settings_.model_id, settings_.character = "tiny", bpy.data.objects["3DiFACE_DemoHead"]
    settings_.takes = data.draw(st.integers(1, 2), label="takes")
    settings_.steps = data.draw(st.integers(1, 3), label="steps")
    settings_.seed = data.draw(st.integers(0, 2**31 - 3), label="seed")
    settings_.guidance = data.draw(st.floats(0.0, 2.0), label="guidance")
    mode = data.draw(st.sampled_from(["QUATERNION", "XYZ", "ZXY", "YXZ", "AXIS_ANGLE"]), label="neck_mode")
    head, rig = objects()
    rig.pose.bones["neck"].rotation_mode = mode
    seconds = data.draw(st.floats(0.3, 2.5), label="seconds")
    rate = data.draw(st.sampled_from([8000, 16000, 22050, 44100, 48000]), label="rate")
    clip = write_wav(f"{FOLDER}/clip{len(examples)}.wav", seconds, rate=rate, seed=len(examples))
    strip_start = scene.frame_start + data.draw(st.integers(0, 15), label="strip_offset")
    assert bpy.ops.threediface.add_sound_strip(filepath=clip, frame_start=strip_start) == {"FINISHED"}
    path = f"{FOLDER}/example.blend"
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.ed.undo_push(message="set up")
    own = own_actions()

    cancel_at("generate", data.draw(st.integers(0, settings_.steps + 1), label="cancel_generate_at"), path)
    before_generate = fingerprint()
    takes = new_takes(bpy.ops.threediface.generate, set())
    assert len(takes) == settings_.takes
    source = bpy.data.actions[takes[0]]
    source_curves = curves(source)
    frames = source_curves[("KEY", JAW, 0)][0]
    first, last = int(frames[0]), int(frames[-1])
    assert all(np.isfinite(values).all() for name in takes for _, values, _ in curves(bpy.data.actions[name]).values())
    assert first >= strip_start and abs(len(frames) - seconds * scene.render.fps / scene.render.fps_base) <= 1.5
    assert own_actions() == own and own_actions_kept(), "Generate modified an action of the animator's"
    bpy.ops.ed.undo()
    after_undo = fingerprint()
    assert after_undo == before_generate, "undoing Generate: " + fingerprint_diff(before_generate, after_undo)
    takes = new_takes(bpy.ops.threediface.generate, set())
    scene = bpy.context.scene  # undo replaced every datablock: fresh references
    settings_ = scene.threediface
    head, rig = objects()
    neck = rig.pose.bones["neck"]
    prop = ROTATION.get(mode, "rotation_euler")

    # The animator keys the active take: shape keys one by one, the neck as a whole rotation.
    keyed = []
    for _ in range(data.draw(st.integers(0, 6), label="face_keys")):
        name = data.draw(st.sampled_from(ARKIT), label="channel")
        frame = data.draw(st.integers(first, last), label="frame")
        block = head.data.shape_keys.key_blocks[name]
        block.value = data.draw(st.floats(-0.5, 1.5), label="value")
        block.keyframe_insert("value", frame=frame)
        keyed.append((("KEY", fcurve_io.shape_key_data_path(name), 0), frame))
    for _ in range(data.draw(st.integers(0, 3), label="neck_keys")):
        frame = data.draw(st.integers(first, last), label="neck_frame")
        angles = [data.draw(st.floats(-0.4, 0.4), label="angle") for _ in range(3)]
        if prop == "rotation_quaternion":
            neck.rotation_quaternion = addon.bridge.rotations.axis_angle_to_mode(np.array([angles]), "QUATERNION")[0]
        elif prop == "rotation_axis_angle":
            neck.rotation_axis_angle = (angles[0], 0.3, 1.0 + angles[1], angles[2])
        else:
            neck.rotation_euler = angles
        neck.keyframe_insert(prop, frame=frame)
        width = len(getattr(neck, prop))
        keyed += [(("OBJECT", fcurve_io.pose_bone_data_path("neck", prop), i), frame) for i in range(width)]
    a = data.draw(st.integers(first - 3, last), label="range_start")
    b = data.draw(st.integers(max(a, first), last + 3), label="range_end")
    how = data.draw(st.sampled_from(["operator", "fields", "preview"]), label="range_given_as")
    kwargs = {"range_start": a, "range_end": b} if how == "operator" else {}
    if how == "fields":
        settings_.range_start, settings_.range_end = a, b
    elif how == "preview":
        scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end = True, a, b
        a, b = scene.frame_preview_start, scene.frame_preview_end  # as Blender keeps them
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.ed.undo_push(message="animator keys")
    note(f"range {a}-{b} of take frames {first}-{last}, keys {keyed}")
    source = bpy.data.actions[takes[0]]
    source_curves = curves(source)
    source_print = action_fingerprint(source)
    cancel_at("regenerate", data.draw(st.integers(0, settings_.steps + 1), label="cancel_regenerate_at"), path)
    before_regenerate = fingerprint()

    regenerated = new_takes(bpy.ops.threediface.regenerate_range, set(takes) | set(OWN), **kwargs)
    assert len(regenerated) == settings_.takes
    for name in regenerated:
        new = curves(bpy.data.actions[name])
        assert sorted(new) == sorted(source_curves), "a regenerated take lost or gained curves"
        for target, (old_frames, old_values, _) in source_curves.items():
            new_frames, new_values, _ = new[target]
            assert np.array_equal(old_frames, new_frames)
            assert np.isfinite(new_values).all()
            outside = (old_frames < a) | (old_frames > b)
            assert np.array_equal(old_values[outside], new_values[outside]), f"{target} changed outside {a}-{b}"
        for target, frame in keyed:
            assert value_at(new, target, frame) == value_at(source_curves, target, frame), f"key {target} at {frame} missed"
    assert action_fingerprint(bpy.data.actions[takes[0]]) == source_print, "the source take was modified"
    assert own_actions() == own and own_actions_kept(), "Regenerate Range modified an action of the animator's"
    bpy.ops.ed.undo()
    after_undo = fingerprint()
    assert after_undo == before_regenerate, "undoing Regenerate Range: " + fingerprint_diff(before_regenerate, after_undo)
    examples.append({"fps": fps, "mode": mode, "keys": len(keyed), "range": how, "frames": last - first + 1})

failure = None
try:
    editing_promises()
except Exception:
    failure = traceback.format_exc()[-6000:]
emit({"examples": examples, "failure": failure})
"""


def test_cancel_undo_range_and_keys_hold_over_random_edits(tmp_path):
    tiny = save_tiny_model(tmp_path / "tiny")
    out = blender(_PROPERTIES, tiny, timeout=500, FOLDER=str(tmp_path), EXAMPLES=EXAMPLES)
    assert out["failure"] is None, out["failure"]
    assert len(out["examples"]) == EXAMPLES
    drawn = out["examples"]
    # The examples really vary what matters.
    assert len({e["fps"] for e in drawn}) >= 5 and len({e["mode"] for e in drawn}) >= 3
    assert {e["range"] for e in drawn} == {"operator", "fields", "preview"}
    assert sum(e["keys"] > 0 for e in drawn) >= EXAMPLES // 2
