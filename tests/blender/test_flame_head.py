"""FLAME heads in Blender: the operator builds one from a model file, it deforms exactly as
FLAME does (skinning + driven pose correctives), the bridge binds it and heads made by the
official add-on, and a tiny FLAME-space model generates and regenerates takes on it.

In-process bpy (Blender 5.0 in .venv, 4.5 in .venv45); the repository root is imported as the
package `threediface`, as in test_bridge.py. The model file is the synthetic FLAME-layout model
(tests/synthetic_flame.py) on its small mesh.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

pytestmark = pytest.mark.blender

import in_process  # noqa: E402,F401  (the repository root as the package `threediface`)

from tests.synthetic_flame import synthetic_flame, write_2020_pickle, write_2023_pickle  # noqa: E402
from threediface.bridge import fcurve_io  # noqa: E402
from threediface.bridge.binding import bind_character, binding_layout, flame_head_mesh  # noqa: E402
from threediface.bridge.flame_rig import add_pose_drivers, pose_key_name, undriven_pose_keys  # noqa: E402
from threediface.bridge.read import read_constraints, read_motion  # noqa: E402
from threediface.bridge.takes import write_take  # noqa: E402
from threediface.bridge.flame_head import build_flame_head  # noqa: E402
from threediface.engine.core.channels import ChannelLayout  # noqa: E402
from threediface.engine.core.errors import UserError  # noqa: E402
from threediface.engine.core.motion import Motion  # noqa: E402
from threediface.engine.flame.layout import flame_layout, split_face  # noqa: E402
from threediface.engine.flame.model import JOINT_NAMES, decode, load_flame, regressed_joints  # noqa: E402
from threediface.operators.flame_head import THREEDIFACE_OT_add_flame_head  # noqa: E402


@pytest.fixture(scope="module")
def model_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("flame_small")
    arrays = synthetic_flame(small=True)
    return {"2020": write_2020_pickle(arrays, folder / "generic_model.pkl"),
            "2023": write_2023_pickle(arrays, folder / "flame2023_female.pkl")}


@pytest.fixture(scope="module")
def model(model_files):
    return load_flame(model_files["2023"])


@pytest.fixture(autouse=True)
def empty_file():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


@pytest.fixture
def operator():
    bpy.utils.register_class(THREEDIFACE_OT_add_flame_head)
    yield bpy.ops.threediface.add_flame_head
    bpy.utils.unregister_class(THREEDIFACE_OT_add_flame_head)


def evaluated_vertices(obj) -> np.ndarray:
    """The deformed mesh (shape keys, drivers, armature) in the object's own space."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(3 * len(mesh.vertices), np.float32)
        mesh.vertices.foreach_get("co", co)
        return co.reshape(-1, 3).astype(np.float64)
    finally:
        evaluated.to_mesh_clear()


def set_rotation(rig, bone, axis_angle):
    angle = float(np.linalg.norm(axis_angle))
    axis = np.asarray(axis_angle) / angle if angle > 0 else (0.0, 1.0, 0.0)
    rig.pose.bones[bone].rotation_axis_angle = (angle, *axis)


# --- Building ---------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["2020", "2023"])
def test_operator_builds_the_head_from_the_model_file(operator, model_files, model, kind):
    assert operator(filepath=str(model_files[kind]), expressions=12, shapes=4) == {"FINISHED"}
    gender = "female" if kind == "2023" else "generic"
    head, rig = bpy.data.objects[f"FLAME-{gender}"], bpy.data.objects[f"FLAME-{gender}_Rig"]
    assert bpy.context.view_layer.objects.active == head and head.parent == rig
    blocks = head.data.shape_keys.key_blocks
    assert [b.name for b in blocks] == (["Basis"] + [f"Shape{i}" for i in range(1, 5)]
                                        + [f"Exp{i}" for i in range(1, 13)] + [f"Pose{i}" for i in range(1, 37)])
    assert all((b.slider_min, b.slider_max) == (-10.0, 10.0) for b in list(blocks)[1:])
    exp3 = np.empty(3 * model.n_vertices, np.float32)
    blocks["Exp3"].data.foreach_get("co", exp3)
    assert np.abs(exp3.reshape(-1, 3) - model.v_template - model.expression_dirs[:, :, 2]).max() < 1e-7
    bones = rig.data.bones
    assert [b.name for b in bones] == list(JOINT_NAMES)
    assert [b.parent.name if b.parent else None for b in bones] == [None, "root", "neck", "neck", "neck"]
    joints = regressed_joints(model, model.v_template)
    for j, bone in enumerate(bones):
        assert np.abs(np.array(bone.head_local) - joints[j]).max() < 1e-6
        assert np.allclose(np.array(bone.matrix_local)[:3, :3], np.eye(3), atol=1e-6)  # FLAME's frame
    assert {pb.rotation_mode for pb in rig.pose.bones} == {"AXIS_ANGLE"}
    for j, name in enumerate(JOINT_NAMES):
        group = head.vertex_groups[name].index
        got = np.array([next((g.weight for g in v.groups if g.group == group), 0.0) for v in head.data.vertices])
        assert np.abs(got - model.weights[:, j]).max() < 1e-6
    assert head.modifiers["Armature"].object == rig
    turn = np.array(rig.matrix_world.to_3x3())  # FLAME's up (+Y) is Blender's +Z, the face looks along -Y
    assert np.allclose(turn @ [0, 1, 0], [0, 0, 1], atol=1e-6) and np.allclose(turn @ [0, 0, 1], [0, -1, 0], atol=1e-6)


def test_a_refused_model_file_leaves_the_scene_untouched(operator, tmp_path):
    bad = tmp_path / "generic_model.pkl"
    bad.write_bytes(b"\x80\x02cos\nsystem\nq\x00X\x04\x00\x00\x00trueq\x01\x85q\x02Rq\x03.")
    with pytest.raises(RuntimeError, match="refused"):
        operator(filepath=str(bad))
    assert len(bpy.data.objects) == 0 and len(bpy.data.meshes) == 0


# --- Deforming ---------------------------------------------------------------------------------


def test_head_deforms_exactly_like_flame_with_jaw_neck_eyes_and_expression(model):
    head, rig = build_flame_head(bpy.context, model, n_expression=20, n_shape=0)
    rest = evaluated_vertices(head)
    assert np.abs(rest - model.v_template).max() < 1e-6
    expression = np.linspace(-2.0, 2.0, 20)
    jaw, neck, eyes = np.array([0.3, 0.05, -0.02]), np.array([0.1, -0.25, 0.15]), np.array([0.1, 0.2, 0, -0.1, 0.2, 0])
    for i, value in enumerate(expression):
        head.data.shape_keys.key_blocks[f"Exp{i + 1}"].value = value
    for bone, rotation in (("jaw", jaw), ("neck", neck), ("left_eye", eyes[:3]), ("right_eye", eyes[3:])):
        set_rotation(rig, bone, rotation)
    posed = evaluated_vertices(head)
    expected = decode(model, expression[None], jaw=jaw[None], neck=neck[None], eyes=eyes[None],
                      joints_follow_expression=False)[0]
    assert np.abs(posed - expected).max() < 2e-6
    # Without the pose correctives the same pose is measurably off: the drivers did their job.
    no_correctives = model.__class__(**{**model.__dict__, "pose_dirs": model.pose_dirs * 0})
    uncorrected = decode(no_correctives, expression[None], jaw=jaw[None], neck=neck[None], eyes=eyes[None],
                         joints_follow_expression=False)[0]
    assert np.abs(posed - uncorrected).max() > 1e-4


def test_jaw_rotation_moves_the_chin_and_nothing_the_jaw_does_not_weigh(model):
    head, rig = build_flame_head(bpy.context, model, n_expression=0, n_shape=0)
    for block in head.data.shape_keys.key_blocks:
        if block.name.startswith("Pose"):
            block.driver_remove("value")  # skinning alone, to see where the jaw bone itself acts
    set_rotation(rig, "jaw", [0.35, 0.0, 0.0])
    posed = evaluated_vertices(head)
    moved = np.linalg.norm(posed - model.v_template, axis=1)
    jaw_weight = model.weights[:, 2]
    assert moved[jaw_weight == 0].max() < 1e-7  # skull, neck and eyes stay
    most = model.v_template[np.argmax(moved)]
    assert moved.max() > 5e-3 and most[1] < -0.03 and most[2] > 0.03  # the chin: low and in front
    no_correctives = model.__class__(**{**model.__dict__, "pose_dirs": model.pose_dirs * 0})
    assert np.abs(posed - decode(no_correctives, jaw=[[0.35, 0, 0]], joints_follow_expression=False)[0]).max() < 2e-6


def test_pose_correctives_are_driven_without_python_and_follow_keyed_animation(model):
    head, rig = build_flame_head(bpy.context, model, n_expression=0, n_shape=0)
    drivers = head.data.shape_keys.animation_data.drivers
    assert len(drivers) == 36 and all(d.driver.is_valid and d.driver.is_simple_expression for d in drivers)
    jaw = rig.pose.bones["jaw"]
    for frame, angle in ((1, 0.0), (11, 0.4)):
        jaw.rotation_axis_angle = (angle, 1.0, 0.0, 0.0)
        jaw.keyframe_insert("rotation_axis_angle", frame=frame)
    bpy.context.scene.frame_set(11)  # what a background render does per frame
    expected = decode(model, jaw=[[0.4, 0, 0]], joints_follow_expression=False)[0]
    assert np.abs(evaluated_vertices(head) - expected).max() < 2e-6
    blocks = head.data.shape_keys.key_blocks
    assert abs(blocks[pose_key_name(9 + 4)].value - (np.cos(0.4) - 1)) < 1e-6  # jaw (R - I)[1, 1]
    bpy.context.scene.frame_set(1)
    assert np.abs(evaluated_vertices(head) - model.v_template).max() < 1e-6


# --- Binding -----------------------------------------------------------------------------------


def official_style_head(model, n_expression=20):
    """A head laid out as the official FLAME add-on makes it: mesh FLAME-male deformed by its
    armature parent (no modifier) through one vertex group per bone, bones root/neck/jaw/eyes at
    the joints pointing along the armature's +Z (as its Update Joint Locations places them), in
    AXIS_ANGLE; keys Basis, Shape1..3, Exp1..K, Pose1..36; the correctives are not driven."""
    armature = bpy.data.objects.new("FLAME-male-armature", bpy.data.armatures.new("FLAME-male"))
    bpy.context.scene.collection.objects.link(armature)
    bpy.context.view_layer.objects.active = armature
    joints = regressed_joints(model, model.v_template)
    bpy.ops.object.mode_set(mode="EDIT")
    for j, name in enumerate(JOINT_NAMES):
        bone = armature.data.edit_bones.new(name)
        bone.head, bone.tail = joints[j], joints[j] + [0.0, 0.0, 0.01]
        bone.parent = armature.data.edit_bones[JOINT_NAMES[model.parents[j]]] if j else None
    bpy.ops.object.mode_set(mode="OBJECT")
    for bone in armature.pose.bones:
        bone.rotation_mode = "AXIS_ANGLE"
    mesh = bpy.data.meshes.new("FLAME-male")
    mesh.from_pydata(model.v_template.tolist(), [], model.faces.tolist())
    obj = bpy.data.objects.new("FLAME-male", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.parent, obj.parent_type = armature, "ARMATURE"
    for j, name in enumerate(JOINT_NAMES):
        group = obj.vertex_groups.new(name=name)
        for index in np.flatnonzero(model.weights[:, j] > 0):
            group.add([int(index)], float(model.weights[index, j]), "REPLACE")
    obj.shape_key_add(name="Basis")
    dirs = ([(f"Shape{i + 1}", model.shape_dirs[:, :, i]) for i in range(3)]
            + [(f"Exp{i + 1}", model.expression_dirs[:, :, i]) for i in range(n_expression)]
            + [(f"Pose{i + 1}", model.pose_dirs[:, :, i]) for i in range(36)])
    for name, direction in dirs:
        block = obj.shape_key_add(name=name, from_mix=False)
        block.data.foreach_set("co", (model.v_template + direction).astype(np.float32).ravel())
        block.slider_min, block.slider_max, block.value = -10.0, 10.0, 0.0
    return obj, armature


def random_flame_motion(layout, n_frames, seed=0):
    rng = np.random.default_rng(seed)
    face = rng.normal(size=(n_frames, len(layout.face))).astype(np.float32)
    face[:, -3:] *= 0.1  # jaw angles of a few degrees
    return Motion(24.0, face, (rng.normal(size=(n_frames, 3)) * 0.1).astype(np.float32))  # the scene's rate


@pytest.mark.parametrize("made_by", ["3diface", "official"])
def test_flame_heads_are_recognised_and_take_flame_motion(model, made_by):
    layout = flame_layout(10)
    if made_by == "3diface":
        head, rig = build_flame_head(bpy.context, model, n_expression=10, n_shape=0)
    else:
        head, rig = official_style_head(model)
    assert flame_head_mesh(rig) == head and flame_head_mesh(head) == head
    binding = bind_character(flame_head_mesh(rig), layout)
    assert binding.missing == [] and binding.jaw_bone == "jaw" and binding.neck_bone == "neck"
    assert binding.jaw_rotation_mode == "AXIS_ANGLE" and "Jaw bone: " in binding.report()
    motion = random_flame_motion(layout, 12)
    action = write_take(binding, motion, 1, "take", {"seed": 0})
    slot = next(s for s in action.slots if s.target_id_type == "OBJECT")
    paths = {(fc.data_path, fc.array_index) for fc in action.layers[0].strips[0].channelbag(slot).fcurves}
    assert paths == {(f'pose.bones["{bone}"].rotation_axis_angle', i) for bone in ("jaw", "neck") for i in range(4)}
    back = read_motion(binding, 1, 12)
    assert np.abs(back.face - motion.face).max() < 1e-5 and np.abs(back.head - motion.head).max() < 1e-5
    bpy.context.scene.frame_set(5)
    jaw = rig.pose.bones["jaw"].rotation_axis_angle
    assert np.allclose(np.array(jaw[1:]) * jaw[0], motion.face[4, -3:], atol=1e-5)
    assert abs(head.data.shape_keys.key_blocks["Exp1"].value - motion.face[4, 0]) < 1e-5  # negative values too


def test_non_flame_characters_are_not_taken_for_flame_heads(model):
    obj, armature = official_style_head(model)
    obj.data.shape_keys.key_blocks["Exp1"].name = "jawOpen"
    assert flame_head_mesh(armature) is None and flame_head_mesh(None) is None
    vertex_layout = ChannelLayout("vertex", tuple(f"v{i}" for i in range(3 * model.n_vertices)))
    with pytest.raises(UserError, match="'FLAME-male' is not a FLAME head: a vertex-space model animates FLAME heads"):
        binding_layout(obj, vertex_layout)
    obj.data.shape_keys.key_blocks["jawOpen"].name = "Exp1"
    assert binding_layout(obj, vertex_layout) == flame_layout(20)  # as many Exp keys as the head has
    assert binding_layout(obj, flame_layout(4)) == flame_layout(4)  # other layouts bind as they are


# --- A FLAME-space model on a FLAME head ---------------------------------------------------------


def flame_clip(layout, seconds, seed):
    """Audio bursts that open the jaw and push Exp1 negative: learnable and signed."""
    from threediface.engine.learning.training import Clip

    rng = np.random.default_rng(seed)
    n = int(seconds * 30)
    env = (np.sin(np.arange(n) / 30.0 * 2 * np.pi * 2.0 + rng.uniform(0, 6)) > 0).astype(np.float32)
    samples = np.repeat(env, 16000 // 30 + 1)[: int(seconds * 16000)]
    samples = (samples * np.sin(np.arange(samples.size) * 2 * np.pi * 220 / 16000) * 0.5).astype(np.float32)
    face = np.zeros((n, len(layout.face)), np.float32)
    face[:, 0] = -1.5 * env
    face[:, 1] = 0.5 * np.sin(np.arange(n) / 9.0)
    face[:, -3] = 0.25 * env  # jaw_rot_x
    t = np.arange(n) / 30.0
    head = np.stack([0.05 * np.sin(t), 0.03 * np.cos(0.7 * t), 0.01 * np.sin(1.3 * t)], 1).astype(np.float32)
    return Clip(samples, face, head, 0)


def test_a_flame_model_generates_and_regenerates_on_a_flame_head(model, tmp_path):
    import torch
    from threediface.engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from threediface.engine.generation.settings import SampleSettings
    from threediface.engine.learning.training import TrainConfig, Trainer
    from threediface.engine.models.model import TalkingHeadModel

    torch.set_num_threads(1)
    layout = flame_layout(4)
    net = TalkingHeadModel.create(layout, ["a"], face_config={"ch": 16, "mults": [1, 2], "res_blocks": 1},
                                  head_config={"ch": 8, "mults": [1, 2, 2], "res_blocks": 1})
    clips = [flame_clip(layout, 3.0, seed) for seed in range(2)]
    for part, window in (("face", 30), ("head", 48)):
        config = TrainConfig(part=part, steps=15, batch=8, window=window, lr=3e-3, augment=0.0, save_every=10_000)
        Trainer(net, clips, clips, config, tmp_path, log=lambda line: None).run()
    net.eval()

    head, rig = build_flame_head(bpy.context, model, n_expression=4, n_shape=0)
    binding = bind_character(head, layout)
    clip = clips[0]
    fps = 24.0  # the scene's rate: the engine resamples from its 30 fps
    n = int(3.0 * fps)
    first = run(GenerationJob(net, GenerationRequest(clip.samples, fps, n, SampleSettings(steps=4, seed=1))))[0]
    take = write_take(binding, first, 1, "take 1", {"seed": 1})
    bpy.context.scene.frame_set(20)
    expression, jaw = split_face(layout, first.face[19:20])
    expected = decode(model, expression, jaw=jaw, neck=first.head[19:20], joints_follow_expression=False)[0]
    assert np.abs(evaluated_vertices(head) - expected).max() < 1e-5  # the take drives the head as FLAME

    # The animator keys Exp1 and the jaw inside the range, then regenerates frames 30-60.
    blocks = head.data.shape_keys.key_blocks
    blocks["Exp1"].value = -3.0
    blocks["Exp1"].keyframe_insert("value", frame=40)
    set_rotation(rig, "jaw", [0.3, 0.0, 0.0])
    rig.pose.bones["jaw"].keyframe_insert("rotation_axis_angle", frame=50)
    constraints = read_constraints(binding, 1, n, 30, 60)
    jaw_cols = list(binding.jaw_columns)
    assert constraints.face_mask[39, 0] and not constraints.face_mask[39, 1] and constraints.face_mask[49, jaw_cols].all()
    assert not constraints.face_mask[44].any() and constraints.face_mask[:29].all()
    settings = SampleSettings(steps=4, seed=2)
    second = run(GenerationJob(net, GenerationRequest(clip.samples, fps, n, settings, constraints)))[0]
    regenerated = write_take(binding, second, 1, "take 2", {"seed": 2}, parent=take)
    back = read_motion(binding, 1, n)
    assert np.abs(back.face[:29] - first.face[:29]).max() < 1e-5 and np.abs(back.face[61:] - first.face[61:]).max() < 1e-5
    assert abs(back.face[39, 0] + 3.0) < 1e-5 and np.abs(back.face[49, jaw_cols] - [0.3, 0, 0]).max() < 1e-5
    assert np.abs(back.face[30:60] - first.face[30:60]).max() > 1e-3  # the range really was regenerated
    jaw_curve = regenerated.layers[0].strips[0].channelbag(
        next(s for s in regenerated.slots if s.target_id_type == "OBJECT")).fcurves.find(
        'pose.bones["jaw"].rotation_axis_angle', index=0)
    types_ = fcurve_io.key_field(jaw_curve, "type", np.int32)
    assert types_[49] == fcurve_io.KEY_TYPE_KEYFRAME and types_[48] == fcurve_io.KEY_TYPE_GENERATED


# --- A vertex-space model on FLAME heads (through the fit) ---------------------------------------


@pytest.fixture(scope="module")
def vertex_model(model, tmp_path_factory):
    """A tiny vertex-space model (the paper's representation) trained on FLAME-decoded clips of
    the synthetic model's mesh, saved as an installable model folder."""
    import torch
    from threediface.engine.flame.fit import JawExpressionBasis
    from threediface.engine.learning.training import Clip, TrainConfig, Trainer
    from threediface.engine.models.checkpoint import save_model
    from threediface.engine.models.model import TalkingHeadModel
    from threediface.engine.research.vocaset import vertex_channel_names

    torch.set_num_threads(1)
    torch.manual_seed(0)
    layout = ChannelLayout("vertex", vertex_channel_names(model.n_vertices))
    flame = flame_layout(4)
    basis = JawExpressionBasis.from_flame(model, 4)
    clips = []
    for seed in range(2):
        clip = flame_clip(flame, 3.0, seed)
        displacements = basis.vertices(*split_face(flame, clip.face)) - basis.neutral
        clips.append(Clip(clip.samples, displacements.reshape(len(clip.face), -1).astype(np.float32), clip.head, 0))
    net = TalkingHeadModel.create(layout, ["a"], face_config={"ch": 16, "mults": [1, 2], "res_blocks": 1},
                                  head_config={"ch": 8, "mults": [1, 2, 2], "res_blocks": 1})
    folder = tmp_path_factory.mktemp("vertex_model")
    for part, window in (("face", 30), ("head", 48)):
        config = TrainConfig(part=part, steps=15, batch=8, window=window, lr=3e-3, augment=0.0, save_every=10_000)
        Trainer(net, clips, clips, config, folder / "run", log=lambda line: None).run()
    net.eval()
    save_model(net, folder / "model")
    return folder / "model", clips[0].samples


@pytest.fixture
def settings(vertex_model, tmp_path):
    """The extension's scene settings registered in this Blender, pointing at the vertex model and
    a 3 s clip at 24 fps (frames 1..72)."""
    import soundfile
    from threediface import properties

    for cls in properties.classes:
        bpy.utils.register_class(cls)
    properties.attach()
    folder, samples = vertex_model
    audio = tmp_path / "line.wav"
    soundfile.write(audio, samples, 16000, subtype="FLOAT")
    scene = bpy.context.scene
    scene.render.fps, scene.frame_start, scene.frame_end = 24, 1, 72
    settings = scene.threediface
    settings.audio_source, settings.audio_file, settings.model_id = "FILE", str(audio), str(folder)
    settings.takes, settings.steps, settings.seed, settings.guidance = 1, 4, 1, 1.0
    yield settings
    properties.detach()
    for cls in reversed(properties.classes):
        bpy.utils.unregister_class(cls)


def run_session(mode, frame_range=None):
    from threediface.app import generate

    session = generate.start_session(generate.make_plan(bpy.context, mode, frame_range))
    try:
        session.advance()
        takes = session.finish()
        return session, takes
    finally:
        session.close()


def head_only_vertices(head, rig, frame):
    """The mesh at `frame` with the neck at rest: what the face model's displacements describe."""
    bpy.context.scene.frame_set(frame)
    neck = rig.pose.bones["neck"]
    neck.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)  # the take's neck curve sets it again on the next frame_set
    return evaluated_vertices(head)


@pytest.mark.parametrize("made_by", ["3diface", "official"])
def test_a_vertex_model_generates_on_a_flame_head_through_the_fit(model, settings, made_by):
    from threediface.app import generate, models_folder
    from threediface.bridge.takes import take_metadata
    from threediface.engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from threediface.engine.generation.settings import SampleSettings

    head, rig = build_flame_head(bpy.context, model, n_expression=4, n_shape=2) if made_by == "3diface" \
        else official_style_head(model, n_expression=4)
    head.data.shape_keys.key_blocks["Shape1"].value = 1.5  # the displacements apply to this identity
    neutral = evaluated_vertices(head)
    settings.character = head
    binding = bind_character(head, flame_layout(4))
    undriven = "follow no bone" in binding.report()
    assert undriven == (made_by == "official")
    plan = generate.make_plan(bpy.context, generate.GENERATE)
    assert plan.layout == flame_layout(4) and plan.model.layout.kind == "vertex"
    session, (take,) = run_session(generate.GENERATE)
    info = take_metadata(take)
    assert info["layout_kind"] == "flame" and info["model_space"] == "vertex" and info["flame_fit_frames"] == 72
    lines = [text for _, text in session.report_lines()]
    assert any("FLAME fit of 72 frames" in text for text in lines)
    assert any("Added drivers to 36 pose-corrective keys" in text for text in lines) == (made_by == "official")

    # The same job in the engine: the head, as Blender deforms it, reproduces the model's
    # vertices up to exactly the fit error the take reports.
    job = GenerationJob(models_folder.load(plan.model),
                        GenerationRequest(plan.samples, plan.fps, plan.n_frames, SampleSettings(takes=1, seed=1, steps=4)))
    vertices = run(job)[0].face.reshape(72, -1, 3)
    rms = [np.sqrt((np.linalg.norm(head_only_vertices(head, rig, f + 1) - neutral - vertices[f], axis=1) ** 2).mean())
           for f in range(72)]
    assert abs(1000 * np.mean(rms) - info["flame_fit_rms_mm"]) < 1e-3
    assert info["flame_fit_rms_mm"] < 0.5 * 1000 * np.sqrt((vertices ** 2).sum(axis=2).mean())  # a real fit


@pytest.fixture
def generate_operators(settings):
    from threediface.operators.generate import THREEDIFACE_OT_generate, THREEDIFACE_OT_regenerate_range

    classes = (THREEDIFACE_OT_generate, THREEDIFACE_OT_regenerate_range)
    for cls in classes:
        bpy.utils.register_class(cls)
    yield bpy.ops.threediface
    for cls in classes:
        bpy.utils.unregister_class(cls)


def test_regenerate_with_a_vertex_model_meets_exp_and_jaw_keys_exactly(model, settings, generate_operators, capfd):
    from threediface.bridge.takes import take_metadata

    head, rig = build_flame_head(bpy.context, model, n_expression=4, n_shape=0)
    settings.character = head
    assert generate_operators.generate() == {"FINISHED"}
    first_take = head.data.shape_keys.animation_data.action
    binding = bind_character(head, flame_layout(4))
    first = read_motion(binding, 1, 72)

    blocks = head.data.shape_keys.key_blocks
    blocks["Exp1"].value = -3.0
    blocks["Exp1"].keyframe_insert("value", frame=40)
    set_rotation(rig, "jaw", [0.3, 0.0, 0.0])
    rig.pose.bones["jaw"].keyframe_insert("rotation_axis_angle", frame=50)
    settings.seed = 2
    capfd.readouterr()
    assert generate_operators.regenerate_range(range_start=30, range_end=60) == {"FINISHED"}
    reported = capfd.readouterr().out
    second_take = head.data.shape_keys.animation_data.action
    back = read_motion(binding, 1, 72)
    jaw_cols = list(binding.jaw_columns)
    outside = np.r_[0:29, 60:72]
    assert np.array_equal(back.face[outside], first.face[outside]) and np.array_equal(back.head[outside], first.head[outside])
    assert back.face[39, 0] == np.float32(-3.0) and np.abs(back.face[49, jaw_cols] - [0.3, 0, 0]).max() < 1e-6
    # The keyed frames keep the face the animator saw when keying: the other channels as they were.
    assert np.array_equal(back.face[39, 1:], first.face[39, 1:]) and np.array_equal(back.face[49, :4], first.face[49, :4])
    assert np.abs(back.face[30:60] - first.face[30:60]).max() > 1e-3  # the range really was regenerated
    info = take_metadata(second_take)
    assert info["flame_fit_frames"] == 31 - 2 and info["parent"] == first_take.name
    assert "FLAME fit of 29 frames: RMS vertex error" in reported  # the operator's report


def test_official_heads_get_pose_drivers_only_where_none_exist(model):
    head, rig = official_style_head(model, n_expression=4)
    key = head.data.shape_keys
    own = key.key_blocks["Pose5"].driver_add("value").driver  # the user's own driver
    own.expression = "0.25"
    key.key_blocks["Pose7"].value = 0.1
    key.key_blocks["Pose7"].keyframe_insert("value", frame=1)  # and an animated key
    assert undriven_pose_keys(key, rig) == [f"Pose{i}" for i in range(1, 37) if i not in (5, 7)]
    added = add_pose_drivers(key, rig)
    assert len(added) == 34 and "Pose5" not in added and "Pose7" not in added
    assert key.animation_data.drivers.find('key_blocks["Pose5"].value').driver.expression == "0.25"
    assert key.animation_data.drivers.find('key_blocks["Pose7"].value') is None
    assert undriven_pose_keys(key, rig) == [] and add_pose_drivers(key, rig) == []  # a second run adds none

    set_rotation(rig, "jaw", [0.35, 0.0, 0.0])
    set_rotation(rig, "neck", [0.0, 0.2, 0.0])
    bpy.context.view_layer.update()
    blocks = key.key_blocks
    assert abs(blocks[pose_key_name(9 + 4)].value - (np.cos(0.35) - 1)) < 1e-6  # jaw (R - I)[1, 1]
    assert abs(blocks[pose_key_name(2)].value - np.sin(0.2)) < 1e-6  # neck (R - I)[0, 2]
    # The whole head: skinning about the jaw bone's own frame (+Z-pointing bones), the
    # correctives on its local rotation, exactly as the fit's basis of this head says.
    from threediface.bridge.flame_rig import read_basis

    key.animation_data.action = None  # the neck out of it (the basis is the face's): Pose7's keys,
    for name in [pose_key_name(i) for i in range(9)]:  # the user's Pose5 driver, the neck's drivers
        blocks[name].driver_remove("value")
        blocks[name].value = 0.0
    set_rotation(rig, "neck", [0.0, 0.0, 0.0])
    bpy.context.view_layer.update()
    basis = read_basis(bind_character(head, flame_layout(4)))
    assert np.allclose(basis.jaw_frame @ [0, 1, 0], [0, 0, 1], atol=1e-6)  # the bone points along +Z
    expected = basis.vertices(np.zeros((1, 4)), [[0.35, 0.0, 0.0]])[0]
    assert np.abs(evaluated_vertices(head) - expected).max() < 2e-6
    assert np.abs(expected - model.v_template).max() > 5e-3  # the jaw really moved the mesh
