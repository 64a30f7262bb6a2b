"""Dialogue in bulk through the installed extension (issue 21, deliverable 5):
`blender --command threediface batch --dir LINES/ ...` makes every audio file of a folder into
takes of one .blend or into one file per line, says how far it is, skips what is done, and
reports a broken line in one sentence without stopping."""
import json
from pathlib import Path

import pytest

from robustness_support import assert_one_sentence, blender

pytestmark = pytest.mark.blender


_BATCH = r"""
import contextlib, io
def run(argv):
    text, errors = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.redirect_stderr(errors):
        status = addon.batch_command.main(argv)
    return [status, text.getvalue(), errors.getvalue()]

lines = f"{FOLDER}/lines"
os.makedirs(lines)
write_wav(f"{lines}/01_hello.wav", 0.6, seed=1)
with open(f"{lines}/01_hello.txt", "w") as handle:
    handle.write("Bob may pay.")
with open(f"{lines}/02_broken.wav", "wb") as handle:
    handle.write(b"RIFF no wave in here" * 8)
write_wav(f"{lines}/03_bye.flac", 0.5, seed=2, subtype="PCM_16", fmt="FLAC")
scene = fresh_scene(fps=24)
head, rig = add_head()
bpy.ops.wm.save_as_mainfile(filepath=f"{FOLDER}/dialogue.blend")
common = ["--dir", lines, "--character", "3DiFACE_DemoHead", "--model", "tiny", "--takes", "1", "--steps", "2"]
out = {"csv": run(["batch", "--blend", f"{FOLDER}/dialogue.blend", "--out-dir", f"{FOLDER}/csv", "--format", "csv", *common])}
out["csv_again"] = run(["batch", "--blend", f"{FOLDER}/dialogue.blend", "--out-dir", f"{FOLDER}/csv", "--format", "csv", *common])
out["blend_state"] = file_state(f"{FOLDER}/dialogue.blend")
out["into_blend"] = run(["batch", "--blend", f"{FOLDER}/dialogue.blend", *common])
out["into_blend_again"] = run(["batch", "--blend", f"{FOLDER}/dialogue.blend", *common])
bpy.ops.wm.open_mainfile(filepath=f"{FOLDER}/dialogue.blend")
head = bpy.data.objects["3DiFACE_DemoHead"]
out["takes"] = [[bridge_takes.take_record(bpy.data.actions[t]).audio, bridge_takes.take_record(bpy.data.actions[t]).transcript_source]
                for t in takes_of(head)]
editor = bpy.context.scene.sequence_editor
out["strips"] = sorted([s.name, s.mute] for s in editor.strips_all)
out["demo"] = run(["batch", "--dir", lines, "--out-dir", f"{FOLDER}/demo", "--format", "json", "--model", "tiny", "--steps", "2", "--takes", "1"])
out["refused"] = [run(["batch", "--dir", f"{FOLDER}/nowhere", "--out-dir", f"{FOLDER}/x", *common[2:]]),
                  run(["batch", "--dir", lines, "--format", "csv", *common[2:]])]
emit(out)
"""


def _failures(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ": failed: " in line]


def test_a_folder_of_lines_becomes_files_or_takes_and_a_rerun_skips_them(tiny_model, tmp_path):
    out = blender(_BATCH, tiny_model, FOLDER=str(tmp_path), timeout=600)
    status, stdout, stderr = out["csv"]
    assert status == 1, (stdout, stderr)
    assert sorted(p.name for p in (tmp_path / "csv").iterdir()) == ["01_hello.csv", "03_bye.csv"]
    (failure,) = _failures(stderr)
    assert failure.startswith("[2/3] 02_broken.wav: failed: ")
    assert_one_sentence(failure.split(": failed: ", 1)[1])
    progress = [line for line in stdout.splitlines() if line.startswith("[")]  # Blender prints the operators' reports too
    assert [line[:12] for line in progress] == ["[1/3] 01_hel", "[3/3] 03_bye"]
    assert stdout.splitlines()[-1] == "2 made, 0 skipped (already done), 1 failed, of 3 lines."
    assert (tmp_path / "csv" / "01_hello.csv").read_text().startswith("Timecode,BlendShapeCount,")
    status, stdout, stderr = out["csv_again"]
    assert status == 1 and stdout.splitlines()[-1] == "0 made, 2 skipped (already done), 1 failed, of 3 lines."
    assert out["blend_state"] is not None  # the per-file runs never saved over the source .blend

    status, stdout, stderr = out["into_blend"]
    assert status == 1 and "2 made" in stdout and f"wrote {tmp_path / 'dialogue.blend'}" in stdout, (stdout, stderr)
    assert len(_failures(stderr)) == 1
    status, stdout, _ = out["into_blend_again"]
    assert status == 1 and stdout.splitlines()[-1].startswith("0 made, 2 skipped"), stdout
    audio = [Path(a).name for a, _ in out["takes"]]
    assert audio == ["01_hello.wav", "03_bye.flac"]
    # Only the first line had a transcript; the other's bilabials come from recognition (the Automatic source).
    assert out["takes"][0][1] == "the Transcript field" and out["takes"][1][1] == "speech recognition"
    assert [mute for _, mute in out["strips"]] == [True, False]  # the latest line plays, the others wait muted

    status, stdout, stderr = out["demo"]
    assert status == 1 and sorted(p.name for p in (tmp_path / "demo").iterdir()) == ["01_hello.json", "03_bye.json"]
    assert json.loads((tmp_path / "demo" / "01_hello.json").read_text())["format"] == "3diface-arkit-take"
    for status, stdout, stderr in out["refused"]:
        assert status == 1 and stdout == "" and stderr.startswith("error: ") and stderr.count("\n") == 1, stderr
        assert_one_sentence(stderr.removeprefix("error: ").strip())
