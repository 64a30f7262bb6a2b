"""Write tests/blender/fixtures/compat_v1.blend: a small file saved by this version of the extension.

    .venv45/bin/python tools/make_compat_fixture.py

The file is kept in the repository so that later versions of the extension are tested against
what this one wrote (tests/blender/test_files_blender.py opens it, lists its takes, activates one
and regenerates). Blender 4.5 writes it so that both 4.5 and 5.0 can open it. It holds a small
character (24 ARKit shape keys on a low sphere, an armature whose neck turns in XYZ Euler), the
animator's own face action, a sound strip of compat_speech.wav given relative to the .blend
(//), the Scene > 3DiFACE settings, two generated takes, a regenerated one around an animator
key, and a renamed take. compat_v1.json records what the test expects to find.

Do not re-run it for a new version: add compat_v2 beside it instead, so old files stay tested.
"""
import json
import shutil
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import soundfile

REPO_ROOT = Path(__file__).resolve().parents[1]
FIXTURES = REPO_ROOT / "tests" / "blender" / "fixtures"
sys.path[:0] = [str(REPO_ROOT / "tests" / "blender"), str(REPO_ROOT)]

from robustness_support import blender, save_tiny_model, speech_like  # noqa: E402  (after the path set-up)

_MAKE = r"""
import bmesh
scene = fresh_scene(fps=25, frame_start=1, frame_end=120)

# A small character: the ARKit speech shape keys on a low sphere, an armature with a neck.
mesh = bpy.data.meshes.new("CompatHead")
shape = bmesh.new()
bmesh.ops.create_uvsphere(shape, u_segments=12, v_segments=8, radius=0.1)
shape.to_mesh(mesh)
shape.free()
head = bpy.data.objects.new("CompatHead", mesh)
scene.collection.objects.link(head)
head.shape_key_add(name="Basis")
rng = np.random.default_rng(3)
for name in addon.engine.core.channels.ARKIT_SPEECH_CHANNELS:
    block = head.shape_key_add(name=name, from_mix=False)
    offsets = np.zeros((len(mesh.vertices), 3), np.float32)
    moved = rng.choice(len(mesh.vertices), 6, replace=False)
    offsets[moved] = rng.normal(0.0, 0.01, (6, 3))
    coords = np.empty(len(mesh.vertices) * 3, np.float32)
    block.data.foreach_get("co", coords)
    block.data.foreach_set("co", coords + offsets.ravel())
armature = bpy.data.armatures.new("CompatRig")
rig = bpy.data.objects.new("CompatRig", armature)
scene.collection.objects.link(rig)
bpy.context.view_layer.objects.active = rig
bpy.ops.object.mode_set(mode="EDIT")
for name, start, end, parent in (("spine", (0, 0, -0.3), (0, 0, -0.15), None), ("neck", (0, 0, -0.15), (0, 0, -0.05), "spine"),
                                 ("head", (0, 0, -0.05), (0, 0, 0.15), "neck")):
    bone = armature.edit_bones.new(name)
    bone.head, bone.tail = start, end
    bone.parent = armature.edit_bones.get(parent) if parent else None
bpy.ops.object.mode_set(mode="OBJECT")
rig.pose.bones["neck"].rotation_mode = "XYZ"
head.parent = rig
head.modifiers.new("Armature", "ARMATURE").object = rig

# The animator's own face animation before 3DiFACE.
blocks = head.data.shape_keys.key_blocks
for frame, value in ((1, 0.1), (50, 0.6)):
    blocks["browInnerUp"].value = value
    blocks["browInnerUp"].keyframe_insert("value", frame=frame)
head.data.shape_keys.animation_data.action.name = "Animator Face"

settings = scene.threediface
settings.character = head
settings.takes, settings.seed, settings.guidance, settings.steps = 2, 7, 0.8, 2
bpy.ops.wm.save_as_mainfile(filepath=BLEND, compress=True)  # "//" paths need the file's folder
assert bpy.ops.threediface.add_sound_strip(filepath="//compat_speech.wav", frame_start=5) == {"FINISHED"}
assert bpy.ops.threediface.generate() == {"FINISHED"}
first, second = takes_of(head)
bpy.ops.threediface.activate_take(take=first)
blocks["jawOpen"].value = 0.85
blocks["jawOpen"].keyframe_insert("value", frame=30)
settings.takes = 1
settings.range_start, settings.range_end = 20, 40
assert bpy.ops.threediface.regenerate_range() == {"FINISHED"}
regenerated = takes_of(head)[-1]
assert bpy.ops.threediface.rename_take(take=second, new_name="Keeper") == {"FINISHED"}
frames, values, types = curves(bpy.data.actions[regenerated])[("KEY", JAW, 0)]
bpy.ops.wm.save_as_mainfile(filepath=BLEND, compress=True)
emit({
    "blender": bpy.app.version_string, "character": head.name, "armature": rig.name,
    "takes": takes_of(head), "active": addon.app.takes.assigned_take(head).name,
    "parents": {name: bridge_takes.take_metadata(bpy.data.actions[name]).get("parent") for name in takes_of(head)},
    "take_frames": [float(frames[0]), float(frames[-1])],
    "key": {"frame": 30, "value": float(values[frames == 30][0]), "type": int(types[frames == 30][0])},
    "settings": {"model_id": settings.model_id, "takes": settings.takes, "seed": settings.seed,
                 "guidance": round(settings.guidance, 6), "steps": settings.steps, "audio_source": settings.audio_source,
                 "sound_strip": settings.sound_strip, "audio_file": settings.audio_file,
                 "range": [settings.range_start, settings.range_end], "character": settings.character.name},
    "strip_filepath": scene.sequence_editor.strips_all[settings.sound_strip].sound.filepath,
    "own_actions": ["Animator Face"],
})
"""


def main() -> int:
    version = tomllib.loads((REPO_ROOT / "blender_manifest.toml").read_text())["version"]
    with tempfile.TemporaryDirectory(prefix="compat-fixture-") as work:
        work = Path(work)
        soundfile.write(work / "compat_speech.wav", speech_like(2.0, 16000), 16000, subtype="PCM_16")
        tiny = save_tiny_model(work / "tiny")
        made = blender(_MAKE, tiny, BLEND=str(work / "compat_v1.blend"))
        FIXTURES.mkdir(parents=True, exist_ok=True)
        for name in ("compat_v1.blend", "compat_speech.wav"):
            shutil.copy(work / name, FIXTURES / name)
    made["extension_version"] = version
    (FIXTURES / "compat_v1.json").write_text(json.dumps(made, indent=2) + "\n")
    size = (FIXTURES / "compat_v1.blend").stat().st_size
    print(f"wrote {FIXTURES / 'compat_v1.blend'} ({size / 1e6:.2f} MB, Blender {made['blender']}, extension {version})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
