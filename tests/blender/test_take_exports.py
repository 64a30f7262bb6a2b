"""Exports that keep every take, through the installed extension (issue 21, deliverable 4):
glTF with one named animation per take that a fresh file imports back, and a take as Live Link
Face CSV / ARKit JSON exported and imported back as a new take (operators and command line);
broken or hostile files are one sentence and leave the scene untouched."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from robustness_support import blender
from snippets import DEMO_CLIP, save_tiny_model

pytestmark = pytest.mark.blender


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> Path:
    pytest.importorskip("torch")
    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")


def assert_one_sentence(message: str) -> None:
    assert message and "\n" not in message and "Traceback" not in message, message
    assert message.endswith("."), message
    assert not re.search(r"[.!?] +[A-Z]", message), message


_GLTF = r"""
scene = fresh_scene(fps=25)
head, rig = add_head()
bpy.ops.threediface.add_sound_strip(filepath=CLIP)
scene.threediface.takes = 2
bpy.ops.threediface.generate()
t1, t2 = takes_of(head)
bpy.ops.threediface.activate_take(take=t1)
# The tiny model's two takes are close: the animator lifts take 2's jaw, so a mix-up shows.
fc = next(f for f in compat.channelbag_for_slot(bpy.data.actions[t2], bpy.data.actions[t2].slots[0]).fcurves if f.data_path == JAW)
co = fcurve_io.key_field(fc, "co", np.float32, 2)
co[:, 1] += 0.2
fc.keyframe_points.foreach_set("co", co.ravel())
fc.update()
jaw = {t: curves(bpy.data.actions[t])[("KEY", JAW, 0)][1].tolist() for t in (t1, t2)}
before = fingerprint()
out = {"takes": [t1, t2], "jaw": jaw, "export": call(bpy.ops.threediface.export_gltf, filepath=GLB)}
out["export_gltf"] = call(bpy.ops.threediface.export_gltf, filepath=GLTF)
out["untouched"] = fingerprint_diff(before, fingerprint())
out["refused"] = {name: [call(bpy.ops.threediface.export_gltf, filepath=path), fingerprint() == before]
                  for name, path in (("suffix", FOLDER + "/x.fbx"), ("folder", FOLDER))}
# A fresh file imports the .glb: one animation per take, with shape-key weights for each.
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.import_scene.gltf(filepath=GLB)
imported = {}
for action in bpy.data.actions:
    paths = set()
    for slot in action.slots:
        bag = compat.channelbag_for_slot(action, slot)
        for fc in (bag.fcurves if bag else []):
            paths.add((slot.target_id_type, fc.data_path.split("[")[0]))
    imported[action.name] = sorted(map(list, paths))
out["imported"] = imported
key = next(k for k in bpy.data.shape_keys)
out["imported_jaw"] = {}
for action in bpy.data.actions:
    for slot in action.slots:
        bag = compat.channelbag_for_slot(action, slot)
        fc = next((f for f in (bag.fcurves if bag else []) if f.data_path == JAW), None)
        if fc is not None:
            out["imported_jaw"][action.name] = fcurve_io.key_field(fc, "co", np.float32, 2)[:, 1].tolist()
emit(out)
"""


def test_gltf_export_writes_one_animation_per_take_that_a_fresh_file_imports(tiny_model, tmp_path):
    glb, gltf_path = tmp_path / "takes.glb", tmp_path / "takes.gltf"
    out = blender(_GLTF, tiny_model, CLIP=str(DEMO_CLIP), GLB=str(glb), GLTF=str(gltf_path), FOLDER=str(tmp_path),
                  SCENE_STEPS=2)
    t1, t2 = out["takes"]
    assert out["export"][0] == ["FINISHED"] and out["export_gltf"][0] == ["FINISHED"], out
    assert out["untouched"] == "", "the export must leave the scene exactly as it was"
    for name, (result, unchanged) in out["refused"].items():
        assert result[0] == ["ERROR"] and unchanged, (name, result)
        assert_one_sentence(result[1])
    gltf = json.loads(gltf_path.read_text())
    nodes = gltf["nodes"]
    animations = {a["name"]: {(nodes[c["target"]["node"]]["name"], c["target"]["path"]) for c in a["channels"]}
                  for a in gltf["animations"]}
    assert sorted(animations) == sorted([t1, t2])
    for name, targets in animations.items():
        assert ("3DiFACE_DemoHead", "weights") in targets, (name, targets)
        assert ("neck", "rotation") in targets, (name, targets)
    # Re-imported: each take is an animation of its own with shape-key weights, and they differ.
    jaws = out["imported_jaw"]
    assert len(jaws) == 2, out["imported"]
    by_take = {t: next(v for k, v in jaws.items() if k.startswith(t)) for t in (t1, t2)}
    for take in (t1, t2):
        original, back = np.array(out["jaw"][take]), np.array(by_take[take])
        n = min(len(original), len(back))
        assert n >= len(original) - 1
        np.testing.assert_allclose(back[:n], original[:n], atol=1e-5)
    a, b = np.array(by_take[t1]), np.array(by_take[t2])
    assert np.abs(a[:len(b)] - b[:len(a)]).min() > 0.1, "both animations hold the same take"
