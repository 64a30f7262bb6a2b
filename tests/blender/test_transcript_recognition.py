"""Speech recognition in the Transcript section, with the installed extension in a sandboxed Blender.

Without a typed or .txt transcript, Generate and Regenerate Range pin the bilabials pocketsphinx
recognises in the audio (app/transcript.py, engine/speech/recognition.py). A stand-in recogniser
with known phones on a synthetic clip fixes where the closures must be; on a real recording of
the development set (skipped when ../shared/real_speech_dev is absent) the engine's own
recognition in this test process says where. A tiny random model drives the runs, so exact
closures come from the pins, not from the model.
"""
import os
from pathlib import Path

import numpy as np
import pytest

from extension_sandbox import REPO_ROOT
from robustness_support import PRELUDE
from snippets import run_snippet, save_tiny_model
from test_transcript import CLOSURE_CHANNELS, nearest_frame, target

pytestmark = pytest.mark.blender

# The stand-in's hypothesis: "ma sub", an M at 0.40-0.55 s and a B at 1.25-1.40 s of the file.
STAND_IN_PHONES = [("SIL", 0.0, 0.4, 1.0, ""), ("M", 0.4, 0.55, 0.9, "ma"), ("AA", 0.55, 0.75, 0.9, "ma"),
                   ("SIL", 0.75, 1.0, 1.0, ""), ("S", 1.0, 1.1, 0.8, "sub"), ("AH", 1.1, 1.25, 0.8, "sub"),
                   ("B", 1.25, 1.4, 0.8, "sub"), ("SIL", 1.4, 2.5, 1.0, "")]
STRIP_START = 11


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    pytest.importorskip("torch")
    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")


_STAND_IN = PRELUDE + r"""
import contextlib, glob, io, sys
from importlib import import_module
from layout_probe import RecordingLayout
recognition = addon.engine.speech.recognition
app_transcript = addon.app.transcript

class StandIn:
    # A recogniser with known phones, stepped like the real one; counts and watches its runs.
    def __init__(self):
        self.calls, self.closed, self.lengths = 0, 0, []

    def steps(self, samples):
        self.calls += 1
        self.lengths.append(len(samples))
        try:
            yield 0.5
            yield 1.0
        except GeneratorExit:
            self.closed += 1
            raise
        return recognition.Recognition("ma sub", tuple(recognition.RecognisedPhone(*p) for p in PHONES), ())

stand_in = StandIn()
recognition._shared_recogniser = stand_in
out = {}
scene = fresh_scene(24)
head, _ = add_head()
bpy.ops.threediface.add_sound_strip(filepath=CLIP, frame_start=STRIP_START)
scene.timeline_markers.new("Animator Cue", frame=40)
settings = scene.threediface
out["default_source"] = settings.transcript_source

def newest():
    return addon.bridge.takes.list_takes(head.data.shape_keys)[-1]

def face(action):
    slot = next(slot for slot in action.slots if slot.target_id_type == "KEY")
    bag = compat.channelbag_for_slot(action, slot)
    result = {}
    for name in CHANNELS:
        co = fcurve_io.key_field(bag.fcurves.find(fcurve_io.shape_key_data_path(name)), "co", np.float32, 2)
        result[name] = {str(int(f)): float(v) for f, v in co}
    return result

def panel():
    layout = RecordingLayout()
    addon.panels.transcript_panel.THREEDIFACE_PT_transcript.draw(SimpleNamespace(layout=layout), bpy.context)
    return {"texts": layout.texts, "operators": layout.operators, "props": layout.props}

# Generate with the default source and an empty field: the stand-in's bilabials are pinned.
out["generate"] = call(bpy.ops.threediface.generate)
take = newest()
out["face"], out["meta"] = face(take), bridge_takes.take_metadata(take)
out["markers"] = sorted([m.name, m.frame] for m in scene.timeline_markers)
out["lengths"] = list(stand_in.lengths)
out["cache_files"] = len(glob.glob(os.path.join(app_transcript.recognition_cache().folder, "*.json")))
out["panel"] = panel()

# Regenerate Range: pins inside the range only, the animator's key wins, the audio is not recognised again.
key = head.data.shape_keys
key.key_blocks["jawOpen"].value = 0.8
key.key_blocks["jawOpen"].keyframe_insert("value", frame=KEYED)
settings.range_start, settings.range_end = RANGE
out["regenerate"] = call(bpy.ops.threediface.regenerate_range)
new = newest()
out["regenerated"], out["source"] = face(new), face(take)
out["regenerated_meta"] = bridge_takes.take_metadata(new)
out["calls_after_regenerate"] = stand_in.calls

# The audio alone, for comparison.
settings.transcript_source = "NONE"
call(bpy.ops.threediface.generate)
audio_only = newest()
out["audio_only"] = face(audio_only)
settings.transcript_source = "AUTO"

# The copy button fills the field (from the take the panel shows) for correcting.
addon.app.takes.activate_take_named(scene, take.name)
out["copy"] = call(bpy.ops.threediface.copy_recognised_text)
out["field"] = settings.transcript
settings.transcript, settings.transcript_source = "", "RECOGNISE"
addon.app.takes.activate_take_named(scene, audio_only.name)  # a take speech recognition did not make
out["copy_without_recognition"] = call(bpy.ops.threediface.copy_recognised_text)

# Cancel (what ESC does: the session closed after its first step) leaves the file as it was.
app_transcript._cache = recognition.RecognitionCache()  # forget it, so the stand-in runs again
before = fingerprint()
session = addon.app.generate.start_session(addon.app.generate.make_plan(bpy.context, "generate"))
out["cancel_status"] = [session.status]
session.advance(0.0)
out["cancel_status"].append(session.status)
session.close()
out["cancel_diff"] = fingerprint_diff(before, fingerprint())
out["cancel_closed"] = stand_in.closed
out["after_cancel"] = call(bpy.ops.threediface.generate)

# pocketsphinx missing: one warning, and the takes come from the audio alone.
app_transcript._cache = recognition.RecognitionCache()
recognition._shared_recogniser = None
installed = sys.modules.get("pocketsphinx")
sys.modules["pocketsphinx"] = None
settings.transcript_source = "AUTO"
out["missing"] = call(bpy.ops.threediface.generate)
out["missing_face"], out["missing_meta"] = face(newest()), bridge_takes.take_metadata(newest())
if installed is None:
    del sys.modules["pocketsphinx"]
else:
    sys.modules["pocketsphinx"] = installed
recognition._shared_recogniser = stand_in

# The batch command: --transcript recognise, after a file whose field holds text.
cli = import_module(ADDON_MODULE + ".batch_command")
settings.transcript, settings.transcript_source = "words that must be left aside", "TYPED"
bpy.ops.wm.save_as_mainfile(filepath=SAVED)
text = io.StringIO()
with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
    status = cli.main(["generate", "--blend", SAVED, "--out", SAVED.replace(".blend", "_out.blend"),
                       "--transcript", "recognise", "--recognition-confidence", "0.85"])
out["batch"] = [status, text.getvalue()]
bpy.ops.wm.open_mainfile(filepath=SAVED.replace(".blend", "_out.blend"))
made = addon.bridge.takes.list_takes(bpy.data.objects["3DiFACE_DemoHead"].data.shape_keys)[-1]
out["batch_meta"] = bridge_takes.take_metadata(made)
out["batch_settings"] = [bpy.context.scene.threediface.transcript_source,
                         round(bpy.context.scene.threediface.recognition_confidence, 6)]
emit(out)
"""


@pytest.fixture(scope="module")
def stand_in_run(tiny_model, tmp_path_factory):
    soundfile = pytest.importorskip("soundfile")
    folder = tmp_path_factory.mktemp("recognition")
    clip = folder / "line.wav"
    rate = 16000
    t = np.arange(int(2.5 * rate)) / rate
    soundfile.write(clip, (0.2 * np.sin(2 * np.pi * 150 * t) * (np.sin(2 * np.pi * 2 * t) > 0)).astype(np.float32), rate)
    m, b = (nearest_frame(STRIP_START, 0.5 * (s + e), 24) for label, s, e, _, _ in STAND_IN_PHONES
            if label in ("M", "B"))
    run = run_snippet(_STAND_IN, "", tiny_model, CLIP=str(clip), PHONES=STAND_IN_PHONES, STRIP_START=STRIP_START,
                      KEYED=b, RANGE=(b - 5, b + 5), SAVED=str(folder / "scene.blend"), CHANNELS=CLOSURE_CHANNELS)
    return run, m, b


def closure(face, frame):
    return {name: face[name][str(frame)] for name in CLOSURE_CHANNELS}


def test_generate_pins_the_recognised_bilabials_by_default(stand_in_run):
    run, m, b = stand_in_run
    out = run.result
    assert out["default_source"] == "AUTO"
    assert out["generate"][0] == ["FINISHED"], out["generate"]
    assert closure(out["face"], m) == target("M") and closure(out["face"], b) == target("B")
    assert closure(out["audio_only"], m) != target("M")
    meta = out["meta"]
    assert meta["transcript_used"] and meta["transcript_source"] == "speech recognition"
    assert meta["transcript_recognised"] == "ma sub" and meta["transcript_pinned"] == 2
    assert out["lengths"] == [int(2.5 * 16000)]  # the whole file, once
    assert out["cache_files"] == 1  # also kept in the extension's user folder
    assert out["markers"] == [["Animator Cue", 40]]  # recognised words place no markers
    assert "Speech recognition pinned 2 lip closures heard in the audio." in run.stdout


def test_regenerate_range_pins_only_inside_the_range_and_keeps_the_animators_key(stand_in_run):
    run, m, b = stand_in_run
    out = run.result
    assert out["regenerate"][0] == ["FINISHED"], out["regenerate"]
    assert out["calls_after_regenerate"] == 1  # the session's cache: not recognised again
    new, source = out["regenerated"], out["source"]
    assert closure(new, m) == closure(source, m)  # outside the range: the source take
    assert closure(new, b) == {**target("B"), "jawOpen": float(np.float32(0.8))}
    assert out["regenerated_meta"]["transcript_pinned"] == 1


def test_the_section_shows_the_recognised_text_and_the_copy_button_fills_the_field(stand_in_run):
    run, _, _ = stand_in_run
    out = run.result
    panel = out["panel"]
    assert "Recognised: ma sub" in panel["texts"] and "2 bilabials pinned from it" in panel["texts"]
    assert "threediface.copy_recognised_text" in panel["operators"]
    assert {"transcript_source", "recognition_confidence"} <= set(panel["props"])
    assert "Recognises the words in the audio (audio only)" in panel["texts"]
    assert out["copy"] == [["FINISHED"], ""] and out["field"] == "ma sub"
    assert out["copy_without_recognition"] == [["ERROR"], "The active take has no recognised words to copy."]


def test_cancel_while_recognising_leaves_the_file_as_it_was(stand_in_run):
    out = stand_in_run[0].result
    assert out["cancel_status"] == ["Recognising speech", "Recognising speech: 50 %"]
    assert out["cancel_diff"] == ""
    assert out["cancel_closed"] == 1  # the recogniser was stopped, not left running
    assert out["after_cancel"][0] == ["FINISHED"]


def test_a_missing_pocketsphinx_gives_one_warning_and_the_audio_alone(stand_in_run):
    run, _, _ = stand_in_run
    out = run.result
    assert out["missing"][0] == ["FINISHED"], out["missing"]
    assert out["missing_face"] == out["audio_only"]
    meta = out["missing_meta"]
    assert meta["transcript_used"] is False and "optional package pocketsphinx" in meta["transcript_message"]
    warnings = [line for line in run.stdout.splitlines() if "Speech recognition pinned nothing" in line]
    assert len(warnings) == 1 and warnings[0].startswith("Warning: ")
    assert warnings[0].endswith("so the takes come from the audio alone.")


def test_batch_command_recognises_with_transcript_recognise(stand_in_run):
    out = stand_in_run[0].result
    status, text = out["batch"]
    assert status == 0, text
    assert "Recognised: ma sub" in text and "Speech recognition pinned 1 lip closure heard" in text, text
    assert out["batch_meta"]["transcript_pinned"] == 1  # confidence 0.85: the M (0.9) only
    assert out["batch_settings"] == ["RECOGNISE", 0.85]


# --- A real recording of the development set ------------------------------------------------

# REAL_SPEECH_DEV, else ../shared/real_speech_dev beside the checkout or beside its worktrees folder.
DEV_SET = next((folder for folder in ([Path(os.environ["REAL_SPEECH_DEV"])] if os.environ.get("REAL_SPEECH_DEV") else
                                      [REPO_ROOT.parent / "shared" / "real_speech_dev",
                                       REPO_ROOT.parent.parent / "shared" / "real_speech_dev"])
                if folder.is_dir()), REPO_ROOT.parent / "shared" / "real_speech_dev")
REAL_CLIP = "arctic_aew_a0003"

_REAL = PRELUDE + r"""
out = {}
scene = fresh_scene(30)
head, _ = add_head()
bpy.ops.threediface.add_sound_strip(filepath=CLIP, frame_start=1)
settings = scene.threediface
for source in ("NONE", "RECOGNISE"):
    settings.transcript_source = source
    out[source] = call(bpy.ops.threediface.generate)
    take = addon.bridge.takes.list_takes(head.data.shape_keys)[-1]
    slot = next(slot for slot in take.slots if slot.target_id_type == "KEY")
    bag = compat.channelbag_for_slot(take, slot)
    out[source + "_face"] = {name: {str(int(f)): float(v) for f, v in fcurve_io.key_field(
        bag.fcurves.find(fcurve_io.shape_key_data_path(name)), "co", np.float32, 2)} for name in CHANNELS}
    out[source + "_meta"] = bridge_takes.take_metadata(take)
emit(out)
"""


@pytest.fixture(scope="module")
def real_clip():
    clip = DEV_SET / f"{REAL_CLIP}.wav"
    if not clip.is_file():
        pytest.skip(f"the real-speech development set is not at {DEV_SET}")
    pytest.importorskip("pocketsphinx")
    return clip


def test_a_real_recording_closes_where_the_engine_recognises_bilabials(tiny_model, real_clip):
    from engine.speech.audio import load_audio
    from engine.speech.recognition import RecognitionCache, confident_bilabials, recognise

    recognition = recognise(load_audio(real_clip), RecognitionCache())
    bilabials = confident_bilabials(recognition)
    assert bilabials, recognition.text
    run = run_snippet(_REAL, "", tiny_model, CLIP=str(real_clip), CHANNELS=CLOSURE_CHANNELS, timeout=600)
    out = run.result
    assert out["RECOGNISE"][0] == ["FINISHED"], out["RECOGNISE"]
    meta = out["RECOGNISE_meta"]
    assert meta["transcript_recognised"] == recognition.text  # the same recognition as the engine's
    assert meta["transcript_pinned"] == len(bilabials)
    for p in bilabials:
        frame = nearest_frame(1, 0.5 * (p.start + p.end), 30)
        assert closure(out["RECOGNISE_face"], frame) == target(p.label), (p, frame)
        assert closure(out["NONE_face"], frame) != target(p.label), (p, frame)
