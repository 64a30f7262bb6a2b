"""A FLAME head in Blender, built from the user's FLAME model file (engine.flame.model.FlameModel).

Names follow the official FLAME Blender add-on, so one binding serves its heads and ours:
- armature "<name>_Rig" with bones root, neck, jaw, left_eye, right_eye (FLAME's kinematic
  tree) at the joints regressed from the neutral mesh, in AXIS_ANGLE rotation mode. Every bone
  points along FLAME's +Y with no roll, so its rest frame is FLAME's model frame and a pose
  bone's axis-angle rotation is exactly the FLAME joint rotation (jaw_rot_*, the neck head
  channels). The armature object turns FLAME's Y-up into Blender's Z-up (90 degrees about X);
  units stay metres.
- mesh "<name>" parented to it with shape keys Basis, Shape1..ShapeN, Exp1..ExpK, Pose1..Pose36
  (no zero padding, sliders -10..10: Blender's limit, wide enough for signed coefficients),
  one vertex group per bone holding FLAME's skinning weights, and an Armature modifier: Blender's
  linear blend skinning is FLAME's.
- pose correctives: Pose{9(j-1) + 3a + b + 1} = (R_j - I)[a, b] for j = neck, jaw, left_eye,
  right_eye (FLAME's pose feature), each driven by its bone's local rotation
  (bridge/flame_rig.py; they update in the viewport and in background renders without Python).
Known difference to FLAME: bones stay where they were built, while FLAME regresses its joints
again from the mesh with expression (and identity) applied; engine.flame.model.decode with
joints_follow_expression=False reproduces this head exactly. Uses API present in 4.5 and 5.x.
"""
from __future__ import annotations

import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from .flame_rig import add_pose_drivers, pose_key_name
from ..engine.flame.layout import MAX_EXPRESSIONS, MAX_IDENTITY_SHAPES, expression_name, shape_name
from ..engine.flame.model import JOINT_NAMES, FlameModel, regressed_joints

RIG_SUFFIX = "_Rig"
SLIDER_RANGE = 10.0  # Blender's largest shape-key slider range
FLAME_PROPERTY = "threediface_flame"  # on the mesh: where the head came from
ROTATION_MODE = "AXIS_ANGLE"


def head_name_for(path: str | Path) -> str:
    """The official add-on's object name FLAME-<gender>, the gender read from the file name."""
    stem = Path(path).stem.lower()
    gender = next((g for g in ("female", "male") if g in stem), "generic")
    return f"FLAME-{gender}"


def _scene_collection(context_or_scene):
    if isinstance(context_or_scene, bpy.types.Scene):
        return context_or_scene, context_or_scene.collection, context_or_scene.view_layers[0]
    return context_or_scene.scene, context_or_scene.collection, context_or_scene.view_layer


def _armature(name: str, model: FlameModel, joints: np.ndarray, scene, collection, view_layer):
    arm = bpy.data.armatures.new(name)
    rig = bpy.data.objects.new(name, arm)
    collection.objects.link(rig)
    height = float(np.ptp(model.v_template[:, 1]))
    previous = view_layer.objects.active
    view_layer.objects.active = rig
    with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=rig, object=rig):
        bpy.ops.object.mode_set(mode="EDIT")
        for j, bone_name in enumerate(JOINT_NAMES):
            bone = arm.edit_bones.new(bone_name)
            length = (0.05 if "eye" in bone_name else 0.12) * height
            bone.head = Vector(joints[j])
            bone.tail = Vector(joints[j]) + Vector((0.0, length, 0.0))
            bone.roll = 0.0  # with the +Y direction: rest frame = FLAME's model frame
            if model.parents[j] >= 0:
                bone.parent = arm.edit_bones[JOINT_NAMES[model.parents[j]]]
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = previous
    for pose_bone in rig.pose.bones:
        pose_bone.rotation_mode = ROTATION_MODE
    return rig


def _mesh(name: str, model: FlameModel, vertices: np.ndarray) -> bpy.types.Mesh:
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.astype(np.float32).ravel())
    n_faces = len(model.faces)
    mesh.loops.add(3 * n_faces)
    mesh.loops.foreach_set("vertex_index", model.faces.astype(np.int32).ravel())
    mesh.polygons.add(n_faces)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * n_faces, 3, dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(n_faces, bool))
    mesh.update(calc_edges=True)
    mesh.validate(verbose=False)
    return mesh


def _add_weights(obj, weights: np.ndarray) -> None:
    for j, bone_name in enumerate(JOINT_NAMES):
        group = obj.vertex_groups.new(name=bone_name)
        for index in np.flatnonzero(weights[:, j] > 0):
            group.add([int(index)], float(weights[index, j]), "REPLACE")


def _add_shape_keys(obj, neutral: np.ndarray, named_dirs) -> None:
    obj.shape_key_add(name="Basis", from_mix=False)
    for name, direction in named_dirs:
        block = obj.shape_key_add(name=name, from_mix=False)
        block.data.foreach_set("co", (neutral + direction).astype(np.float32).ravel())
        block.slider_min, block.slider_max = -SLIDER_RANGE, SLIDER_RANGE
        block.value = 0.0


def build_flame_head(context_or_scene, model: FlameModel, *, n_expression: int = MAX_EXPRESSIONS,
                     n_shape: int = MAX_IDENTITY_SHAPES,
                     name: str = "FLAME-generic", location=(0.0, 0.0, 0.0), source: str = ""):
    """Build a FLAME head into the context's active collection (or a scene's master collection).

    n_expression / n_shape: how many Exp / Shape keys (clamped to what the model has).
    Returns (mesh_object, armature_object).
    """
    n_expression = max(0, min(n_expression, model.n_expression))
    n_shape = max(0, min(n_shape, model.n_shape))
    scene, collection, view_layer = _scene_collection(context_or_scene)
    neutral = model.v_template
    joints = regressed_joints(model, neutral)
    rig = _armature(name + RIG_SUFFIX, model, joints, scene, collection, view_layer)

    obj = bpy.data.objects.new(name, _mesh(name, model, neutral))
    collection.objects.link(obj)
    obj.parent = rig  # identity parenting: the mesh lives in the rig's (FLAME's) space
    _add_weights(obj, model.weights)
    n_pose = model.pose_dirs.shape[2]
    _add_shape_keys(obj, neutral, [(shape_name(i), model.shape_dirs[:, :, i]) for i in range(n_shape)]
                    + [(expression_name(i), model.expression_dirs[:, :, i]) for i in range(n_expression)]
                    + [(pose_key_name(i), model.pose_dirs[:, :, i]) for i in range(n_pose)])
    obj.data.shape_keys.name = name + "_Keys"
    add_pose_drivers(obj.data.shape_keys, rig)
    modifier = obj.modifiers.new("Armature", "ARMATURE")
    modifier.object = rig
    modifier.use_deform_preserve_volume = False  # plain LBS, as FLAME
    obj[FLAME_PROPERTY] = {"source": str(source), "expressions": n_expression, "shapes": n_shape}

    rig.rotation_mode = "XYZ"
    rig.rotation_euler = (math.pi / 2, 0.0, 0.0)  # FLAME's +Y up -> Blender's +Z up, face towards -Y
    rig.location = Vector(location)
    return obj, rig
