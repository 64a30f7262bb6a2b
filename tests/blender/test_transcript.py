"""The transcript in the animator's flow, with the installed extension in a sandboxed Blender.

The shipped demo clip has a known text (tools/demo_clip.py). The expected frames come from the
engine's own alignment of that clip here in the test process (the engine's alignment and
constraints are tested on their own in tests/engine): each bilabial's nearest scene frame to its
middle, each word's marker at the scene frame nearest its start, with scene frame f at audio
time (f - audio start frame) / fps. A tiny random model drives the runs: exact closures must
then come from the constraints, not from the model.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from snippets import COMMON_PRELUDE, DEMO_CLIP, run_snippet, save_tiny_model
from tools.demo_clip import TEXT

pytestmark = pytest.mark.blender

CLOSURE_CHANNELS = ("jawOpen", "mouthClose", "mouthPress_L", "mouthPress_R")
STRIP_START = 37  # a strip starting late
WRONG_TEXT = "The quick brown fox jumps over the lazy dog near the river bank today."


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    pytest.importorskip("torch")
    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")


@pytest.fixture(scope="module")
def alignment():
    pytest.importorskip("pocketsphinx")
    from engine.speech.alignment import align_transcript
    from engine.speech.audio import load_audio

    result = align_transcript(load_audio(DEMO_CLIP), TEXT)
    assert result.alignment is not None, result.message
    return result.alignment


def nearest_frame(audio_start: float, seconds: float, fps: float) -> int:
    return math.floor(audio_start + seconds * fps + 0.5)


def bilabial_frames(alignment, audio_start: float, fps: float) -> list[tuple[str, int]]:
    from engine.speech.phonemes import BILABIALS

    return [(p.label, nearest_frame(audio_start, 0.5 * (p.start + p.end), fps))
            for p in alignment.phones if p.label in BILABIALS]


def target(label: str, strength: float = 1.0) -> dict[str, float]:
    """The closure the transcript pins: the viseme target, its lip-closing channels scaled."""
    from engine.core.channels import ARKIT_LAYOUT
    from engine.speech.phonemes import viseme_target

    values = dict(zip(ARKIT_LAYOUT.face, viseme_target(label, ARKIT_LAYOUT.face)))
    return {name: float(np.float32(values[name] * (1.0 if name == "jawOpen" else strength)))
            for name in CLOSURE_CHANNELS}


_PRELUDE = COMMON_PRELUDE + r"""
import sys
from layout_probe import RecordingLayout

def fresh_scene(fps):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps, 1.0
    scene.frame_start, scene.frame_end = 1, 250
    settings = scene.threediface
    settings.model_id, settings.steps, settings.takes, settings.seed = "tiny", 2, 1, 5
    bpy.ops.threediface.add_demo_head()
    return scene, bpy.data.objects["3DiFACE_DemoHead"]

def newest_take(head):
    return addon.bridge.takes.list_takes(head.data.shape_keys)[-1]

def face_curves(action, names=CHANNELS):
    # channel -> {scene frame: value} of the take's shape-key curves
    out = {}
    slot = next(slot for slot in action.slots if slot.target_id_type == "KEY")
    for name in names:
        fc = compat.channelbag_for_slot(action, slot).fcurves.find(fcurve_io.shape_key_data_path(name))
        co = fcurve_io.key_field(fc, "co", np.float32, 2)
        out[name] = {str(int(f)): float(v) for f, v in co}
    return out

def markers(scene):
    return sorted([m.name, m.frame] for m in scene.timeline_markers)
"""


def blender(code: str, tiny_model: Path, **names):
    return run_snippet(_PRELUDE, code, tiny_model, CHANNELS=CLOSURE_CHANNELS, **names)


# --- Frames and markers at 24 and 30 fps, a late strip; animator keys win; undo ------------------

_FRAMES = r"""
out = {}
for fps, offset in ((24, 0.0), (30, 0.25)):
    scene, head = fresh_scene(fps)
    info = addon.bridge.audio_strip.add_sound_strip(scene, CLIP, STRIP_START)
    scene.sequence_editor.strips_all[info.name].sound_offset = offset  # audio 0.25 s into the strip
    scene.timeline_markers.new("Animator Cue", frame=40)
    scene.timeline_markers.new("hello", frame=5)  # the animator's, named like a word of the text
    settings = scene.threediface
    settings.transcript = TEXT
    bpy.ops.ed.undo_push(message="set up")
    result = {"start": addon.bridge.audio_strip.sound_strips(scene)[0].audio_start_frame}
    result["generate"] = call(bpy.ops.threediface.generate, 'EXEC_DEFAULT', True)
    take = newest_take(head)
    result["face"] = face_curves(take)
    result["meta"] = bridge_takes.take_metadata(take)
    result["markers"] = markers(scene)
    result["record"] = len(settings.word_marker_record)
    if fps == 24:
        # The animator keys jawOpen on a bilabial frame inside the range; the transcript then pins
        # at half strength, which shows where it applies.
        key = head.data.shape_keys
        key.key_blocks["jawOpen"].value = 0.8
        key.key_blocks["jawOpen"].keyframe_insert("value", frame=KEYED_FRAME)
        settings.transcript_strength = 0.5
        settings.range_start, settings.range_end = RANGE
        result["regenerate"] = call(bpy.ops.threediface.regenerate_range)
        new = newest_take(head)
        result["regenerated"] = face_curves(new)
        result["source"] = face_curves(take)
        result["markers_after_regenerate"] = markers(scene)
        result["record_after_regenerate"] = len(settings.word_marker_record)
    else:
        bpy.ops.ed.undo()
        scene = bpy.context.scene
        result["after_undo"] = [markers(scene), len(scene.threediface.word_marker_record),
                                len(addon.bridge.takes.list_takes(bpy.data.objects["3DiFACE_DemoHead"].data.shape_keys))]
    out[str(fps)] = result
emit(out)
"""


@pytest.fixture(scope="module")
def frames_run(tiny_model, alignment):
    labels = bilabial_frames(alignment, STRIP_START, 24)
    frames = [frame for _, frame in labels]
    keyed, run_range = frames[2], (frames[1] - 2, frames[3] + 2)
    run = blender(_FRAMES, tiny_model, CLIP=str(DEMO_CLIP), TEXT=TEXT, STRIP_START=STRIP_START,
                  KEYED_FRAME=keyed, RANGE=run_range)
    return run, labels, keyed, run_range


@pytest.mark.parametrize("fps", [24, 30])
def test_bilabial_frames_are_shut_exactly_where_the_alignment_puts_them(frames_run, alignment, fps):
    run, _, _, _ = frames_run
    result = run.result[str(fps)]
    assert result["generate"][0] == ["FINISHED"], result["generate"]
    start = STRIP_START + (0.25 * fps if fps == 30 else 0.0)
    assert result["start"] == pytest.approx(start)
    labels = bilabial_frames(alignment, start, fps)
    assert len(labels) == 6  # am, demo, my, lips, move, speak
    for label, frame in labels:
        got = {name: result["face"][name][str(frame)] for name in CLOSURE_CHANNELS}
        assert got == target(label), (fps, label, frame)
    meta = result["meta"]
    assert meta["transcript_used"] and meta["transcript_words"] == len(alignment.words)
    assert meta["transcript_source"] == "the Transcript field"


@pytest.mark.parametrize("fps", [24, 30])
def test_word_markers_sit_on_the_words_first_frames_beside_the_animators_own(frames_run, alignment, fps):
    run, _, _, _ = frames_run
    result = run.result[str(fps)]
    start = STRIP_START + (0.25 * fps if fps == 30 else 0.0)
    words = [[w.word, nearest_frame(start, w.start, fps)] for w in alignment.words]
    assert result["markers"] == sorted(words + [["Animator Cue", 40], ["hello", 5]])
    assert result["record"] == len(words)


def test_undo_removes_the_word_markers_with_the_take(frames_run):
    run, _, _, _ = frames_run
    markers, record, takes = run.result["30"]["after_undo"]
    assert markers == [["Animator Cue", 40], ["hello", 5]] and record == 0 and takes == 0


def test_regenerate_keeps_the_animators_keys_and_pins_only_inside_the_range(frames_run):
    run, labels, keyed, (first, last) = frames_run
    result = run.result["24"]
    assert result["regenerate"][0] == ["FINISHED"], result["regenerate"]
    new, source = result["regenerated"], result["source"]
    for label, frame in labels:
        got = {name: new[name][str(frame)] for name in CLOSURE_CHANNELS}
        if not first <= frame <= last:
            assert got == {name: source[name][str(frame)] for name in CLOSURE_CHANNELS}
            continue
        expected = target(label, strength=0.5)
        if frame == keyed:  # the animator's key wins on its channel; the transcript fills the others
            expected["jawOpen"] = float(np.float32(0.8))
        assert got == expected, (label, frame)
    outside = [f for f in new["jawOpen"] if not first <= int(f) <= last]
    assert all(new[name][f] == source[name][f] for name in CLOSURE_CHANNELS for f in outside)
    # The run replaced our markers (no duplicates) and left the animator's.
    assert result["markers_after_regenerate"] == result["markers"]
    assert result["record_after_regenerate"] == result["record"]
    assert "words aligned, their lip closures pinned" in run.stdout


# --- Graceful degradation, the .txt beside the audio, settings in the file, the batch command ----

_DEGRADE = r"""
import contextlib, io, os
out = {}
scene, head = fresh_scene(24)
bpy.ops.threediface.add_sound_strip(filepath=CLIP, frame_start=1)
scene.timeline_markers.new("Animator Cue", frame=40)
settings = scene.threediface
settings.transcript_beside_audio = False  # whatever lies beside the shipped clip
settings.transcript_source = "TYPED"  # never recognise: an empty field means the audio alone here

def run(text):
    settings.transcript = text
    status = call(bpy.ops.threediface.generate)
    take = newest_take(head)
    info = bridge_takes.take_metadata(take)
    return {"status": status, "used": info.get("transcript_used"), "message": info.get("transcript_message"),
            "guessed": info.get("transcript_guessed"), "face": face_curves(take), "markers": markers(scene)}

out["audio_only"] = run("")
out["aligned"] = run(TEXT)
# The UI's path: the modal operator's first timer tick aligns, the progress line says so first.
session = addon.app.generate.start_session(addon.app.generate.make_plan(bpy.context, "generate"))
out["session"] = [session.status]
session.advance(0.0)
out["session"] += [session.status, session.transcript.used]
session.close()
out["misspelt"] = run(TEXT.replace("lips", "lipz").replace("speak", "speek"))
out["wrong"] = run(WRONG_TEXT)
out["gibberish"] = run("zxqv blorf wumpt")
out["not_latin"] = run("Привет, как у тебя дела сегодня?")
# pocketsphinx missing: an import of it fails (and find_spec finds nothing), as when not installed.
installed = sys.modules.get("pocketsphinx")
sys.modules["pocketsphinx"] = None
out["no_pocketsphinx"] = run(TEXT)
layout = RecordingLayout()
addon.panels.transcript_panel.THREEDIFACE_PT_transcript.draw(SimpleNamespace(layout=layout), bpy.context)
out["panel_without_pocketsphinx"] = layout.texts
sys.modules["pocketsphinx"] = installed
# The aligner itself failing in a way nobody foresaw.
aligner_class = addon.engine.speech.alignment.ForcedAligner
original_align = aligner_class.align
def broken(self, samples, transcript):
    raise TypeError("decoder exploded")
aligner_class.align = broken
out["aligner_crash"] = run(TEXT)
aligner_class.align = original_align

# The .txt beside the audio, used while the field is empty and the option is on.
folder = os.path.dirname(SAVED)
shutil.copy(CLIP, os.path.join(folder, "speech.wav"))
with open(os.path.join(folder, "speech.txt"), "w", encoding="utf-8") as handle:
    handle.write(TEXT + "\n")
settings.audio_source, settings.audio_file, settings.transcript = "FILE", os.path.join(folder, "speech.wav"), ""
settings.transcript_beside_audio = True
bpy.ops.threediface.generate()
info = bridge_takes.take_metadata(newest_take(head))
out["beside"] = [info.get("transcript_used"), info.get("transcript_source"), len(markers(scene))]
layout = RecordingLayout()
addon.panels.transcript_panel.THREEDIFACE_PT_transcript.draw(SimpleNamespace(layout=layout), bpy.context)
out["panel"] = {"texts": layout.texts, "props": layout.props, "operators": layout.operators}
settings.transcript_beside_audio = False
bpy.ops.threediface.generate()
out["beside_off"] = ["transcript_used" in bridge_takes.take_metadata(newest_take(head)), len(markers(scene))]

# Settings and our marker record survive saving and opening the file; the next run then
# replaces only our markers (here: by none, markers switched off).
settings.transcript_beside_audio = True
settings.transcript, settings.transcript_strength, settings.transcript_span = TEXT, 0.7, 0.04
settings.transcript_rounding, settings.word_markers = True, False
bpy.ops.wm.save_as_mainfile(filepath=SAVED)
bpy.ops.wm.open_mainfile(filepath=SAVED)
scene, head = bpy.context.scene, bpy.data.objects["3DiFACE_DemoHead"]
settings = scene.threediface
out["reloaded"] = [settings.transcript, settings.transcript_beside_audio, round(settings.transcript_strength, 6),
                   round(settings.transcript_span, 6), settings.transcript_rounding, settings.word_markers,
                   len(settings.word_marker_record), len(markers(scene))]
out["after_reload"] = [call(bpy.ops.threediface.generate), markers(scene), len(settings.word_marker_record)]

# The batch command: --transcript auto (the .txt beside the audio), then a wrong text.
from importlib import import_module
cli = import_module(ADDON_MODULE + ".batch_command")
def batch(argv):
    text = io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
        status = cli.main(argv)
    return [status, text.getvalue()]
settings.transcript = "something else entirely"
bpy.ops.wm.save_as_mainfile(filepath=SAVED)
generated = os.path.join(folder, "generated.blend")
out["batch_auto"] = batch(["generate", "--blend", SAVED, "--out", generated, "--transcript", "auto",
                           "--transcript-strength", "0.6", "--word-markers"])
out["batch_wrong"] = batch(["regenerate", "--blend", generated, "--out", os.path.join(folder, "regenerated.blend"),
                            "--range", "20", "40", "--transcript", WRONG_TEXT])
out["batch_strength"] = batch(["generate", "--blend", SAVED, "--out", os.path.join(folder, "never.blend"),
                               "--transcript-strength", "2"])
bpy.ops.wm.open_mainfile(filepath=generated)
scene = bpy.context.scene
info = bridge_takes.take_metadata(newest_take(bpy.data.objects["3DiFACE_DemoHead"]))
out["batch_file"] = [scene.threediface.transcript.strip(), round(scene.threediface.transcript_strength, 6),
                     info.get("transcript_used"), info.get("transcript_source"), len(markers(scene))]
out["clear"] = [call(bpy.ops.threediface.clear_word_markers), markers(scene)]
emit(out)
"""


@pytest.fixture(scope="module")
def degrade_run(tiny_model, alignment, tmp_path_factory):
    saved = tmp_path_factory.mktemp("transcript") / "scene.blend"
    return blender(_DEGRADE, tiny_model, CLIP=str(DEMO_CLIP), TEXT=TEXT, WRONG_TEXT=WRONG_TEXT, SAVED=str(saved))


def test_without_a_transcript_nothing_changes_and_a_failed_one_is_a_warning(degrade_run):
    out = degrade_run.result
    audio_only = out["audio_only"]
    assert audio_only["status"][0] == ["FINISHED"] and audio_only["used"] is None
    assert audio_only["markers"] == [["Animator Cue", 40]]
    assert out["aligned"]["used"] and out["aligned"]["face"] != audio_only["face"]
    assert out["session"] == ["Aligning the transcript", "Loading the model", True]
    failures = {"wrong": "could not be aligned to the audio", "gibberish": "not in the English dictionary",
                "not_latin": "not in the Latin alphabet", "no_pocketsphinx": "optional package pocketsphinx",
                "aligner_crash": "decoder exploded"}
    for label, reason in failures.items():
        result = out[label]
        assert result["status"][0] == ["FINISHED"], (label, result["status"])
        assert result["used"] is False and reason in result["message"], (label, result["message"])
        assert result["message"].endswith("so the takes come from the audio alone."), label
        assert result["face"] == audio_only["face"], f"{label}: a failed transcript must change nothing"
        assert result["markers"] == [["Animator Cue", 40]], f"{label}: stale word markers left"
        assert f"Warning: The transcript from the Transcript field was not used: {result['message']}" \
            in degrade_run.stdout, label
    assert any("Needs pocketsphinx" in text for text in out["panel_without_pocketsphinx"])


def test_words_missing_from_the_dictionary_are_named(degrade_run):
    result = degrade_run.result["misspelt"]
    assert result["status"][0] == ["FINISHED"] and result["used"]
    assert result["guessed"] == "lipz, speek"
    assert "Warning: Not in the dictionary (pronunciation guessed): lipz, speek." in degrade_run.stdout


def test_the_txt_beside_the_audio_is_used_when_the_field_is_empty(degrade_run, alignment):
    out = degrade_run.result
    assert out["beside"] == [True, "speech.txt", 1 + len(alignment.words)]
    panel = out["panel"]
    assert "Uses speech.txt beside the audio" in panel["texts"]
    assert any(text.startswith("The transcript from speech.txt was used") for text in panel["texts"])
    assert {"transcript", "transcript_beside_audio", "transcript_strength", "transcript_span",
            "transcript_rounding", "word_markers"} <= set(panel["props"])
    assert "threediface.clear_word_markers" in panel["operators"]
    # Switched off: no transcript, and nothing about markers changes either.
    assert out["beside_off"] == [False, 1 + len(alignment.words)]


def test_transcript_settings_and_our_markers_survive_saving_and_reopening(degrade_run, alignment):
    out = degrade_run.result
    assert out["reloaded"] == [TEXT, True, 0.7, 0.04, True, False, len(alignment.words), 1 + len(alignment.words)]
    status, markers, record = out["after_reload"]
    assert status[0] == ["FINISHED"] and markers == [["Animator Cue", 40]] and record == 0


def test_batch_command_takes_a_transcript_and_reports_a_wrong_one(degrade_run, alignment):
    out = degrade_run.result
    status, text = out["batch_auto"]
    assert status == 0 and "The transcript from the Transcript field was used" in text, text
    status, text = out["batch_wrong"]
    assert status == 0 and "warning: The transcript from the Transcript field was not used" in text, text
    assert out["batch_strength"] == [1, "error: The transcript strength must be above 0 and at most 1.\n"]
    assert out["batch_file"] == [TEXT, 0.6, True, "the Transcript field", 1 + len(alignment.words)]
    assert out["clear"] == [[["FINISHED"], ""], [["Animator Cue", 40]]]
