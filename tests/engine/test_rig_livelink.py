"""Takes as Live Link Face CSV and ARKit JSON: the real layout, round trips, one-sentence refusals."""
import csv
import json

import numpy as np
import pytest

from engine.core.channels import ARKIT_LAYOUT, ChannelLayout
from engine.core.errors import UserError
from engine.core.motion import Motion
from engine.rigs.livelink import (CSV_HEADER, axis_angle_to_ypr, parse_live_link_csv, read_live_link_csv,
                                  read_take_json, take_from_motion, timecode, write_live_link_csv, write_take_json,
                                  ypr_to_axis_angle)

# The header of a Live Link Face recording, column for column.
RECORDED_HEADER = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,"
    "EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,"
    "EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,"
    "MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,"
    "MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,"
    "MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,"
    "CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,"
    "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll"
)


def _motion(fps=30.0, seconds=2.5, seed=0):
    rng = np.random.default_rng(seed)
    n = int(round(seconds * fps))
    return Motion(fps, rng.uniform(0, 1, (n, len(ARKIT_LAYOUT.face))).astype(np.float32),
                  rng.normal(0, 0.15, (n, 3)).astype(np.float32))


def test_the_header_is_live_link_faces_own():
    assert ",".join(CSV_HEADER) == RECORDED_HEADER


@pytest.mark.parametrize("fps", [24.0, 25.0, 29.97, 30.0, 60.0])
def test_csv_round_trip_keeps_every_value_to_the_csv_precision(tmp_path, fps):
    motion = _motion(fps)
    path = write_live_link_csv(tmp_path / "take.csv", take_from_motion(motion, ARKIT_LAYOUT), start_seconds=36000.5)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == list(CSV_HEADER) and rows[1][1] == "61" and len(rows) == motion.n_frames + 1
    assert rows[1][0].startswith("10:00:00:")
    take = read_live_link_csv(path)
    back, missing = take.to_motion(ARKIT_LAYOUT)
    assert take.fps == fps and not take.resampled and missing == [] and back.n_frames == motion.n_frames
    np.testing.assert_allclose(back.face, motion.face, atol=6e-7)
    np.testing.assert_allclose(back.head, motion.head, atol=2e-6)


def test_json_round_trip(tmp_path):
    motion = _motion(25.0)
    path = write_take_json(tmp_path / "take.json", take_from_motion(motion, ARKIT_LAYOUT))
    doc = json.loads(path.read_text())
    assert doc["blendshapes"][0] == "eyeBlinkLeft" and len(doc["weights"][0]) == 52
    back, missing = read_take_json(path).to_motion(ARKIT_LAYOUT)
    assert missing == [] and back.fps == 25.0
    np.testing.assert_allclose(back.face, motion.face, atol=6e-7)
    np.testing.assert_allclose(back.head, motion.head, atol=2e-6)


def test_head_angles_are_yaw_about_up_pitch_about_side_roll_about_forward():
    ypr = axis_angle_to_ypr(np.array([[0.0, 0.2, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.2]]))
    np.testing.assert_allclose(ypr, 0.2 * np.eye(3), atol=1e-12)
    rotations = np.random.default_rng(1).normal(0, 0.4, (50, 3))
    np.testing.assert_allclose(ypr_to_axis_angle(axis_angle_to_ypr(rotations)), rotations, atol=1e-12)


def test_timecodes_give_the_frame_rate_and_dropped_frames_are_filled():
    assert timecode(3600 * 10 + 1.5, 60) == "10:00:01:30.000"
    lines = ["Timecode,BlendShapeCount,JawOpen,MouthClose,HeadYaw,SomethingElse"]
    frames = [0, 1, 2, 4, 5] + list(range(6, 70))  # frame 3 was dropped
    for f in frames:
        lines.append(f"00:00:{f // 60:02d}:{f % 60:02d}.000,61,{f / 100:.3f},0.5,0.1,7")
    take = parse_live_link_csv("\n".join(lines), "phone.csv")
    assert take.fps == 60.0 and take.resampled and take.n_frames == 70 and take.ignored_columns == ["SomethingElse"]
    motion, missing = take.to_motion(ChannelLayout("arkit", ("jawOpen", "mouthClose", "mouthSmile_L")))
    assert missing == ["mouthSmile_L"]
    np.testing.assert_allclose(motion.face[:, 0], np.arange(70) / 100, atol=1e-9)  # frame 3 interpolated
    # Apple's camelCase and plain seconds are read too.
    take = parse_live_link_csv("Timecode,jawOpen\n0.0,0.1\n0.04,0.2\n0.08,0.3\n", "other.csv")
    assert take.fps == 25.0 and take.present == ("jawOpen",)


@pytest.mark.parametrize("text, says", [
    ("", "no frames"),
    ("Frame,JawOpen\n1,0.5\n", "Timecode column"),
    ("Timecode,Foo\n00:00:00:00.000,1\n", "none of ARKit"),
    ("Timecode,JawOpen,jawopen\n00:00:00:00.000,1,1\n", "twice"),
    ("Timecode,JawOpen\n00:00:00:00.000,abc\n", "Row 2 .* 'abc' in column JawOpen"),
    ("Timecode,JawOpen\n00:00:00:00.000,nan\n", "not a number"),
    ("Timecode,JawOpen\n00:00:00:00.000,0.1,0.2\n", "Row 2 .* 3 fields"),
    ("Timecode,JawOpen\nnoon,0.1\n", "timecode 'noon'"),
    ("Timecode,JawOpen\n00:00:00:01.000,0.1\n00:00:00:01.000,0.2\n", "do not increase at row 3"),
    ("Timecode,JawOpen\n00:00:00:00.000,0.1\n0.5,0.2\n", "mixes"),
    ("Timecode," + ",".join(f"c{i}" for i in range(600)) + "\n", "601 columns"),
    ("Timecode,JawOpen\n", "no frames"),
], ids=lambda value: value[:30] if isinstance(value, str) else None)
def test_a_broken_csv_gets_one_sentence(text, says):
    with pytest.raises(UserError, match=says) as info:
        parse_live_link_csv(text, "bad.csv")
    assert "\n" not in str(info.value)


def test_files_are_checked_before_they_are_read(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        read_live_link_csv(tmp_path / "missing.csv")
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(UserError, match="UTF-8"):
        read_live_link_csv(tmp_path / "bin.csv")
    (tmp_path / "t.json").write_text(json.dumps({"format": "3diface-arkit-take", "version": 1, "fps": 30,
                                                  "blendshapes": ["jawOpen", "notAShape"], "weights": [[0, 0]]}))
    with pytest.raises(UserError, match="not ARKit's"):
        read_take_json(tmp_path / "t.json")
    (tmp_path / "t.json").write_text(json.dumps({"format": "3diface-arkit-take", "version": 1, "fps": 30,
                                                  "blendshapes": ["jawOpen"], "weights": [[0.1], ["x"]]}))
    with pytest.raises(UserError, match="not numbers"):
        read_take_json(tmp_path / "t.json")


def test_hostile_json_takes_get_one_sentence(tmp_path):
    path = tmp_path / "t.json"
    for text in ('{"format": "3diface-arkit-take", "version": ' + "9" * 5000 + "}", "[" * 100000, "{",
                 '{"format": "3diface-arkit-take", "version": 1, "fps": 1e999, "blendshapes": ["jawOpen"]}',
                 '{"format": "3diface-arkit-take", "version": 1, "fps": 30, "blendshapes": [["jawOpen"]]}',
                 '{"format": "3diface-arkit-take", "version": 1, "fps": 30, "blendshapes": ["jawOpen"],'
                 ' "weights": [[0.1]], "head": {"units": "degrees", "values": [[0, 0, 0]]}}'):
        path.write_text(text)
        with pytest.raises(UserError):
            read_take_json(path)
