"""The take record's one schema: a take's property read back as typed fields (no scene needed)."""
import pytest

import in_process  # noqa: F401  (the repository root as the package `threediface`)
from threediface.app.transcript import report_lines
from threediface.bridge.take_record import TakeRecord
from threediface.engine.core.errors import UserError

GENERATED = {"serial": 3, "start_frame": 10.0, "fps": 24.0, "frames": 48, "layout": ["jawOpen", "mouthClose"],
             "created": "2026-12-17T20:00:00+00:00", "key": "Key", "armature": None, "mode": "generate",
             "seed": 7, "guidance": 0.5, "steps": 10, "model": "default", "layout_kind": "arkit",
             "audio": "/tmp/speech.wav", "audio_start_frame": 10.0}


def test_a_generated_takes_record_reads_back_its_fields_and_span():
    record = TakeRecord.from_metadata(GENERATED | {"note": "a script's own key"})
    assert (record.serial, record.seed, record.guidance, record.layout) == (3, 7, 0.5, ("jawOpen", "mouthClose"))
    assert record.span() == (10, 57) and record.range_start is None and record.parent is None
    assert record.other == {"note": "a script's own key"}


def test_a_record_without_frames_has_no_span():
    with pytest.raises(UserError, match="ends before it starts"):
        TakeRecord.from_metadata({"start_frame": 5.0, "frames": 0}).span()


def test_the_transcript_part_becomes_the_report_and_a_run_without_one_says_nothing():
    assert report_lines(TakeRecord.from_metadata(GENERATED)) == []
    used = {"transcript_used": True, "transcript_source": "speech.txt", "transcript_words": 12,
            "transcript_guessed": "Zorblax", "transcript_message": ""}
    assert report_lines(TakeRecord.from_metadata(GENERATED | used)) == [
        ('INFO', "The transcript from speech.txt was used: 12 words aligned, their lip closures pinned."),
        ('WARNING', "Not in the dictionary (pronunciation guessed): Zorblax.")]
    refused = {"transcript_used": False, "transcript_source": "the Transcript field",
               "transcript_message": "no speech was found."}
    assert report_lines(TakeRecord.from_metadata(refused)) == [
        ('WARNING', "The transcript from the Transcript field was not used: no speech was found.")]
