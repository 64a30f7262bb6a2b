"""The animator's own character, through the installed extension (issue 21, Blender side).

Test characters are built in the snippets: a Ready Player Me-like avatar (52 ARKit keys in
Apple's spelling and 15 viseme_* keys on head, teeth and both eyes, a body, an armature with a
Neck bone), a Character Creator-named head with 7 of the model's channels and no mouthClose, a
head whose armature has no neck bone, and a viseme-only head whose keys open and close its lips.
"""
import json
from pathlib import Path

import numpy as np
import pytest

import robustness_support
from snippets import DEMO_CLIP, SCENE_PRELUDE, run_snippet, save_tiny_model

pytestmark = pytest.mark.blender

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    pytest.importorskip("torch")
    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")


# The characters' builders; the tests that compare whole files put robustness_support's prelude first.
_BUILDERS = r"""
APPLE_52 = list(addon.engine.rigs.names.ARKIT_52)
OCULUS = ["viseme_" + v for v in ("sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "I", "O", "U")]

def mesh_with_keys(name, n_vertices, keys, armature=None):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(0.01 * i, 0.0, 0.0) for i in range(n_vertices)], [], [])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if keys:
        obj.shape_key_add(name="Basis")
        for i, key_name in enumerate(keys):
            block = obj.shape_key_add(name=key_name, from_mix=False)
            block.data[i % n_vertices].co.z += 0.01
    if armature is not None:
        obj.parent = armature
        obj.modifiers.new("Armature", "ARMATURE").object = armature
    return obj

def rig(name, bones):
    armature = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    bpy.context.scene.collection.objects.link(armature)
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i, bone_name in enumerate(bones):
        bone = armature.data.edit_bones.new(bone_name)
        bone.head, bone.tail = (0, 0, i * 0.2), (0, 0, i * 0.2 + 0.2)
        bone.parent, parent = parent, bone
    bpy.ops.object.mode_set(mode="OBJECT")
    return armature

def slot_curves(action):
    # slot identifier -> data path -> values of its keys
    out = {}
    for slot in action.slots:
        bag = compat.channelbag_for_slot(action, slot)
        out[slot.identifier] = {fc.data_path: fcurve_io.key_field(fc, "co", np.float32, 2)[:, 1]
                                for fc in (bag.fcurves if bag is not None else [])}
    return out

def assigned(obj):
    anim = obj.data.shape_keys.animation_data
    return (anim.action.name if anim and anim.action else None,
            anim.action_slot.identifier if anim and anim.action_slot else None)

def panel_texts():
    from layout_probe import RecordingLayout
    layout = RecordingLayout()
    addon.panels.character_panel.THREEDIFACE_PT_character.draw(SimpleNamespace(layout=layout), bpy.context)
    return layout.texts

class Reports:
    # An operator stand-in that keeps its reports (modal sessions report through self.report).
    def __init__(self):
        self.reports = []
    def report(self, kind, text):
        self.reports.append([sorted(kind)[0], text])
"""
_PRELUDE = SCENE_PRELUDE + _BUILDERS

_AVATAR = r"""
scene = fresh_scene(fps=30, frame_start=1, frame_end=130)
scene.threediface.audio_source, scene.threediface.audio_file = "FILE", CLIP
arm = rig("Armature", ("Hips", "Spine", "Neck", "Head"))
keys = APPLE_52 + OCULUS
head = mesh_with_keys("Wolf3D_Head", 400, keys, arm)
teeth = mesh_with_keys("Wolf3D_Teeth", 120, keys, arm)
eye_l = mesh_with_keys("EyeLeft", 90, keys, arm)
eye_r = mesh_with_keys("EyeRight", 90, keys, arm)
body = mesh_with_keys("Wolf3D_Body", 300, ["Breath"], arm)
out = {}

# Use Selected with the armature active binds the head mesh, not the first eyeball by name.
bpy.context.view_layer.objects.active = arm
out["use_selected"] = call(bpy.ops.threediface.use_selected_character)
out["character"] = scene.threediface.character.name
binding = addon.app.scene.character_binding(scene, addon.app.scene.chosen_model(scene).layout)
out["meshes"] = list(binding.meshes)
out["neck"] = binding.neck_bone
out["report"] = binding.report()
out["panel"] = panel_texts()

bpy.ops.ed.undo_push(message="set up")
out["generate"] = call(bpy.ops.threediface.generate, 'EXEC_DEFAULT', True)
t1, t2 = takes_of(head)
out["stored"] = json.loads(head["threediface_mapping"])["preset"]
by_slot = slot_curves(bpy.data.actions[t1])
JAW = fcurve_io.shape_key_data_path("jawOpen")
out["slots"] = sorted(by_slot)
out["teeth_jaw_equals_head"] = bool(np.array_equal(by_slot["KE" + teeth.data.shape_keys.name][JAW],
                                                   by_slot["KE" + head.data.shape_keys.name][JAW]))
out["assigned_t1"] = {o.name: assigned(o) for o in (head, teeth, eye_l, eye_r)}
# Every mesh moves: its jawOpen key takes different values on different frames.
moved = {}
for obj in (head, teeth, eye_l, eye_r):
    values = []
    for frame in (10, 40, 70, 100):
        scene.frame_set(frame)
        values.append(obj.data.shape_keys.key_blocks["jawOpen"].value)
    moved[obj.name] = float(np.ptp(values))
out["moved"] = moved

# Switching takes switches every mesh.
out["activate"] = call(bpy.ops.threediface.activate_take, take=t2)
out["assigned_t2"] = {o.name: assigned(o) for o in (head, teeth, eye_l, eye_r)}

# A gain edited in the list: jawOpen drives Wolf3D_Head's jawOpen at twice the channel.
out["edit"] = call(bpy.ops.threediface.edit_mapping)
rows = scene.threediface.mapping_rows
jaw_row = next(r for r in rows if r.channel == "jawOpen")
jaw_row.gain = 2.0
stored = json.loads(head["threediface_mapping"])
out["stored_gain"] = stored["channels"]["jawOpen"]
out["panel_after_edit"] = panel_texts()

# Regenerate Range reads an animator key back through the gain: 0.8 on jawOpen = channel 0.4.
key = head.data.shape_keys
key.key_blocks["jawOpen"].value = 0.8
key.key_blocks["jawOpen"].keyframe_insert("value", frame=60)
scene.threediface.range_start, scene.threediface.range_end = 50, 70
out["regenerate"] = call(bpy.ops.threediface.regenerate_range, 'EXEC_DEFAULT', True)
t3 = [t for t in takes_of(head) if t not in (t1, t2)][0]
regen = slot_curves(bpy.data.actions[t3])
jaw3 = regen["KE" + key.name][JAW]
out["jaw_key_kept"] = float(jaw3[59])  # frame 60 is the 60th key
out["teeth_follow_gain"] = float(regen["KE" + teeth.data.shape_keys.name][JAW][59])
out["teeth_assigned_t3"] = assigned(teeth)[0] == t3

# A run whose second take fails leaves every mesh as it was (all or nothing).
parts = (head, teeth, eye_l, eye_r)
before = ({o.name: assigned(o) for o in parts}, sorted(a.name for a in bpy.data.actions))
Motion = addon.engine.core.motion.Motion
good = Motion(fps=30.0, face=np.zeros((10, 24), np.float32), head=np.zeros((10, 3), np.float32))
bad = Motion(fps=30.0, face=np.full((10, 24), np.nan, np.float32), head=np.zeros((10, 3), np.float32))
try:
    bridge_takes.commit_takes(addon.app.scene.character_binding(scene, addon.app.scene.chosen_model(scene).layout),
                              [good, bad], 1, ["ok", "broken"], [{}, {}])
    out["rollback"] = "no error"
except ValueError:
    out["rollback"] = before == ({o.name: assigned(o) for o in parts}, sorted(a.name for a in bpy.data.actions))

# Undo of the first Generate: no mesh keeps a take.
for _ in range(20):
    head, teeth = bpy.data.objects["Wolf3D_Head"], bpy.data.objects["Wolf3D_Teeth"]
    if not takes_of(head):
        break
    bpy.ops.ed.undo()
out["after_undo"] = [takes_of(head), assigned(teeth)[0]]
emit(out)
"""


def test_an_avatars_every_mesh_moves_with_every_take_and_the_armature_picks_the_head(tiny_model):
    run = run_snippet(_PRELUDE, "import json\n" + _AVATAR, tiny_model, SCENE_TAKES=2, SCENE_STEPS=2,
                      CLIP=str(DEMO_CLIP), timeout=600)
    out = run.result
    assert out["use_selected"][0] == ["FINISHED"] and out["character"] == "Wolf3D_Head"
    assert out["meshes"][0] == "Wolf3D_Head" and sorted(out["meshes"][1:]) == ["EyeLeft", "EyeRight", "Wolf3D_Teeth"]
    assert out["neck"] == "Neck"
    assert "Also drives:" in out["report"] and "Wolf3D_Teeth" in out["report"]
    assert any(t.startswith("Drives: Wolf3D_Head") for t in out["panel"]), out["panel"]
    assert out["generate"][0] == ["FINISHED"], out["generate"]
    assert out["stored"] == "arkit_apple"
    assert len([s for s in out["slots"] if s.startswith("KE")]) == 4, out["slots"]
    assert out["teeth_jaw_equals_head"]
    assert all(action is not None for action, _ in out["assigned_t1"].values())
    assert len({action for action, _ in out["assigned_t1"].values()}) == 1
    assert len({slot for _, slot in out["assigned_t1"].values()}) == 4  # each mesh its own slot
    assert all(span > 1e-4 for span in out["moved"].values()), out["moved"]
    assert out["activate"][0] == ["FINISHED"]
    assert len({action for action, _ in out["assigned_t2"].values()}) == 1
    assert out["assigned_t2"] != out["assigned_t1"]
    assert out["stored_gain"] == [{"key": "jawOpen", "gain": 2.0}]
    assert out["regenerate"][0] == ["FINISHED"], out["regenerate"]
    assert out["jaw_key_kept"] == pytest.approx(0.8, abs=1e-6)
    assert out["teeth_follow_gain"] == pytest.approx(0.8, abs=1e-6)  # the teeth take the same key value
    assert out["teeth_assigned_t3"]
    assert out["rollback"] is True
    assert out["after_undo"] == [[], None]


_DELETE_TAKE = r"""
scene = fresh_scene(fps=30, frame_start=1, frame_end=60)
scene.threediface.audio_source, scene.threediface.audio_file = "FILE", CLIP
arm = rig("Armature", ("Hips", "Spine", "Neck", "Head"))
head = mesh_with_keys("Wolf3D_Head", 200, APPLE_52, arm)
teeth = mesh_with_keys("Wolf3D_Teeth", 60, APPLE_52, arm)
eye = mesh_with_keys("EyeLeft", 40, APPLE_52, arm)
scene.threediface.character = head
head.data.shape_keys.key_blocks["mouthSmileLeft"].value = 0.4  # a slider set by hand, not animated
# The animator's own action on the teeth, which the takes replace and deleting the active one gives back.
own = teeth.data.shape_keys
own.key_blocks["jawOpen"].value = 0.3
own.key_blocks["jawOpen"].keyframe_insert("value", frame=5)
own_action = own.animation_data.action.name
scene.frame_set(1)
out = {"before_generate": fingerprint()}
out["generate"] = call(bpy.ops.threediface.generate)
t1, t2 = takes_of(head)
out["takes"] = [t1, t2]
out["slots"] = {t: sorted(s.identifier for s in bpy.data.actions[t].slots) for t in (t1, t2)}
before = fingerprint()
out["assigned"] = {o.name: assigned(o) for o in (head, teeth, eye)}
out["delete_inactive"] = call(bpy.ops.threediface.delete_take, take=t2)
after = fingerprint()
out["inactive_gone"] = [t2 in bpy.data.actions, takes_of(head)]
out["inactive_diff"] = fingerprint_diff({**before, "actions": {}, "names": {}}, {**after, "actions": {}, "names": {}})
out["actions_left"] = [sorted(after["actions"]) == sorted(set(before["actions"]) - {t2}),
                       all(after["actions"][a] == before["actions"][a] for a in after["actions"])]
out["names_left"] = {c: sorted(set(before["names"][c]) - set(after["names"][c])) for c in before["names"]}
out["delete_active"] = call(bpy.ops.threediface.delete_take, take=t1)
out["assigned_after"] = {o.name: assigned(o) for o in (head, teeth, eye)}
out["own_action"] = own_action
out["smile"] = head.data.shape_keys.key_blocks["mouthSmileLeft"].value
def without_empty_animation(state):
    # An animation_data left with no action and no slot is no change anyone can see.
    for entry in state["objects"].values():
        entry[3] = None if entry[3] == [None, None] else entry[3]
    for entry in state["shape_keys"].values():
        entry[0] = None if entry[0] == [None, None] else entry[0]
    return state
expected = out.pop("before_generate")
expected["actions"][own_action]["fake_user"] = True  # a replaced action keeps the fake user it got (bridge/takes.py)
out["active_diff"] = fingerprint_diff(expected, without_empty_animation(fingerprint()))
out["no_take_left"] = [takes_of(head), [a.name for a in bpy.data.actions]]
emit(out)
"""


def test_deleting_a_take_of_a_character_of_several_meshes_touches_that_take_only(tiny_model):
    run = run_snippet(robustness_support.PRELUDE + _BUILDERS, _DELETE_TAKE, tiny_model, SCENE_TAKES=2, SCENE_STEPS=2,
                      CLIP=str(DEMO_CLIP), timeout=600)
    out = run.result
    t1, t2 = out["takes"]
    assert out["generate"][0] == ["FINISHED"], out["generate"]
    assert all(len([s for s in slots if s.startswith("KE")]) == 3 for slots in out["slots"].values()), out["slots"]
    assert {action for action, _ in out["assigned"].values()} == {t1}
    # The inactive take goes from every mesh; the other take and everything else stay as they were.
    assert out["delete_inactive"][0] == ["FINISHED"], out["delete_inactive"]
    assert out["inactive_gone"] == [False, [t1]]
    assert out["inactive_diff"] == ""
    assert out["actions_left"] == [True, True]
    assert out["names_left"] == {c: ([t2] if c == "actions" else []) for c in out["names_left"]}
    # The active one gives every mesh back what it had: the teeth their own action, the others nothing,
    # and every slider and the neck the value they had before the take (not the take's last frame).
    assert out["delete_active"][0] == ["FINISHED"], out["delete_active"]
    assert out["assigned_after"]["Wolf3D_Teeth"][0] == out["own_action"]
    assert out["assigned_after"]["Wolf3D_Head"][0] is None and out["assigned_after"]["EyeLeft"][0] is None
    assert out["no_take_left"] == [[], [out["own_action"]]]
    assert out["smile"] == pytest.approx(0.4)
    assert out["active_diff"] == ""


_MAPPINGS = r"""
scene = fresh_scene(fps=30, frame_start=1, frame_end=60)
scene.threediface.audio_source, scene.threediface.audio_file = "FILE", CLIP
out = {}
# Character Creator names, 7 of the model's channels, no mouthClose, no armature.
cc = mesh_with_keys("CC_Base_Body", 50, ["A01_Brow_Inner_Up", "A25_Jaw_Open", "A29_Mouth_Funnel",
                                         "A30_Mouth_Pucker", "A38_Mouth_Smile_Left", "A39_Mouth_Smile_Right",
                                         "A14_Eye_Blink_Left", "Custom_Sneer"])
scene.threediface.character = cc
binding = addon.app.scene.character_binding(scene, addon.app.scene.chosen_model(scene).layout)
out["cc_mapped"] = [len(binding.mapped), len(binding.layout.face) + len(binding.layout.head)]
out["cc_jaw"] = [t.name for t in binding.mapping.targets_of("jawOpen")]
out["cc_preset"] = binding.mapping.preset
out["cc_panel"] = panel_texts()
session = addon.app.generate.start_session(addon.app.generate.make_plan(bpy.context, "generate"))
while not session.done:
    session.advance()
session.finish()
out["cc_generate_reports"] = session.report_lines()
session.close()
# A preset chosen by hand binds by its names.
out["preset_op"] = call(bpy.ops.threediface.mapping_preset, preset="cc3_plus")
out["preset_stored"] = json.loads(cc["threediface_mapping"])["preset"]

# Save the mapping, load it on a second head of the same family.
path = os.path.join(TMP, "family.json")
out["save"] = call(bpy.ops.threediface.save_mapping, filepath=path)
twin = mesh_with_keys("CC_Twin", 50, [b.name for b in cc.data.shape_keys.key_blocks][1:])
scene.threediface.character = twin
out["load"] = call(bpy.ops.threediface.load_mapping, filepath=path)
out["reloaded_same"] = json.loads(twin["threediface_mapping"])["channels"] == json.loads(cc["threediface_mapping"])["channels"]

# A hostile mapping file: one sentence, the character's mapping untouched.
hostile = os.path.join(TMP, "hostile.json")
with open(hostile, "w") as fh:
    fh.write('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "A25_Jaw_Open", "gain": 1e999}]}}')
before = twin["threediface_mapping"]
out["hostile"] = call(bpy.ops.threediface.load_mapping, filepath=hostile)
out["hostile_untouched"] = twin["threediface_mapping"] == before
deep = os.path.join(TMP, "deep.json")
with open(deep, "w") as fh:
    fh.write("[" * 100000)
out["deep"] = call(bpy.ops.threediface.load_mapping, filepath=deep)
out["deep_untouched"] = twin["threediface_mapping"] == before

# A damaged mapping kept with the character: one sentence; a preset is the way out.
cc = bpy.data.objects["CC_Base_Body"]
scene.threediface.character = cc
cc["threediface_mapping"] = "{not json"
out["damaged"] = call(bpy.ops.threediface.binding_report)
out["damaged_fixed"] = call(bpy.ops.threediface.mapping_preset, preset="AUTO")

# Keys with the character's own names match nothing: refused, then mapped by hand in the list
# (two channels into one key, at half gain each).
own = mesh_with_keys("OwnNames", 30, ["AH", "OH", "eye_close", "Key 7"])
scene.threediface.character = own
out["own_refused"] = call(bpy.ops.threediface.binding_report)
out["own_panel_ops"] = panel_texts()
out["own_edit"] = call(bpy.ops.threediface.edit_mapping)
rows = scene.threediface.mapping_rows
for channel, key_name, gain in (("jawOpen", "AH", 1.0), ("mouthFunnel", "OH", 1.0),
                                ("eyeBlink_L", "eye_close", 0.5), ("eyeBlink_R", "eye_close", 0.5)):
    bpy.ops.threediface.mapping_add_row(channel=channel)
    rows[-1].key, rows[-1].gain = key_name, gain
out["own_bound"] = call(bpy.ops.threediface.binding_report)
binding = addon.app.scene.character_binding(scene, addon.app.scene.chosen_model(scene).layout)
out["own_mapped"] = sorted(binding.mapped)
out["own_generate"] = call(bpy.ops.threediface.generate, 'EXEC_DEFAULT', True)
take = bpy.data.actions[takes_of(own)[0]]
out["own_curves"] = sorted(slot_curves(take)["KE" + own.data.shape_keys.name])

# A head whose armature has no neck bone: the picker sets one, kept with the mapping.
arm = rig("Toon_Rig", ("Root", "Spine", "HeadCtrl"))
toon = mesh_with_keys("Toon", 40, ["jawOpen", "mouthClose", "mouthFunnel"], arm)
scene.threediface.character = toon
binding = addon.app.scene.character_binding(scene, addon.app.scene.chosen_model(scene).layout)
out["toon_neck_before"] = binding.neck_bone
out["toon_candidates"] = addon.app.character_mapping.neck_candidates(scene)
out["pick"] = call(bpy.ops.threediface.pick_neck_bone, bone="HeadCtrl")
binding = addon.app.scene.character_binding(scene, addon.app.scene.chosen_model(scene).layout)
out["toon_neck_after"] = binding.neck_bone
out["toon_panel"] = panel_texts()
out["generate_toon"] = call(bpy.ops.threediface.generate, 'EXEC_DEFAULT', True)
take = bpy.data.actions[takes_of(toon)[0]]
out["toon_bone_curves"] = sorted({p for s in slot_curves(take).values() for p in s if p.startswith("pose.bones")})

# No jaw key, a jaw bone (Character Creator 3 base): a mapping file drives the bone's X rotation.
jaw_rig = rig("Jaw_Rig", ("Root", "neck", "JawCtl"))
jaw_head = mesh_with_keys("JawHead", 30, ["mouthClose", "mouthFunnel", "mouthSmile_L"], jaw_rig)
scene.threediface.character = jaw_head
bone_file = os.path.join(TMP, "jaw.json")
with open(bone_file, "w") as fh:
    json.dump({"format": "3diface-key-mapping", "version": 1,
               "channels": {"jawOpen": [{"bone": "JawCtl", "axis": "rot_x", "gain": 0.3}],
                            "mouthClose": [{"key": "mouthClose", "gain": 1.0}]}}, fh)
layout = addon.app.scene.chosen_model(scene).layout
out["jaw_load"] = call(bpy.ops.threediface.load_mapping, filepath=bone_file)
out["jaw_quaternion_note"] = addon.app.scene.character_binding(scene, layout).report()
jaw_rig.pose.bones["JawCtl"].rotation_mode = "XYZ"
binding = addon.app.scene.character_binding(scene, layout)
out["jaw_targets"] = [list(t) for t in binding.bone_targets]
out["jaw_lip_missing"] = binding.lip_sync_missing
out["jaw_generate"] = call(bpy.ops.threediface.generate, 'EXEC_DEFAULT', True)
JAW_X = fcurve_io.pose_bone_data_path("JawCtl", "rotation_euler")
first = bpy.data.actions[takes_of(jaw_head)[0]]
out["jaw_curve_moves"] = float(np.ptp(slot_curves(first)["OB" + jaw_rig.name][JAW_X]))
jaw_rig.pose.bones["JawCtl"].rotation_euler.x = 0.15
jaw_rig.pose.bones["JawCtl"].keyframe_insert("rotation_euler", index=0, frame=30)
scene.threediface.range_start, scene.threediface.range_end = 20, 40
out["jaw_regenerate"] = call(bpy.ops.threediface.regenerate_range, 'EXEC_DEFAULT', True)
second = bpy.data.actions[[t for t in takes_of(jaw_head) if t != first.name][0]]
out["jaw_key_kept"] = float(slot_curves(second)["OB" + jaw_rig.name][JAW_X][29])
# The list shows the bone target as a bone row, and editing another row keeps it.
out["jaw_rows"] = call(bpy.ops.threediface.edit_mapping)
out["jaw_row_axes"] = sorted((r.channel, r.key, r.axis) for r in scene.threediface.mapping_rows)
next(r for r in scene.threediface.mapping_rows if r.channel == "mouthClose").gain = 0.9
out["jaw_rows_kept_bone"] = json.loads(jaw_head["threediface_mapping"])["channels"]
# The jaw picker, for a head with no jaw key.
jaw_head2 = mesh_with_keys("JawHead2", 30, ["mouthClose"], jaw_rig)
scene.threediface.character = jaw_head2
out["jaw_panel"] = panel_texts()
out["jaw_pick"] = call(bpy.ops.threediface.pick_jaw_bone, bone="JawCtl")
out["jaw_picked"] = json.loads(jaw_head2["threediface_mapping"])["channels"]["jawOpen"]
emit(out)
"""


def test_presets_files_the_lip_sync_warning_and_the_neck_bone_picker(tiny_model, tmp_path):
    run = run_snippet(_PRELUDE, "import json\n" + _MAPPINGS, tiny_model, SCENE_TAKES=1, SCENE_STEPS=2,
                      CLIP=str(DEMO_CLIP), TMP=str(tmp_path), timeout=600)
    out = run.result
    assert out["cc_mapped"] == [7, 27], out
    assert out["cc_jaw"] == ["A25_Jaw_Open"] and out["cc_preset"]  # Auto: the best preset (a tie keeps the first)
    assert any("mouthClose" in t and "lips" in t for t in out["cc_panel"]), out["cc_panel"]
    warnings = [text for level, text in out["cc_generate_reports"] if level == "WARNING"]
    assert len(warnings) == 1 and "mouthClose" in warnings[0] and warnings[0].endswith("."), out["cc_generate_reports"]
    assert out["preset_op"][0] == ["FINISHED"] and out["preset_stored"] == "cc3_plus"
    assert out["save"][0] == ["FINISHED"] and json.loads((tmp_path / "family.json").read_text())["preset"] == "cc3_plus"
    assert out["load"][0] == ["FINISHED"] and out["reloaded_same"]
    for name in ("hostile", "deep"):
        result, message = out[name]
        assert result == ["ERROR"], out[name]
        assert message.endswith(".") and message.count(". ") == 0 and "Traceback" not in message, message
        assert out[f"{name}_untouched"]
    assert "finite" in out["hostile"][1]
    assert out["damaged"][0] == ["ERROR"] and "kept with 'CC_Base_Body'" in out["damaged"][1], out["damaged"]
    assert out["damaged"][1].endswith(".") and "Traceback" not in out["damaged"][1]
    assert out["damaged_fixed"][0] == ["FINISHED"], out["damaged_fixed"]
    assert out["own_refused"][0] == ["ERROR"] and "Character section" in out["own_refused"][1]
    assert out["own_edit"][0] == ["FINISHED"] and out["own_bound"][0] == ["FINISHED"], out["own_bound"]
    assert out["own_mapped"] == sorted(["jawOpen", "mouthFunnel", "eyeBlink_L", "eyeBlink_R"])
    assert out["own_generate"][0] == ["FINISHED"], out["own_generate"]
    assert out["own_curves"] == sorted('key_blocks["%s"].value' % k for k in ("AH", "OH", "eye_close"))
    assert out["toon_neck_before"] is None and "HeadCtrl" in out["toon_candidates"]
    assert out["pick"][0] == ["FINISHED"] and out["toon_neck_after"] == "HeadCtrl"
    assert "HeadCtrl" in out["toon_panel"], out["toon_panel"]
    assert out["generate_toon"][0] == ["FINISHED"]
    assert any("HeadCtrl" in p for p in out["toon_bone_curves"]), out["toon_bone_curves"]
    assert out["jaw_load"][0] == ["FINISHED"], out["jaw_load"]
    assert "'JawCtl' rotates in QUATERNION mode" in out["jaw_quaternion_note"], out["jaw_quaternion_note"]
    assert out["jaw_targets"] == [["JawCtl", 0, "JawCtl:rot_x"]] and out["jaw_lip_missing"] == []
    assert out["jaw_generate"][0] == ["FINISHED"] and out["jaw_curve_moves"] > 1e-4, out
    assert out["jaw_regenerate"][0] == ["FINISHED"], out["jaw_regenerate"]
    assert out["jaw_key_kept"] == pytest.approx(0.15, abs=1e-6)
    assert out["jaw_rows"][0] == ["FINISHED"]
    assert out["jaw_row_axes"] == [["jawOpen", "JawCtl", "rot_x"], ["mouthClose", "mouthClose", "KEY"]]
    assert out["jaw_rows_kept_bone"] == {"jawOpen": [{"bone": "JawCtl", "axis": "rot_x", "gain": pytest.approx(0.3)}],
                                         "mouthClose": [{"key": "mouthClose", "gain": pytest.approx(0.9)}]}
    assert "Jaw Bone" in out["jaw_panel"], out["jaw_panel"]
    assert out["jaw_pick"][0] == ["FINISHED"], out["jaw_pick"]
    assert out["jaw_picked"] == [{"bone": "JawCtl", "axis": "rot_x", "gain": 0.3}]


_VISEMES = r"""
scene = fresh_scene(fps=30, frame_start=1, frame_end=400)
out = {}
# Two vertices, upper and lower lip: each viseme key moves the upper lip up by its own gap (mm).
mesh = bpy.data.meshes.new("VisemeHead")
mesh.from_pydata([(0, 0, 0), (0, 0, 0)], [], [])
head = bpy.data.objects.new("VisemeHead", mesh)
scene.collection.objects.link(head)
head.shape_key_add(name="Basis")
for name, gap in GAPS.items():
    head.shape_key_add(name=name, from_mix=False).data[0].co.z = gap / 1000.0
scene.threediface.character = head
layout = addon.engine.core.channels.ARKIT_LAYOUT
binding = addon.bridge.binding.bind_character(head, layout)
out["report"] = binding.report()
out["viseme_set"] = binding.mapping.viseme_set
gaps = []
for index, face in enumerate(CLIPS):
    face = np.asarray(face, np.float32)
    motion = addon.engine.core.motion.Motion(fps=30.0, face=face, head=np.zeros((len(face), 3), np.float32))
    take = bridge_takes.commit_takes(addon.bridge.binding.bind_character(head, layout), [motion], 1, [f"clip {index}"], [{}])[0]
    clip_gaps = []
    for frame in range(1, len(face) + 1):
        scene.frame_set(frame)
        evaluated = head.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
        clip_gaps.append(1000.0 * (evaluated.vertices[0].co.z - evaluated.vertices[1].co.z))
        head.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh_clear()
    gaps.append(clip_gaps)
out["gaps"] = gaps
emit(out)
"""


def test_a_viseme_only_head_closes_at_bilabials_as_often_as_the_arkit_head():
    from engine.core.channels import ARKIT_SPEECH_CHANNELS as CH
    from engine.research.datasets import load_split
    from engine.research.metrics import bilabial_closure_share, open_vowel_share
    from engine.rigs.conventions import OCULUS
    from engine.rigs.visemes import viseme_definitions
    from engine.speech.phonemes import lip_aperture_proxy

    clips = load_split(REPO / "tests" / "data" / "heldout", "test")[:6]
    definitions = viseme_definitions(OCULUS, CH)
    # The viseme keys' lip gap: the aperture of each viseme's own ARKit pose.
    gaps = {f"viseme_{v}": float(lip_aperture_proxy(definitions[v][None], CH)[0]) for v in OCULUS.visemes}
    run = run_snippet(_PRELUDE, _VISEMES, None, GAPS=gaps, CLIPS=[c.face.tolist() for c in clips], timeout=600)
    out = run.result
    assert out["viseme_set"] == "oculus" and "Lips through 15 oculus viseme keys" in out["report"], out["report"]
    scores = {"viseme": {"closure": [], "open": []}, "arkit": {"closure": [], "open": []}}
    for clip, gap in zip(clips, out["gaps"]):
        for head, aperture in (("viseme", np.asarray(gap)), ("arkit", lip_aperture_proxy(clip.face, CH))):
            scores[head]["closure"].append(bilabial_closure_share(aperture, clip.phones))
            scores[head]["open"].append(open_vowel_share(aperture, clip.phones))
    for metric in ("closure", "open"):
        viseme, arkit = np.nanmean(scores["viseme"][metric]), np.nanmean(scores["arkit"][metric])
        assert viseme >= arkit - 0.05, (metric, viseme, arkit)
    assert np.nanmean(scores["viseme"]["closure"]) >= 0.9
