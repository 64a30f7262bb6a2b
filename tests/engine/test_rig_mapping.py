"""Key mappings for the animator's own character: presets bind, files reload, keys read back."""
import json

import numpy as np
import pytest

from engine.core.channels import ARKIT_SPEECH_CHANNELS
from engine.core.errors import UserError
from engine.rigs.conventions import ARKIT_CHANNELS, PRESETS, detect_viseme_set
from engine.rigs.mapping import (KeyMapping, Target, auto_mapping, load_mapping, mapping_from_text, meshes_driven,
                                 rank_face_meshes,
                                 missing_lip_sync, save_mapping)
from engine.rigs.names import ARKIT_52, apple_name, match_shape_key, model_channel_name, normalized_channel_name

SPEECH = list(ARKIT_SPEECH_CHANNELS)


# ----- names -----------------------------------------------------------------------------------
def test_the_52_arkit_names_convert_between_apple_and_model_spelling():
    assert len(ARKIT_52) == len(set(ARKIT_52)) == 52
    assert model_channel_name("mouthSmileLeft") == "mouthSmile_L" and apple_name("eyeBlink_R") == "eyeBlinkRight"
    assert model_channel_name("mouthLeft") == "mouthLeft" and model_channel_name("jawRight") == "jawRight"
    assert set(SPEECH) <= set(ARKIT_CHANNELS)
    assert all(apple_name(model_channel_name(a)) == a for a in ARKIT_52)


@pytest.mark.parametrize("key", ["mouthSmile_L", "mouthSmileLeft", "MouthSmile.L", "A38_Mouth_Smile_Left",
                                 "head:mouthSmile_L", "MouthSmileLeft", "mouth_smile_left"])
def test_side_and_prefix_spellings_of_one_shape_match(key):
    assert match_shape_key("mouthSmile_L", ["Basis", "mouthSmile_R", key]) == key


def test_words_that_end_like_a_side_keep_their_letters():
    assert normalized_channel_name("mouthRollUpper") == "mouthrollupper"
    assert match_shape_key("mouthRoll_R", ["mouthRollUpper"]) is None
    assert match_shape_key("jawOpen", ["JawOpen", "jawOpen"]) == "jawOpen"  # the exact name first


# ----- presets ---------------------------------------------------------------------------------
def _keys_of(preset_name):
    preset = next(p for p in PRESETS if p.name == preset_name)
    return [name for candidates in preset.targets.values() for name, _ in candidates]


@pytest.mark.parametrize("preset", [p.name for p in PRESETS])
def test_each_preset_binds_a_character_named_its_way(preset):
    keys = ["Basis", *_keys_of(preset)]
    mapping, report = auto_mapping(SPEECH, keys)
    # Another preset may tie (CC3+ keys also match the plain ARKit rules); what matters is the
    # binding: every channel the preset names is mapped to the keys the preset gives it.
    expected = next(p for p in PRESETS if p.name == preset)
    for channel in SPEECH:
        want = {name for name, _ in expected.targets.get(channel, ())}
        got = {t.name for t in mapping.targets_of(channel)}
        assert want <= got or (not want and not got), (channel, want, got)


def test_a_ready_player_me_head_binds_apple_spelling_and_finds_its_visemes():
    keys = ["Basis", *ARKIT_52, *(f"viseme_{v}" for v in "sil PP FF TH DD kk CH SS nn RR aa E I O U".split())]
    mapping, report = auto_mapping(SPEECH, keys)
    assert report.missing == [] and mapping.targets_of("mouthSmile_L")[0].name == "mouthSmileLeft"
    viseme_set, found = detect_viseme_set(keys)
    assert viseme_set.name == "oculus" and found["PP"] == "viseme_PP" and len(found) == 15


def test_character_creator_4_splits_one_channel_over_several_keys():
    keys = ["Basis", "Jaw_Open", "Mouth_Close", "Brow_Raise_Inner_L", "Brow_Raise_Inner_R",
            "Mouth_Funnel_Up_L", "Mouth_Funnel_Up_R", "Mouth_Funnel_Down_L", "Mouth_Funnel_Down_R",
            "Mouth_Smile_L", "Mouth_Smile_R", "Mouth_Press_L", "Mouth_Press_R"]
    mapping, report = auto_mapping(SPEECH, keys)
    assert report.preset == "cc4"
    assert {t.name for t in mapping.targets_of("browInnerUp")} == {"Brow_Raise_Inner_L", "Brow_Raise_Inner_R"}
    assert len(mapping.targets_of("mouthFunnel")) == 4 and missing_lip_sync(mapping) == []


def test_daz_and_mixamo_names_bind():
    daz8, _ = auto_mapping(SPEECH, ["facs_jnt_JawOpen", "facs_bs_MouthClose_div2", "facs_bs_MouthSmileLeft_div2",
                                    "facs_ctrl_BrowInnerUp", "facs_jnt_EyeBlinkLeft"])
    assert daz8.targets_of("jawOpen")[0].name == "facs_jnt_JawOpen"
    assert daz8.targets_of("mouthSmile_L")[0].name == "facs_bs_MouthSmileLeft_div2"
    daz9, _ = auto_mapping(SPEECH, ["facs_bs_JawOpen", *(f"facs_bs_MouthClose{v}{s}" for v in ("Upper", "Lower")
                                                         for s in ("Left", "Right"))])
    assert len(daz9.targets_of("mouthClose")) == 4
    mixamo, report = auto_mapping(SPEECH, ["Mix::MouthOpen", "Mix::Smile_Left", "Mix::Smile_Right", "Mix::Blink_Left",
                                           "Mix::UpperLipIn", "Mix::LowerLipIn"])
    assert report.preset == "mixamo" and mixamo.targets_of("jawOpen")[0].name == "Mix::MouthOpen"
    assert missing_lip_sync(mixamo) == ["mouthClose"]  # Fuse has no closing shape: the user is told


def test_a_character_with_its_own_names_gets_what_matches_and_a_lip_sync_warning():
    mapping, report = auto_mapping(SPEECH, ["Basis", "AH", "OH", "eye_close", "Key 7"])
    assert mapping.channels == {} and set(missing_lip_sync(mapping)) == {"jawOpen", "mouthClose"}
    with pytest.raises(UserError, match="Unknown mapping preset"):
        auto_mapping(SPEECH, ["jawOpen"], preset="nope")


def test_name_matching_never_gives_one_key_to_two_channels():
    mapping, _ = auto_mapping(["mouthSmile_L", "mouthSmileLeft"], ["mouthSmile_L"])
    assert [c for c, ts in mapping.channels.items() if ts] == ["mouthSmile_L"]


# ----- forward, exactness and read-back ----------------------------------------------------------
def _vrm_like():
    return KeyMapping({"jawOpen": (Target("Jaw_Open"),),
                       "browInnerUp": (Target("Brow_L"), Target("Brow_R", 2.0)),
                       "eyeBlink_L": (Target("Blink", 0.5),), "eyeBlink_R": (Target("Blink", 0.5),),
                       "mouthClose": (Target("jaw", -0.2, bone=True, axis="rot_x"),)})


def test_apply_is_linear_and_sums_channels_that_share_a_key():
    mapping = _vrm_like()
    channels = ["jawOpen", "browInnerUp", "eyeBlink_L", "eyeBlink_R", "mouthClose", "cheekPuff"]
    values = np.array([[0.5, 0.2, 1.0, 0.0, 0.3, 0.9]])
    out = mapping.apply(values, channels)
    assert out["Jaw_Open"][0] == pytest.approx(0.5) and out["Brow_R"][0] == pytest.approx(0.4)
    assert out["Blink"][0] == pytest.approx(0.5) and out["jaw:rot_x"][0] == pytest.approx(-0.06)
    assert mapping.exactness(channels) == {"jawOpen": "exact", "browInnerUp": "mean", "eyeBlink_L": "shared",
                                           "eyeBlink_R": "shared", "mouthClose": "exact", "cheekPuff": "unmapped"}


def test_read_back_inverts_exact_mappings_and_refuses_to_guess_shared_ones():
    mapping = _vrm_like()
    channels = ["jawOpen", "browInnerUp", "eyeBlink_L", "eyeBlink_R", "mouthClose"]
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 1, (6, len(channels)))
    keys = mapping.apply(truth, channels)
    masks = {a: np.ones(6, bool) for a in keys}
    masks["Jaw_Open"][2] = False  # the animator keyed jawOpen everywhere but frame 2
    values, known = mapping.read_back(channels, keys, masks, 6)
    exact = [0, 1, 4]
    np.testing.assert_allclose(values[:, exact][known[:, exact]], truth[:, exact][known[:, exact]], atol=1e-6)
    assert not known[2, 0] and known[:, 1].all() and known[:, 4].all()
    assert not known[:, 2].any() and not known[:, 3].any()  # one Blink key cannot tell the eyes apart
    # browInnerUp's two keys disagree: the least-squares value lies between their readings.
    values, known = mapping.read_back(channels, {"Brow_L": np.full(6, 0.2), "Brow_R": np.full(6, 1.0)}, {}, 6)
    assert known[:, 1].all() and 0.2 < values[0, 1] < 0.5 and not known[:, 0].any()


# ----- files -----------------------------------------------------------------------------------
def test_a_saved_mapping_reloads_identically(tmp_path):
    mapping = _vrm_like()
    mapping.neck_bone, mapping.name = "Neck", "studio family A"
    path = save_mapping(mapping, tmp_path / "family.json")
    again = load_mapping(path, known_channels=SPEECH)
    assert again.channels == mapping.channels and again.neck_bone == "Neck" and again.name == "studio family A"
    assert json.loads(path.read_text())["version"] == 1


@pytest.mark.parametrize("text, says", [
    ("[]", "JSON object"),
    ("{", "not valid JSON"),
    ("[" * 100000, "not valid JSON"),
    ('{"format": "other", "version": 1, "channels": {}}', "not a 3DiFACE key mapping"),
    ('{"format": "3diface-key-mapping", "version": 9, "channels": {}}', "update the extension"),
    ('{"format": "3diface-key-mapping", "version": true, "channels": {}}', "version"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": []}', "channels"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "J", "gain": 1e999}]}}', "finite"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "J", "gain": "1"}]}}', "finite"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "J", "gain": 1000}]}}', "within"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"bone": "jaw"}]}}', "axis"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "J", "bone": "j"}]}}', "either"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "J"}, {"key": "J"}]}}', "twice"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "\\u0007"}]}}', "control"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [{"key": "' + "x" * 64 + '"}]}}', "characters"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"notAChannel": []}}', "not a channel of this model"),
    ('{"format": "3diface-key-mapping", "version": 1, "channels": {"jawOpen": [' + ",".join(
        f'{{"key": "k{i}"}}' for i in range(17)) + "]}}", "targets; the most"),
])
def test_a_broken_or_hostile_mapping_gets_one_sentence(text, says):
    with pytest.raises(UserError, match=says) as info:
        mapping_from_text(text, known_channels=SPEECH)
    assert "\n" not in str(info.value)


def test_a_huge_or_odd_mapping_file_is_refused_before_it_is_parsed(tmp_path):
    big = tmp_path / "big.json"
    big.write_text(" " * (300 * 1024) + "{}")
    with pytest.raises(UserError, match="larger than 256 KiB"):
        load_mapping(big)
    binary = tmp_path / "bin.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(UserError, match="UTF-8"):
        load_mapping(binary)
    with pytest.raises(UserError, match="folder"):
        load_mapping(tmp_path)


def test_hostile_values_in_odd_places_still_get_one_sentence():
    for text in ('{"format": "3diface-key-mapping", "version": 1, "channels": {}, "visemes": {"set": []}}',
                 '{"format": "3diface-key-mapping", "version": 1, "channels": {}, "visemes": {"set": "vrm", "keys": {"zz": []}}}',
                 '{"format": "3diface-key-mapping", "version": 1, "channels": {}, "preset": ["x"]}',
                 '{"format": "3diface-key-mapping", "version": 1, "channels": {}, "neck_bone": 7}',
                 '{"format": "3diface-key-mapping", "version": ' + "9" * 5000 + ', "channels": {}}'):
        with pytest.raises(UserError):
            mapping_from_text(text)


# ----- viseme characters and meshes -------------------------------------------------------------
VISEME_KEYS = ["Basis", *(f"viseme_{v}" for v in "sil PP FF TH DD kk CH SS nn RR aa E I O U".split()), "eyeBlinkLeft"]


def test_a_viseme_only_head_binds_its_visemes_and_is_not_warned_about_lip_sync(tmp_path):
    mapping, report = auto_mapping(SPEECH, VISEME_KEYS)
    assert report.viseme_set == "oculus" and mapping.lips_by_visemes and missing_lip_sync(mapping) == []
    assert mapping.targets_of("eyeBlink_L")[0].name == "eyeBlinkLeft"
    # Generated channels reach the viseme keys: a bilabial pose drives viseme_PP.
    from engine.speech.phonemes import viseme_target
    face = np.stack([viseme_target(p, ARKIT_SPEECH_CHANNELS) for p in ("SIL", "M", "AA")])
    values = mapping.key_values(face, SPEECH)
    assert values["viseme_PP"][1] > 0.9 and values["viseme_aa"][2] > 0.5 and values["viseme_sil"][0] > 0.9
    again = load_mapping(save_mapping(mapping, tmp_path / "rpm.json"), known_channels=SPEECH)
    assert again.viseme_set == "oculus" and again.visemes == mapping.visemes
    # A head with ARKit lip keys keeps them: its viseme keys are left alone.
    arkit, report = auto_mapping(SPEECH, ["Basis", *ARKIT_52, *VISEME_KEYS[1:]])
    assert report.viseme_set == "" and not arkit.visemes


def test_the_face_mesh_is_the_one_with_most_mapped_keys_and_every_carrier_is_driven():
    meshes = {"Body": [], "EyeLeft": ["Basis", "eyeBlinkLeft", "eyeLookInLeft"],
              "Head": ["Basis", *ARKIT_52], "Teeth": ["Basis", "jawOpen", "mouthClose", "tongueOut"]}
    ranked = rank_face_meshes(SPEECH, meshes)
    assert ranked[0][0] == "Head" and ranked[-1] == ("Body", 0)
    mapping, _ = auto_mapping(SPEECH, meshes["Head"])
    driven = meshes_driven(mapping, meshes)
    assert set(driven) == {"Head", "Teeth", "EyeLeft"} and driven["Teeth"] == ["jawOpen", "mouthClose"]
    assert rank_face_meshes(mapping, meshes)[0][0] == "Head"


def test_neck_bones_are_found_by_known_names_then_by_word_nearest_the_root():
    from engine.rigs.names import JAW_BONE_NAMES, NECK_BONE_NAMES, bone_candidates, find_bone

    mixamo = ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Neck", "mixamorig:Head"]
    assert find_bone(mixamo, [0, 1, 2, 3], NECK_BONE_NAMES, "neck") == "mixamorig:Neck"
    custom = ["root", "spine", "NeckLower", "NeckUpper", "head_end"]
    assert bone_candidates(custom, [0, 1, 2, 3, 4], NECK_BONE_NAMES, "neck") == ["NeckLower", "NeckUpper"]
    assert find_bone(["root", "Head"], [0, 1], NECK_BONE_NAMES, "neck") is None
    assert find_bone(["root", "JAW"], [0, 1], JAW_BONE_NAMES, "jaw") == "JAW"


def test_a_ready_player_me_avatar_binds_its_head_not_an_eye():
    # Every mesh repeats all 52 keys: the head wins by its size, whatever the names' order.
    keys = ["Basis", *ARKIT_52]
    meshes = {"EyeLeft": keys, "EyeRight": keys, "Wolf3D_Head": keys, "Wolf3D_Teeth": keys}
    sizes = {"EyeLeft": 300, "EyeRight": 300, "Wolf3D_Head": 4000, "Wolf3D_Teeth": 800}
    assert rank_face_meshes(SPEECH, meshes, sizes)[0][0] == "Wolf3D_Head"
    mapping, _ = auto_mapping(SPEECH, keys)
    assert set(meshes_driven(mapping, meshes)) == set(meshes)
