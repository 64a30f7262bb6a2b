"""FLAME heads in Blender as the engine sees them: pose-corrective drivers and the fit's basis.

Pose correctives: Pose{9(j-1) + 3a + b + 1} = (R_j - I)[a, b] for j = neck, jaw, left_eye,
right_eye (FLAME's pose feature), R_j the bone's local rotation. Each is a driver reading the
bone's local rotation as a quaternion; the expressions are polynomials Blender's simple-
expression evaluator runs without Python, so they update in the viewport, in background
renders and with auto-run scripts off. bridge/flame_head.py builds heads with them; heads
made by the official FLAME add-on set these keys by an operator instead (from the same local
rotations), and add_pose_drivers gives them the same drivers, only on Pose keys that have
neither a driver nor an f-curve (what the user made stays as it is).

read_basis: the head's own arrays for engine.flame.fit (neutral with its identity Shape keys
applied, Exp and jaw Pose keys, the jaw's share of the skinning weights as Blender's armature
deform normalises them, the jaw bone's rest position and frame in the mesh's space), so a
vertex-space model's displacements are fitted to the head exactly as Blender deforms it.
"""
from __future__ import annotations

import re

import bpy
import numpy as np

from ..engine.core.errors import UserError
from ..engine.flame.fit import JawExpressionBasis
from ..engine.flame.layout import expression_columns
from ..engine.flame.model import JAW, JOINT_NAMES
from . import action_compat, fcurve_io

# (R - I)[a, b] of a unit quaternion (w, x, y, z), row-major: the pose-corrective drivers.
_ROTATION_MINUS_IDENTITY = (
    "-2*(y*y+z*z)", "2*(x*y-w*z)", "2*(x*z+w*y)",
    "2*(x*y+w*z)", "-2*(x*x+z*z)", "2*(y*z-w*x)",
    "2*(x*z-w*y)", "2*(y*z+w*x)", "-2*(x*x+y*y)",
)
_IDENTITY_KEY = re.compile(r"Shape\d+$")
_MIN_TOTAL_WEIGHT = 1e-4  # below it Blender's armature deform leaves a vertex where it is


def pose_key_name(index: int) -> str:
    """The shape-key name of 0-based pose-corrective component `index`."""
    return f"Pose{index + 1}"


def _pose_keys(key: bpy.types.Key, rig: bpy.types.Object):
    """(shape-key name, bone, entry) of every Pose key the rig has a bone for."""
    for j, bone in enumerate(JOINT_NAMES[1:]):
        for entry in range(9):
            name = pose_key_name(9 * j + entry)
            if name in key.key_blocks and bone in rig.pose.bones:
                yield name, bone, entry


def undriven_pose_keys(key: bpy.types.Key, rig: bpy.types.Object) -> list[str]:
    """Pose keys with neither a driver nor an f-curve on their value."""
    drivers = key.animation_data.drivers if key.animation_data is not None else None
    curves = action_compat.fcurves_by_target(action_compat.assigned_channelbag(key))
    free = []
    for name, _, _ in _pose_keys(key, rig):
        path = fcurve_io.shape_key_data_path(name)
        if (drivers is None or drivers.find(path) is None) and (path, 0) not in curves:
            free.append(name)
    return free


def add_pose_drivers(key: bpy.types.Key, rig: bpy.types.Object) -> list[str]:
    """Drive every undriven, unanimated Pose key from its bone (module docstring); their names."""
    free = set(undriven_pose_keys(key, rig))
    added = []
    for name, bone, entry in _pose_keys(key, rig):
        if name not in free:
            continue
        driver = key.key_blocks[name].driver_add("value").driver
        driver.type = "SCRIPTED"
        for component in "wxyz":
            variable = driver.variables.new()
            variable.name, variable.type = component, "TRANSFORMS"
            target = variable.targets[0]
            target.id, target.bone_target = rig, bone
            target.transform_type, target.rotation_mode = "ROT_" + component.upper(), "QUATERNION"
            target.transform_space = "LOCAL_SPACE"  # the bone's own rotation (with constraints)
        driver.expression = _ROTATION_MINUS_IDENTITY[entry]
        added.append(name)
    return added


def _coordinates(block: bpy.types.ShapeKey) -> np.ndarray:
    co = np.empty(3 * len(block.data), np.float32)
    block.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _jaw_weights(mesh_obj: bpy.types.Object, rig: bpy.types.Object, jaw_bone: str) -> np.ndarray:
    """The jaw's weight per vertex over the weights of all deforming bones (Blender normalises)."""
    bones = {bone.name for bone in rig.data.bones if bone.use_deform}
    groups = {group.index: group.name for group in mesh_obj.vertex_groups if group.name in bones}
    jaw_group = next((index for index, name in groups.items() if name == jaw_bone), None)
    if jaw_group is None:
        raise UserError(f"'{mesh_obj.name}' has no vertex group '{jaw_bone}', so how its jaw moves is unknown.")
    weights = np.zeros(len(mesh_obj.data.vertices))
    for vertex in mesh_obj.data.vertices:
        total = jaw = 0.0
        for element in vertex.groups:
            if element.group in groups:
                total += element.weight
                jaw += element.weight if element.group == jaw_group else 0.0
        weights[vertex.index] = jaw / total if total > _MIN_TOTAL_WEIGHT else 0.0
    return weights


def read_basis(binding) -> JawExpressionBasis:
    """The fit's basis of a FLAME head bound with a FLAME layout (bridge.binding.Binding)."""
    mesh_obj, key, rig = binding.mesh_obj, binding.key, binding.armature_obj
    if not binding.has_jaw:
        raise UserError(f"'{mesh_obj.name}' has no jaw bone for the FLAME fit.")
    reference = _coordinates(key.reference_key)
    neutral = reference.copy()
    for block in key.key_blocks:
        if _IDENTITY_KEY.match(block.name) and not block.mute and block.value != 0.0:
            neutral += block.value * (_coordinates(block) - reference)
    targets = [binding.face_targets[column] for column in expression_columns(binding.layout)]
    if not targets or None in targets:
        raise UserError(f"'{mesh_obj.name}' lacks some of the Exp shape keys {binding.layout.face[0]}..: "
                        "the FLAME fit needs all of them.")
    expression = np.stack([_coordinates(key.key_blocks[name]) - reference for name in targets], axis=2)
    pose = np.zeros(reference.shape + (9,))
    for entry in range(9):
        name = pose_key_name(9 * (JAW - 1) + entry)
        if name in key.key_blocks:  # a head without jaw correctives simply has none
            pose[:, :, entry] = _coordinates(key.key_blocks[name]) - reference
    bone = rig.data.bones[binding.jaw_bone]
    to_mesh = mesh_obj.matrix_world.inverted() @ rig.matrix_world  # armature space -> mesh space
    joint = np.array(to_mesh @ bone.head_local, np.float64)
    frame = np.array(to_mesh.to_3x3() @ bone.matrix_local.to_3x3(), np.float64)
    return JawExpressionBasis(neutral, expression, pose, _jaw_weights(mesh_obj, rig, binding.jaw_bone),
                              joint, np.zeros((3, expression.shape[2])), frame)
