"""Dialogue in bulk without Blender: `python -m engine batch --dir LINES/ --out-dir D --format F`.

A folder of three short lines (one broken, one with a transcript) gives two outputs and one
failure sentence; a rerun skips both; --overwrite remakes them; outputs stay inside --out-dir.
"""
import json
import re

import numpy as np
import pytest
import soundfile
import torch

from engine import command_line
from engine.core.batch import dialogue_lines
from engine.core.channels import ChannelLayout
from engine.core.errors import UserError
from engine.models.checkpoint import save_model
from engine.models.model import TalkingHeadModel


@pytest.fixture(scope="module")
def model_folder(tmp_path_factory):
    torch.manual_seed(3)
    model = TalkingHeadModel.create(ChannelLayout("arkit", ("jawOpen", "mouthClose", "mouthSmile_L")), ["a"],
                                    face_config={"ch": 16, "mults": [1, 2]}, head_config={"ch": 8, "mults": [1, 2, 2]})
    return save_model(model, tmp_path_factory.mktemp("model") / "tiny")


def dialogue_folder(folder):
    """line_a.wav (with line_a.txt), line_b.wav (not audio at all), line_c.flac; and a note."""
    folder.mkdir()
    t = np.arange(8000) / 16000
    soundfile.write(folder / "line_a.wav", (0.3 * np.sin(2 * np.pi * 180 * t)).astype(np.float32), 16000)
    (folder / "line_a.txt").write_text("Bob may pay.")
    (folder / "line_b.wav").write_bytes(b"RIFF this is no wave file at all" * 4)
    soundfile.write(folder / "line_c.flac", (0.2 * np.sin(2 * np.pi * 220 * t)).astype(np.float32), 16000)
    (folder / "notes.md").write_text("not a line")
    return folder


def batch(capsys, *argv):
    status = command_line.main(["batch", *argv, "--steps", "1"])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_a_folder_of_lines_gives_one_file_each_reports_the_broken_one_and_skips_on_rerun(capsys, tmp_path, model_folder):
    lines = dialogue_folder(tmp_path / "lines")
    out = tmp_path / "out"
    args = ("--dir", str(lines), "--out-dir", str(out), "--format", "json", "--model", str(model_folder))
    status, stdout, stderr = batch(capsys, *args)
    assert status == 1, (stdout, stderr)
    assert sorted(p.name for p in out.iterdir()) == ["line_a.json", "line_c.json"]
    failures = [line for line in stderr.splitlines() if not line.startswith("note: ")]  # the transcript's note
    assert len(failures) == 1 and failures[0].startswith("[2/3] line_b.wav: failed: "), stderr
    sentence = failures[0].removeprefix("[2/3] line_b.wav: failed: ")
    assert sentence.endswith(".") and "Traceback" not in stderr and not re.search(r"[.!?] +[A-Z]", sentence)
    assert "line_b.wav" in sentence
    assert stdout.splitlines()[0].startswith("[1/3] line_a.wav: ")
    assert stdout.splitlines()[-1] == "2 made, 0 skipped (already done), 1 failed, of 3 lines."
    doc = json.loads((out / "line_a.json").read_text())
    assert doc["meta"]["transcript"]["message"] or doc["meta"]["transcript"]["used"]  # the .txt was read
    assert "transcript" not in json.loads((out / "line_c.json").read_text())["meta"]
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    status, stdout, stderr = batch(capsys, *args)
    assert status == 1
    assert "[1/3] line_a.wav: skipped, already done" in stdout and "[3/3] line_c.flac: skipped" in stdout
    assert stdout.splitlines()[-1] == "0 made, 2 skipped (already done), 1 failed, of 3 lines."
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps

    status, stdout, _ = batch(capsys, *args, "--overwrite")
    assert stdout.splitlines()[-1].startswith("2 made, 0 skipped")


def test_csv_and_npz_formats(capsys, tmp_path, model_folder):
    lines = tmp_path / "lines"
    lines.mkdir()
    soundfile.write(lines / "only.wav", np.zeros(4000, np.float32), 16000)
    for fmt in ("csv", "npz"):
        status, stdout, stderr = batch(capsys, "--dir", str(lines), "--out-dir", str(tmp_path / fmt),
                                       "--format", fmt, "--model", str(model_folder))
        assert status == 0, stderr
        assert [p.name for p in (tmp_path / fmt).iterdir()] == [f"only.{fmt}"]


def test_folder_mistakes_are_one_sentence_before_any_work(capsys, tmp_path, model_folder):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "read_me.txt").write_text("no audio here")
    for folder, fragment in ((tmp_path / "missing", "does not exist"), (empty, "holds no audio files")):
        status, stdout, stderr = batch(capsys, "--dir", str(folder), "--out-dir", str(tmp_path / "o"),
                                       "--model", str(model_folder))
        assert status == 2 and stdout == "" and fragment in stderr and stderr.count("\n") == 1, stderr
    status, _, stderr = batch(capsys, "--dir", str(empty), "--out-dir", str(tmp_path / "o"), "--transcript", "hi")
    assert status == 2 and "leave out --transcript" in stderr


def test_outputs_never_leave_the_output_folder(tmp_path):
    lines = tmp_path / "lines"
    lines.mkdir()
    (lines / "a.wav").write_bytes(b"x")
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.csv").symlink_to(tmp_path / "elsewhere.csv")  # a planted link must not be written through
    with pytest.raises(UserError, match="outside"):
        dialogue_lines(lines, out, ".csv")
    assert [line.out for line in dialogue_lines(lines, out, ".json")] == [out.resolve() / "a.json"]
