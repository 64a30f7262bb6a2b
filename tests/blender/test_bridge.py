"""The bpy bridge: binding, writing takes, reading animation and constraints, sound strips.

Runs in-process with the bpy module (Blender 5.0 in .venv, 4.5 in .venv45). The bridge uses
relative imports to reach the engine, so the repository root is imported as the package
`threediface` (the extension id) without running its register() code.
"""
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
import mathutils  # noqa: E402  (comes with bpy)

pytestmark = pytest.mark.blender

from in_process import REPO_ROOT  # noqa: E402  (the repository root as the package `threediface`)

from threediface.bridge import audio_strip, fcurve_io, rotations  # noqa: E402
from threediface.bridge.binding import bind_character  # noqa: E402
from threediface.engine.rigs.names import normalized_channel_name  # noqa: E402
from threediface.bridge.read import read_constraints, read_motion  # noqa: E402
from threediface.bridge.takes import (  # noqa: E402
    activate_take,
    active_take,
    delete_take,
    is_take,
    list_takes,
    rename_take,
    take_metadata,
    write_take,
)
from threediface.engine.core.channels import ARKIT_LAYOUT, ARKIT_SPEECH_CHANNELS  # noqa: E402
from threediface.engine.core.errors import UserError  # noqa: E402
from threediface.engine.core.motion import Motion  # noqa: E402

JAW = ARKIT_SPEECH_CHANNELS.index("jawOpen")
SMILE_L = ARKIT_SPEECH_CHANNELS.index("mouthSmile_L")


@pytest.fixture(autouse=True)
def empty_file():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def make_mesh(name, key_names):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)], [], [(0, 1, 3, 2)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if key_names:
        obj.shape_key_add(name="Basis")
        for key_name in key_names:
            obj.shape_key_add(name=key_name)
    return obj


def make_rig(name, bone_names=("spine", "neck", "head"), rotation_mode="QUATERNION"):
    armature = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    bpy.context.scene.collection.objects.link(armature)
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i, bone_name in enumerate(bone_names):
        bone = armature.data.edit_bones.new(bone_name)
        bone.head, bone.tail = (0, 0, i * 0.2), (0, 0, i * 0.2 + 0.2)
        bone.parent = parent
        parent = bone
    bpy.ops.object.mode_set(mode="OBJECT")
    for bone in armature.pose.bones:
        bone.rotation_mode = rotation_mode
    return armature


def make_character(rotation_mode="QUATERNION", extra_keys=("customBrow",)):
    """The demo-like character: all ARKit speech keys, one unbound key, a rig with a neck."""
    mesh = make_mesh("Face", ARKIT_SPEECH_CHANNELS + tuple(extra_keys))
    rig = make_rig("Rig", rotation_mode=rotation_mode)
    modifier = mesh.modifiers.new("Armature", "ARMATURE")
    modifier.object = rig
    return mesh, rig


def set_fps(fps):
    render = bpy.context.scene.render
    if float(fps).is_integer():
        render.fps, render.fps_base = int(fps), 1.0
    else:  # 29.97 is stored as 30 / 1.001, as Blender's frame-rate presets do
        render.fps, render.fps_base = round(fps), round(fps) / fps


def random_motion(n_frames, fps, seed=0, low=0.0, high=1.0):
    rng = np.random.default_rng(seed)
    face = rng.uniform(low, high, (n_frames, len(ARKIT_SPEECH_CHANNELS))).astype(np.float32)
    head = (rng.normal(size=(n_frames, 3)) * 0.3).astype(np.float32)
    return Motion(fps=fps, face=face, head=head)


def channelbag(action, id_type):
    slot = next(s for s in action.slots if s.target_id_type == id_type)
    return action.layers[0].strips[0].channelbag(slot)


def curve_snapshot(action):
    """Every key field of every curve in every slot, to prove an action was not modified."""
    snapshot = {}
    for slot in action.slots:
        for fcurve in action.layers[0].strips[0].channelbag(slot).fcurves:
            fields = tuple(fcurve_io.key_field(fcurve, name, dtype, width).tobytes() for name, dtype, width in fcurve_io._KEY_FIELDS)
            snapshot[(slot.identifier, fcurve.data_path, fcurve.array_index)] = fields
    return snapshot


def make_animator_action(mesh, rig):
    """An action as an animator would make it: keys on a bound and an unbound shape key, body bones."""
    block = mesh.data.shape_keys.key_blocks
    for frame, value in ((1, 0.2), (10, 0.9), (20, 0.1)):
        block["jawOpen"].value = value
        block["jawOpen"].keyframe_insert("value", frame=frame)
        block["customBrow"].value = value / 2
        block["customBrow"].keyframe_insert("value", frame=frame)
    for frame, angle in ((1, 0.0), (15, 0.4)):
        for bone_name in ("spine", "neck"):
            bone = rig.pose.bones[bone_name]
            bone.rotation_quaternion = mathutils.Quaternion((1, 0, 0), angle)
            bone.keyframe_insert("rotation_quaternion", frame=frame)
    spine_curve = channelbag(rig.animation_data.action, "OBJECT").fcurves.find('pose.bones["spine"].rotation_quaternion', index=1)
    spine_curve.modifiers.new("NOISE").strength = 0.3
    return mesh.data.shape_keys.animation_data.action, rig.animation_data.action


# --- Binding ---------------------------------------------------------------------------------


def test_importing_the_bridge_does_not_import_torch():
    import subprocess

    script = (
        f"import sys; sys.path.insert(0, {str(REPO_ROOT / 'tests')!r}); import in_process; "
        "import threediface.bridge.takes, threediface.bridge.read, threediface.bridge.audio_strip; "
        "print('torch' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "False"


def test_keyframe_enum_integers_match_blender_names():
    mesh = make_mesh("Face", ["jawOpen"])
    block = mesh.data.shape_keys.key_blocks["jawOpen"]
    block.keyframe_insert("value", frame=1)
    fcurve = mesh.data.shape_keys.animation_data.action.layers[0].strips[0].channelbags[0].fcurves[0]
    key = fcurve.keyframe_points[0]
    for prop, name, expected in (
        ("type", "GENERATED", fcurve_io.KEY_TYPE_GENERATED),
        ("type", "KEYFRAME", fcurve_io.KEY_TYPE_KEYFRAME),
        ("interpolation", "BEZIER", fcurve_io.INTERPOLATION_BEZIER),
        ("handle_left_type", "AUTO_CLAMPED", fcurve_io.HANDLE_AUTO_CLAMPED),
    ):
        setattr(key, prop, name)
        assert fcurve_io.key_field(fcurve, prop, np.int32)[0] == expected, (prop, name)


def test_binding_maps_arkit_names_and_common_variants():
    odd_names = [
        "blendShape1.jawOpen",  # Maya namespace
        "A25_Mouth_Close",  # Character Creator numbering
        "MOUTHFUNNEL",  # case
        "mouthSmileLeft",  # ARKit's own Left/Right spelling
        "MouthSmile.R",
        "head:mouthPucker",
        "eyeBlinkL",
        "eye_blink_r",
        "mouthRollUpper",
        "chinCleft",  # must not be read as "chinC" + Left
    ]
    mesh = make_mesh("Odd", odd_names)
    binding = bind_character(mesh, ARKIT_LAYOUT)
    targets = dict(zip(ARKIT_LAYOUT.face, binding.face_targets))
    assert targets["jawOpen"] == "blendShape1.jawOpen"
    assert targets["mouthClose"] == "A25_Mouth_Close"
    assert targets["mouthFunnel"] == "MOUTHFUNNEL"
    assert targets["mouthSmile_L"] == "mouthSmileLeft"
    assert targets["mouthSmile_R"] == "MouthSmile.R"
    assert targets["mouthPucker"] == "head:mouthPucker"
    assert targets["eyeBlink_L"] == "eyeBlinkL"
    assert targets["eyeBlink_R"] == "eye_blink_r"
    assert targets["mouthRollUpper"] == "mouthRollUpper"
    assert targets["mouthStretch_L"] is None
    assert normalized_channel_name("chinCleft") == "chincleft"
    assert len(binding.mapped) == 9 and "mouthStretch_L" in binding.missing
    assert "neck_rot_x" in binding.missing  # no armature at all
    report = binding.report()
    assert "9/27 channels mapped" in report and "mouthStretch_L" in report and "not found" in report


def test_exact_name_wins_over_a_variant():
    mesh = make_mesh("Face", ["JawOpen", "jawOpen"])
    assert bind_character(mesh, ARKIT_LAYOUT).face_targets[JAW] == "jawOpen"


@pytest.mark.parametrize("bone_name", ["neck", "mixamorig:Neck", "CC_Base_NeckTwist01", "neck_01", "NECK"])
def test_neck_bone_found_through_armature_modifier(bone_name):
    mesh = make_mesh("Face", ["jawOpen"])
    rig = make_rig("Rig", bone_names=("hips", "spine", bone_name, "head"), rotation_mode="XZY")
    mesh.modifiers.new("Armature", "ARMATURE").object = rig
    binding = bind_character(mesh, ARKIT_LAYOUT)
    assert (binding.armature_obj, binding.neck_bone, binding.rotation_mode) == (rig, bone_name, "XZY")
    assert binding.mapped == ["jawOpen", "neck_rot_x", "neck_rot_y", "neck_rot_z"]
    assert f"{bone_name} (XZY)" in binding.report()


def test_neck_bone_fallback_and_parent_armature():
    mesh = make_mesh("Face", ["jawOpen"])
    rig = make_rig("Rig", bone_names=("spine", "upper_neck_ctrl", "lower_neck_ctrl_child"))
    mesh.parent = rig
    binding = bind_character(mesh, ARKIT_LAYOUT)
    assert binding.armature_obj == rig and binding.neck_bone == "upper_neck_ctrl"
    assert bind_character(mesh, ARKIT_LAYOUT, neck_bone="spine").neck_bone == "spine"
    with pytest.raises(UserError):
        bind_character(mesh, ARKIT_LAYOUT, neck_bone="nope")


def test_binding_errors_are_one_sentence_user_errors(tmp_path):
    with pytest.raises(UserError, match="no shape keys"):
        bind_character(make_mesh("Plain", []), ARKIT_LAYOUT)
    with pytest.raises(UserError, match="None of the model's 24 channels"):
        bind_character(make_mesh("Other", ["Smile", "Frown"]), ARKIT_LAYOUT)

    make_character()
    library_file = tmp_path / "library.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(library_file))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(str(library_file), link=True) as (source, target):
        target.objects = ["Face"]
    linked = target.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    assert linked.library is not None
    with pytest.raises(UserError, match="linked from a library"):
        bind_character(linked, ARKIT_LAYOUT)


# --- Writing and reading takes ----------------------------------------------------------------


def test_sixty_second_take_is_written_fast_and_reads_back_exactly():
    mesh, rig = make_character()
    set_fps(30)
    motion = random_motion(60 * 30, 30.0)
    binding = bind_character(mesh, ARKIT_LAYOUT)

    started = time.perf_counter()
    take = write_take(binding, motion, 1, "Take 1", {"seed": 7, "guidance": 0.8, "model": "default"})
    write_seconds = time.perf_counter() - started
    started = time.perf_counter()
    back = read_motion(binding, 1, 1800)
    read_seconds = time.perf_counter() - started
    print(f"\nwrite 24 face + 4 neck curves x 1800 keys: {write_seconds:.3f} s, read back: {read_seconds:.3f} s")
    assert write_seconds < 0.5  # target 0.2 s; slack for a loaded test machine

    assert back.fps == 30.0 and back.face.dtype == np.float32
    np.testing.assert_array_equal(back.face, motion.face)
    np.testing.assert_allclose(back.head, motion.head, atol=2e-6)

    face_bag, head_bag = channelbag(take, "KEY"), channelbag(take, "OBJECT")
    assert len(face_bag.fcurves) == 24 and len(head_bag.fcurves) == 4
    for fcurve in list(face_bag.fcurves) + list(head_bag.fcurves):
        assert len(fcurve.keyframe_points) == 1800
        assert set(fcurve_io.key_field(fcurve, "type", np.int32)) == {fcurve_io.KEY_TYPE_GENERATED}
    assert mesh.data.shape_keys.animation_data.action == take
    assert rig.animation_data.action == take
    assert mesh.data.shape_keys.animation_data.action_slot.target_id_type == "KEY"
    assert rig.animation_data.action_slot.target_id_type == "OBJECT"
    info = take_metadata(take)
    assert (info["seed"], info["guidance"], info["model"], info["frames"]) == (7, pytest.approx(0.8), "default", 1800)
    assert info["key"] == mesh.data.shape_keys.name and info["armature"] == "Rig" and "created" in info


@pytest.mark.parametrize("mode", rotations.ROTATION_MODES)
def test_neck_rotation_follows_the_bone_rotation_mode(mode):
    mesh, rig = make_character(rotation_mode=mode)
    motion = random_motion(12, 24.0, seed=3)
    binding = bind_character(mesh, ARKIT_LAYOUT)
    take = write_take(binding, motion, 1, "Take", {})

    prop, width = rotations.pose_property(mode)
    curves = channelbag(take, "OBJECT").fcurves
    assert sorted((fc.data_path, fc.array_index) for fc in curves) == [(f'pose.bones["neck"].{prop}', i) for i in range(width)]
    for frame in (1, 7, 12):
        bpy.context.scene.frame_set(frame)
        vector = mathutils.Vector(motion.head[frame - 1].tolist())
        expected = mathutils.Quaternion(vector.normalized(), vector.length)
        posed = rig.pose.bones["neck"].matrix_basis.to_quaternion()
        assert abs(abs(posed.dot(expected)) - 1) < 1e-5, (mode, frame)
    np.testing.assert_allclose(read_motion(binding, 1, 12).head, motion.head, atol=2e-6)


@pytest.mark.parametrize("fps", [24, 25, 29.97, 30, 60])
def test_takes_land_on_scene_frames_at_any_rate_and_start(fps):
    mesh, _ = make_character()
    set_fps(fps)
    start = 17
    motion = random_motion(50, bpy.context.scene.render.fps / bpy.context.scene.render.fps_base)
    binding = bind_character(mesh, ARKIT_LAYOUT)
    take = write_take(binding, motion, start, "Take", {})
    jaw = channelbag(take, "KEY").fcurves.find('key_blocks["jawOpen"].value')
    np.testing.assert_array_equal(fcurve_io.key_field(jaw, "co", np.float32, 2)[:, 0], np.arange(start, start + 50))
    back = read_motion(binding, start, start + 49)
    assert back.fps == pytest.approx(fps, rel=1e-6)
    np.testing.assert_array_equal(back.face, motion.face)
    with pytest.raises(ValueError, match="resample"):
        write_take(binding, Motion(fps + 5, motion.face, motion.head), start, "Wrong rate", {})


def test_reading_evaluates_frames_without_keys():
    mesh, _ = make_character()
    binding = bind_character(mesh, ARKIT_LAYOUT)
    take = write_take(binding, random_motion(40, 24.0), 1, "Take", {})
    jaw = channelbag(take, "KEY").fcurves.find('key_blocks["jawOpen"].value')
    for key in list(jaw.keyframe_points)[25:5:-3]:  # the animator deletes some keys
        jaw.keyframe_points.remove(key)
    smile = channelbag(take, "KEY").fcurves.find('key_blocks["mouthSmile_L"].value')
    smile.modifiers.new("NOISE")
    back = read_motion(binding, -5, 45)  # before and after the keys too
    for curve, column in ((jaw, JAW), (smile, SMILE_L)):
        expected = [curve.evaluate(frame) for frame in range(-5, 46)]
        np.testing.assert_allclose(back.face[:, column], expected, atol=1e-6)


def test_sliders_are_widened_never_narrowed():
    mesh, _ = make_character()
    blocks = mesh.data.shape_keys.key_blocks
    blocks["mouthClose"].slider_min, blocks["mouthClose"].slider_max = -2.0, 3.0
    motion = random_motion(30, 24.0, low=0.1, high=0.9)
    motion.face[5, JAW], motion.face[9, JAW] = -0.5, 1.75
    write_take(bind_character(mesh, ARKIT_LAYOUT), motion, 1, "Take", {})
    assert (blocks["jawOpen"].slider_min, blocks["jawOpen"].slider_max) == (pytest.approx(-0.5), pytest.approx(1.75))
    assert (blocks["mouthClose"].slider_min, blocks["mouthClose"].slider_max) == (-2.0, 3.0)
    assert (blocks["mouthPucker"].slider_min, blocks["mouthPucker"].slider_max) == (0.0, 1.0)
    bpy.context.scene.frame_set(6)
    assert blocks["jawOpen"].value == pytest.approx(-0.5)  # not clamped to 0


# --- Constraints for Regenerate Range ---------------------------------------------------------


def test_animator_keys_inside_the_range_are_constraints_generated_keys_are_not():
    mesh, rig = make_character()
    set_fps(24)
    motion = random_motion(100, 24.0)
    binding = bind_character(mesh, ARKIT_LAYOUT)
    write_take(binding, motion, 1, "Take", {})
    blocks = mesh.data.shape_keys.key_blocks
    blocks["jawOpen"].value = 0.77
    blocks["jawOpen"].keyframe_insert("value", frame=50)  # an animator's key, typed KEYFRAME
    blocks["mouthSmile_L"].value = 0.33
    blocks["mouthSmile_L"].keyframe_insert("value", frame=90)  # outside the range: just known
    neck = rig.pose.bones["neck"]
    neck.rotation_quaternion = mathutils.Quaternion((0, 0, 1), 0.5)
    neck.keyframe_insert("rotation_quaternion", index=2, frame=60)  # one curve keys the whole head

    constraints = read_constraints(binding, 1, 100, 40, 70)
    assert constraints.n_frames == 100
    inside = np.zeros(100, bool)
    inside[39:70] = True  # scene frames 40..70

    expected_face = np.zeros((100, 24), bool)
    expected_face[~inside] = True
    expected_face[49, JAW] = True
    np.testing.assert_array_equal(constraints.face_mask, expected_face)
    assert constraints.face_values[49, JAW] == pytest.approx(0.77)
    np.testing.assert_array_equal(constraints.face_values[~inside], read_motion(binding, 1, 100).face[~inside])
    np.testing.assert_array_equal(constraints.face_values[~inside][:, JAW], motion.face[~inside][:, JAW])

    expected_head = ~inside
    expected_head[59] = True
    np.testing.assert_array_equal(constraints.head_mask, expected_head)
    # Only one quaternion component was keyed: the constraint is the whole rotation Blender shows.
    bpy.context.scene.frame_set(60)
    axis, angle = rig.pose.bones["neck"].rotation_quaternion.normalized().to_axis_angle()
    np.testing.assert_allclose(constraints.head_values[59], np.array(axis) * angle, atol=1e-6)
    assert np.abs(constraints.head_values[59] - motion.head[59]).max() > 1e-3

    with pytest.raises(UserError):
        read_constraints(binding, 1, 100, 200, 300)


def test_rekeying_unchanged_is_not_a_constraint_but_a_retyped_or_moved_key_is():
    mesh, _ = make_character()
    binding = bind_character(mesh, ARKIT_LAYOUT)
    take = write_take(binding, random_motion(30, 24.0), 1, "Take", {})
    bpy.context.scene.frame_set(12)
    mesh.data.shape_keys.key_blocks["jawOpen"].keyframe_insert("value", frame=12)  # same value again
    jaw = channelbag(take, "KEY").fcurves.find('key_blocks["jawOpen"].value')
    assert jaw.keyframe_points[11].type == "GENERATED"  # Blender keeps the type on re-keying
    jaw.keyframe_points[13].type = "BREAKDOWN"  # pinned in the Dope Sheet with R
    jaw.keyframe_points[15].co.x += 0.3  # moved in time: sits near frame 16, off the take's frames
    jaw.keyframe_points[15].handle_left.x += 0.3
    jaw.keyframe_points[15].handle_right.x += 0.3
    mask = read_constraints(binding, 1, 30, 10, 20).face_mask[:, JAW]
    assert sorted(np.flatnonzero(mask[9:20]) + 10) == [14, 16]


def test_fractional_animator_keys_constrain_the_nearest_frame():
    mesh, _ = make_character()
    binding = bind_character(mesh, ARKIT_LAYOUT)
    take = write_take(binding, random_motion(30, 24.0), 1, "Take", {})
    smile = channelbag(take, "KEY").fcurves.find('key_blocks["mouthSmile_L"].value')
    smile.keyframe_points.insert(12.5, 0.4)
    smile.keyframe_points.insert(15.4, 0.6)
    mask = read_constraints(binding, 1, 30, 10, 20).face_mask[:, SMILE_L]
    assert sorted(np.flatnonzero(mask[9:20]) + 10) == [13, 15]


def test_regenerated_take_keeps_the_animator_keys_of_its_parent():
    mesh, _ = make_character()
    binding = bind_character(mesh, ARKIT_LAYOUT)
    first = write_take(binding, random_motion(60, 24.0, seed=1), 1, "Take 1", {"seed": 1})
    blocks = mesh.data.shape_keys.key_blocks
    blocks["jawOpen"].value = 0.6
    blocks["jawOpen"].keyframe_insert("value", frame=30)
    constraints = read_constraints(binding, 1, 60, 20, 40)
    regenerated = random_motion(60, 24.0, seed=2)
    known = constraints.face_mask
    regenerated.face[known] = constraints.face_values[known]  # what the engine guarantees

    second = write_take(binding, regenerated, 1, "Take 2", {"seed": 2}, parent=first)
    jaw = channelbag(second, "KEY").fcurves.find('key_blocks["jawOpen"].value')
    types_ = fcurve_io.key_field(jaw, "type", np.int32)
    assert types_[29] == fcurve_io.KEY_TYPE_KEYFRAME and (np.delete(types_, 29) == fcurve_io.KEY_TYPE_GENERATED).all()
    again = read_constraints(binding, 1, 60, 25, 35)
    assert again.face_mask[29, JAW] and again.face_values[29, JAW] == pytest.approx(0.6)
    assert take_metadata(second)["parent"] == "Take 1"


# --- Ownership: the animator's actions survive -------------------------------------------------


def test_animator_actions_are_untouched_kept_and_carried_over(tmp_path):
    mesh, rig = make_character()
    face_action, body_action = make_animator_action(mesh, rig)
    face_action.name, body_action.name = "AnimatorFace", "AnimatorBody"
    before = {action.name: curve_snapshot(action) for action in (face_action, body_action)}

    binding = bind_character(mesh, ARKIT_LAYOUT)
    take = write_take(binding, random_motion(40, 24.0), 1, "Take 1", {})
    assert {action.name: curve_snapshot(action) for action in (face_action, body_action)} == before

    # The take drives the face and neck; the animator's other curves come along unchanged.
    brow = channelbag(take, "KEY").fcurves.find('key_blocks["customBrow"].value')
    spine = channelbag(take, "OBJECT").fcurves.find('pose.bones["spine"].rotation_quaternion', index=1)
    original_spine = channelbag(body_action, "OBJECT").fcurves.find('pose.bones["spine"].rotation_quaternion', index=1)
    assert brow is not None and spine is not None and spine.modifiers[0].type == "NOISE"
    assert [spine.evaluate(f) for f in range(0, 20)] == [original_spine.evaluate(f) for f in range(0, 20)]
    assert channelbag(take, "OBJECT").fcurves.find('pose.bones["neck"].rotation_quaternion', index=1).keyframe_points[0].type == "GENERATED"

    path = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    actions = bpy.data.actions
    assert {"AnimatorFace", "AnimatorBody", "Take 1"} <= set(actions.keys())
    assert {name: curve_snapshot(actions[name]) for name in before} == before
    binding = bind_character(bpy.data.objects["Face"], ARKIT_LAYOUT)
    assert list_takes(binding.key) == [actions["Take 1"]] and active_take(binding) == actions["Take 1"]

    # Deleting the active take puts the animator's actions back; theirs can't be deleted here.
    delete_take(binding, actions["Take 1"])
    assert binding.key.animation_data.action == actions["AnimatorFace"]
    assert bpy.data.objects["Rig"].animation_data.action == actions["AnimatorBody"]
    with pytest.raises(UserError, match="not a 3DiFACE take"):
        delete_take(binding, actions["AnimatorFace"])
    assert "AnimatorFace" in actions


def test_take_list_activate_rename_delete(tmp_path):
    mesh, rig = make_character()
    other_mesh = make_mesh("Other", ["jawOpen"])
    binding = bind_character(mesh, ARKIT_LAYOUT)
    takes = [write_take(binding, random_motion(10, 24.0, seed=s), 1, f"Take {s}", {"seed": s}) for s in (10, 2, 3)]
    write_take(bind_character(other_mesh, ARKIT_LAYOUT), random_motion(10, 24.0), 1, "Other take", {})
    assert list_takes(binding.key) == takes  # creation order, only this character's
    assert active_take(binding) == takes[2]

    activate_take(binding, takes[0])
    assert mesh.data.shape_keys.animation_data.action == takes[0] and rig.animation_data.action == takes[0]
    bpy.context.scene.frame_set(1)
    assert mesh.data.shape_keys.key_blocks["jawOpen"].value == pytest.approx(random_motion(10, 24.0, seed=10).face[0, JAW])

    assert rename_take(takes[1], "Favourite") == "Favourite"
    assert [take_metadata(t)["seed"] for t in list_takes(binding.key)] == [10, 2, 3]
    delete_take(binding, takes[1])  # inactive: nothing else changes
    assert len(list_takes(binding.key)) == 2 and mesh.data.shape_keys.animation_data.action == takes[0]
    assert all(is_take(t) and t.use_fake_user for t in list_takes(binding.key))

    path = str(tmp_path / "takes.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    binding = bind_character(bpy.data.objects["Face"], ARKIT_LAYOUT)
    assert [t.name for t in list_takes(binding.key)] == ["Take 10", "Take 3"]


def test_a_failed_write_leaves_nothing_behind():
    mesh, _ = make_character()
    binding = bind_character(mesh, ARKIT_LAYOUT)
    first = write_take(binding, random_motion(5, 24.0), 1, "Take", {})
    n_actions = len(bpy.data.actions)
    with pytest.raises(ValueError, match="set by write_take"):
        write_take(binding, random_motion(5, 24.0), 1, "Take", {"parent": "x"})
    with pytest.raises(TypeError):
        write_take(binding, random_motion(5, 24.0), 1, "Take", {"settings": object()})
    broken = random_motion(5, 24.0)
    broken.face[2, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        write_take(binding, broken, 1, "Take", {})
    assert len(bpy.data.actions) == n_actions and active_take(binding) == first
    with pytest.raises(UserError, match="no shape-key animation"):
        activate_take(binding, bpy.data.actions.new("Empty"))


def test_gltf_export_carries_the_active_take(tmp_path):
    import json

    mesh, rig = make_character()
    mesh.parent = rig
    binding = bind_character(mesh, ARKIT_LAYOUT)
    write_take(binding, random_motion(48, 24.0), 1, "Take", {})
    path = tmp_path / "character.gltf"
    bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLTF_SEPARATE", export_animations=True)
    gltf = json.loads(path.read_text())
    channels = {
        (gltf["nodes"][channel["target"]["node"]]["name"], channel["target"]["path"]): channel
        for animation in gltf["animations"]
        for channel in animation["channels"]
    }
    assert ("Face", "weights") in channels and ("neck", "rotation") in channels


# --- Sound strips ------------------------------------------------------------------------------


def test_sound_strips_are_found_added_and_resolved(tmp_path):
    soundfile = pytest.importorskip("soundfile")
    wav = tmp_path / "voice.wav"
    soundfile.write(str(wav), np.zeros(16000, np.float32), 16000)
    scene = bpy.context.scene
    set_fps(25)
    assert audio_strip.sound_strips(scene) == []

    info = audio_strip.add_sound_strip(scene, str(wav), 12)
    assert (info.filepath, info.audio_start_frame, info.frame_final_start, info.frame_final_end) == (str(wav), 12, 12, 37)
    assert audio_strip.add_sound_strip(scene, str(wav), 12) == info  # no duplicate strip
    assert len(audio_strip.sound_strips(scene)) == 1

    strip = scene.sequence_editor.strips_all[info.name]
    strip.sound_offset = 0.4  # seconds: the audio now plays 10 frames later
    strip.volume, strip.mute = 0.5, True
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "audio.blend"))
    strip.sound.filepath = "//voice.wav"
    (found,) = audio_strip.sound_strips(scene)
    assert (found.filepath, found.audio_start_frame, found.volume, found.mute) == (str(wav), pytest.approx(22.0), 0.5, True)
    assert audio_strip.pick_sound_strip(scene) is None  # muted and not active
    scene.sequence_editor.active_strip = strip
    assert audio_strip.pick_sound_strip(scene).name == info.name  # the active strip, even muted

    with pytest.raises(UserError, match="does not exist"):
        audio_strip.add_sound_strip(scene, str(tmp_path / "missing.wav"), 1)
