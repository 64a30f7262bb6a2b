"""Bad and unusual input to the engine's entry points, end to end through `python -m engine generate`.

Every bad case must end with exit status 2, exactly one sentence on stderr ("error: ..."), no
traceback and no output file. Every valid-but-unusual input (silence, any sample rate, many
channels, 24-bit and float, mp3 and flac, one frame, 20 minutes) must generate finite motion of
the right length. The loaders' own edge cases are tested in test_audio.py and
test_checkpoint.py; here they go through the command a user runs.
"""
import itertools
import json
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile
import torch

from engine import command_line
from engine.core.errors import UserError
from engine.core.timing import frames_for_duration
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.models.checkpoint import save_model
from engine.speech.audio import SAMPLE_RATE, load_audio
from model_tampering import RunsCode, edit_card, rewrite_weights

from engine.core.channels import ChannelLayout
from engine.models.model import TalkingHeadModel

REPO_ROOT = Path(__file__).resolve().parents[2]

_TRACEBACK = "Traceback (most recent call last)"


def assert_one_sentence(message: str) -> None:
    assert "\n" not in message and _TRACEBACK not in message, message
    assert message.endswith("."), message
    # A second sentence would start after ". " with a capital letter (paths and numbers may hold dots).
    assert not re.search(r"[.!?] +[A-Z]", message), message


def _randomised_model():
    torch.manual_seed(7)
    model = TalkingHeadModel.create(ChannelLayout("arkit", ("jawOpen", "mouthClose", "mouthSmile_L")), ["a"],
                                    face_config={"ch": 16, "mults": [1, 2]}, head_config={"ch": 8, "mults": [1, 2, 2]})
    for net in (model.face, model.head):
        torch.nn.init.normal_(net.out.weight, std=0.05)
    return model


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    # Two CPU cores shared by everyone: these tiny models only lose time to a thread pool.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def model_folder(tmp_path_factory):
    return save_model(_randomised_model(), tmp_path_factory.mktemp("model") / "tiny")


def _speech(seconds: float, rate: int, channels: int = 1) -> np.ndarray:
    """Bursts of a voiced tone (3 per second) with a little noise, (samples, channels)."""
    t = np.arange(int(round(seconds * rate))) / rate
    noise = np.random.default_rng(rate).standard_normal(t.size)
    mono = ((np.sin(2 * np.pi * 3 * t) > 0) * 0.3 * np.sin(2 * np.pi * 180 * t) + 0.02 * noise).astype(np.float32)
    return np.stack([mono * (1.0 - 0.1 * c) for c in range(channels)], axis=1)


def generate(capsys, audio, out, *extra, model=None):
    """Run the generate command in this process; (status, stdout, stderr)."""
    argv = ["generate", str(audio), "--out", str(out), "--steps", "1", *extra]
    if model is not None:
        argv += ["--model", str(model)]
    status = command_line.main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def assert_refused(result, out, fragment):
    status, stdout, stderr = result
    assert status == 2 and stdout == "", (status, stdout, stderr)
    assert stderr.startswith("error: ") and stderr.endswith("\n") and stderr.count("\n") == 1, stderr
    message = stderr[len("error: "):-1]
    assert_one_sentence(message)
    assert fragment in message, message
    assert not out.exists(), "a refused run must write nothing"


# --- Audio -------------------------------------------------------------------------------------

def _write_bad_audio(path, kind):
    good = _speech(1.0, SAMPLE_RATE)
    if kind == "missing":
        return
    if kind == "folder":
        path.mkdir()
    elif kind == "zero_bytes":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("Hello, this is a shopping list and not speech.\n" * 30)
    elif kind == "truncated_header":
        soundfile.write(path, good, SAMPLE_RATE)
        path.write_bytes(path.read_bytes()[:30])
    elif kind == "header_only":
        soundfile.write(path, np.zeros((0, 1), np.float32), SAMPLE_RATE)
    elif kind in ("nan", "inf"):
        good[4000, 0] = np.nan if kind == "nan" else np.inf
        soundfile.write(path, good, SAMPLE_RATE, subtype="FLOAT")
    elif kind == "one_sample":
        soundfile.write(path, good[:1], 44100)
    elif kind == "20_ms":
        soundfile.write(path, good[:320], SAMPLE_RATE)
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "symlink_loop":
        path.symlink_to(path)
    elif kind == "link_to_dev_zero":
        path.symlink_to("/dev/zero")
    elif kind == "samples_of_1e30":
        good[100, 0] = 1e30
        soundfile.write(path, good, SAMPLE_RATE, subtype="FLOAT")
    elif kind == "two_hours_at_100_hz":
        soundfile.write(path, np.zeros(2 * 3600 * 100, np.int16), 100, subtype="PCM_16")


BAD_AUDIO = {
    "missing": "does not exist",
    "folder": "is a folder",
    "zero_bytes": "is empty (0 bytes)",
    "text": "could not be decoded",
    "truncated_header": "could not be decoded",
    "header_only": "contains no audio samples",
    "nan": "contains NaN or infinite samples",
    "inf": "contains NaN or infinite samples",
    "one_sample": "shorter than one motion frame",
    "20_ms": "shorter than one motion frame",
    "fifo": "is a named pipe (FIFO), not a regular file",
    "symlink_loop": "is a link that points back to itself",
    "link_to_dev_zero": "is a device, not a regular file",
    "samples_of_1e30": "is damaged: it holds samples as large as 1e+30",
    "two_hours_at_100_hz": "lasts 120 minutes, longer than the limit of 30 minutes",
}


@pytest.mark.parametrize("kind", BAD_AUDIO)
def test_bad_audio_is_one_sentence_naming_the_file_and_writes_nothing(capsys, tmp_path, model_folder, kind):
    audio = tmp_path / "speech.wav"
    _write_bad_audio(audio, kind)
    out = tmp_path / "takes.npz"
    result = generate(capsys, audio, out, model=model_folder)
    assert_refused(result, out, BAD_AUDIO[kind])
    assert "speech.wav" in result[2]


# (file name, seconds, sample rate, channels, soundfile subtype, fps): all must generate.
UNUSUAL_AUDIO = {
    "silence": ("silence.wav", 1.5, 16000, 1, "PCM_16", 30.0),
    "0.2_s": ("short.wav", 0.2, 44100, 1, "PCM_16", 30.0),
    "one_frame": ("blip.wav", 0.034, 16000, 1, "PCM_16", 30.0),
    "8_kHz": ("tel.wav", 1.0, 8000, 1, "PCM_16", 24.0),
    "22.05_kHz": ("r22.wav", 1.0, 22050, 1, "PCM_16", 30.0),
    "44.1_kHz": ("cd.wav", 1.0, 44100, 1, "PCM_16", 25.0),
    "48_kHz": ("dat.wav", 1.0, 48000, 1, "PCM_16", 30000 / 1001),
    "96_kHz": ("hi.wav", 1.0, 96000, 1, "PCM_24", 60.0),
    "stereo": ("stereo.wav", 1.0, 48000, 2, "PCM_16", 30.0),
    "6_channels": ("surround.wav", 1.0, 48000, 6, "PCM_16", 30.0),
    "24_bit": ("deep.wav", 1.0, 44100, 1, "PCM_24", 30.0),
    "float": ("float.wav", 1.0, 44100, 1, "FLOAT", 30.0),
    "mp3": ("speech.mp3", 1.0, 44100, 1, "MPEG_LAYER_III", 30.0),
    "flac": ("speech.flac", 1.0, 48000, 2, "PCM_24", 30.0),
}


@pytest.mark.parametrize("kind", UNUSUAL_AUDIO)
def test_valid_but_unusual_audio_generates_finite_motion(capsys, tmp_path, model_folder, kind):
    name, seconds, rate, channels, subtype, fps = UNUSUAL_AUDIO[kind]
    audio = tmp_path / name
    data = np.zeros((max(1, round(seconds * rate)), channels), np.float32) if kind == "silence" \
        else _speech(seconds, rate, channels)
    soundfile.write(audio, data, rate, subtype=subtype)
    out = tmp_path / "takes.npz"
    status, stdout, stderr = generate(capsys, audio, out, "--fps", str(fps), "--takes", "2", model=model_folder)
    assert status == 0, stderr
    expected = frames_for_duration(len(load_audio(audio)) / SAMPLE_RATE, fps)
    assert abs(expected - seconds * fps) <= 2  # mp3 frames pad the end a little
    with np.load(out) as takes:
        assert takes["face"].shape == (2, expected, 3) and takes["head"].shape == (2, expected, 3)
        assert np.isfinite(takes["face"]).all() and np.isfinite(takes["head"]).all()
        assert float(takes["fps"]) == fps
    assert json.loads(stdout)["frames"] == expected


def test_twenty_minutes_generate_in_one_run(capsys, tmp_path, model_folder):
    audio = tmp_path / "lecture.wav"
    minute = _speech(60.0, SAMPLE_RATE)
    with soundfile.SoundFile(audio, "w", SAMPLE_RATE, 1, subtype="PCM_16") as handle:
        for _ in range(20):
            handle.write(minute)
    out = tmp_path / "lecture.npz"
    status, stdout, stderr = generate(capsys, audio, out, model=model_folder)
    assert status == 0, stderr
    with np.load(out) as takes:
        assert takes["face"].shape == (1, 20 * 60 * 30, 3)
        assert np.isfinite(takes["face"]).all() and np.isfinite(takes["head"]).all()
        # The motion keeps following the audio to the end: not a constant tail.
        assert np.ptp(takes["face"][0, -300:], axis=0).max() > 1e-4


# --- Model files -------------------------------------------------------------------------------

def _wav2vec2_folder_with_a_crafted_pickle(folder, marker):
    """A folder that looks like a local wav2vec2 model whose weights are a code-running pickle."""
    folder.mkdir()
    config = {"model_type": "wav2vec2", "architectures": ["Wav2Vec2Model"], "hidden_size": 16,
              "num_hidden_layers": 1, "num_attention_heads": 2, "intermediate_size": 32,
              "conv_dim": [8, 8], "conv_stride": [5, 2], "conv_kernel": [10, 3],
              "num_conv_pos_embeddings": 16, "num_conv_pos_embedding_groups": 2}
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "pytorch_model.bin").write_bytes(pickle.dumps({"weight": RunsCode(marker)}, protocol=2))
    return folder


def _damage(folder, kind, marker):
    weights = folder / "weights.safetensors"
    if kind == "missing_folder":
        return folder.parent / "not-there"
    if kind == "missing_weights":
        weights.unlink()
    elif kind == "truncated_weights":
        weights.write_bytes(weights.read_bytes()[:2000])
    elif kind == "damaged_card":
        (folder / "card.json").write_text('{"format": "3diface-model", "format_version": 1, "lay')
    elif kind == "newer_format":
        edit_card(folder, lambda card: card.update(format_version=2))
    elif kind == "nan_weights":
        rewrite_weights(folder, lambda t: t["face.out.weight"].view(-1)[3:5].fill_(float("nan")))
    elif kind == "inf_weights":
        rewrite_weights(folder, lambda t: t["head.out.bias"].fill_(float("inf")))
    elif kind == "nan_normalisation":
        edit_card(folder, lambda card: card["face"]["norm"]["mean"].__setitem__(0, float("nan")))
    elif kind == "zero_spread_normalisation":
        edit_card(folder, lambda card: card["face"]["norm"]["std"].__setitem__(1, 0.0))
    elif kind == "no_styles":
        edit_card(folder, lambda card: card.update(styles=[], default_style=None))
    elif kind == "unknown_default_style":
        edit_card(folder, lambda card: card.update(default_style="nobody"))
    elif kind == "pickle_as_weights":
        edit_card(folder, lambda card: card.pop("weights_sha256"))
        weights.write_bytes(pickle.dumps(RunsCode(marker)))
    elif kind == "pickle_named_by_card":
        (folder / "weights.pt").write_bytes(pickle.dumps(RunsCode(marker)))
        edit_card(folder, lambda card: (card.pop("weights_sha256"), card.update(weights="weights.pt")))
    elif kind == "huge_channel_count":
        edit_card(folder, lambda card: card["face"]["config"].update(ch=1000, mults=[1, 16]))
    elif kind == "negative_size":
        edit_card(folder, lambda card: card["head"]["config"].update(mults=[1, -2]))
    elif kind == "weights_a_number":
        edit_card(folder, lambda card: card.update(weights=7))
    elif kind == "weights_outside_the_folder":
        edit_card(folder, lambda card: card.update(weights="../../" + weights.name))
    elif kind == "pickle_in_wav2vec2_folder":
        _wav2vec2_folder_with_a_crafted_pickle(folder / "w2v", marker)
        edit_card(folder, lambda card: card.update(encoder={"kind": "wav2vec2", "path": "w2v", "out_dim": 64}))
    elif kind == "wav2vec2_outside_the_folder":
        w2v = _wav2vec2_folder_with_a_crafted_pickle(folder.parent / "w2v", marker)
        edit_card(folder, lambda card: card.update(encoder={"kind": "wav2vec2", "path": str(w2v), "out_dim": 64}))
    elif kind == "wav2vec2_link_out_of_the_folder":
        w2v = _wav2vec2_folder_with_a_crafted_pickle(folder.parent / "w2v", marker)
        (folder / "w2v").symlink_to(w2v, target_is_directory=True)
        edit_card(folder, lambda card: card.update(encoder={"kind": "wav2vec2", "path": "w2v", "out_dim": 64}))
    return folder


BAD_MODELS = {
    "missing_folder": "does not exist",
    "missing_weights": "are missing",
    "truncated_weights": "damaged or incomplete",
    "damaged_card": "damaged and cannot be read",
    "newer_format": "made by a newer version of 3DiFACE",
    "nan_weights": "contain non-finite values",
    "inf_weights": "contain non-finite values",
    "nan_normalisation": "normalisation statistics",
    "zero_spread_normalisation": "normalisation statistics",
    "no_styles": "names no speaking style",
    "unknown_default_style": "incomplete or inconsistent",
    "pickle_as_weights": "damaged and cannot be read",
    "pickle_named_by_card": "damaged and cannot be read",
    "pickle_in_wav2vec2_folder": "convert them to model.safetensors",
    "wav2vec2_outside_the_folder": "wav2vec2 folder named by the model card",
    "wav2vec2_link_out_of_the_folder": "wav2vec2 folder named by the model card",
    "huge_channel_count": "more than the 50 million allowed",
    "negative_size": "head.config.mults[1] is -2, less than 1",
    "weights_a_number": "weights is 7, not text",
    "weights_outside_the_folder": "is outside",
}


@pytest.mark.parametrize("kind", BAD_MODELS)
def test_bad_model_folders_are_one_sentence_and_never_run_code(capsys, tmp_path, kind):
    folder = save_model(_randomised_model(), tmp_path / "model")
    marker = tmp_path / "code-ran"
    folder = _damage(folder, kind, marker)
    audio = tmp_path / "speech.wav"
    soundfile.write(audio, _speech(1.0, SAMPLE_RATE), SAMPLE_RATE)
    out = tmp_path / "takes.npz"
    assert_refused(generate(capsys, audio, out, model=folder), out, BAD_MODELS[kind])
    assert not marker.exists(), "a model file ran code"


# --- Settings ------------------------------------------------------------------------------------

BAD_SETTINGS = {
    "steps_negative": (["--steps", "-1"], "Sampling steps must be between 1 and 1000"),
    "steps_huge": (["--steps", "100000"], "Sampling steps must be between 1 and 1000"),
    "negative_s": (["--guidance", "-0.5"], "guidance scale s must be between 0 and 10"),
    "s_not_a_number": (["--guidance", "nan"], "guidance scale s must be between 0 and 10"),
    "guidance_limit_zero": (["--guidance-limit", "0"], "guidance limit must be above 0 and at most 1"),
    "guidance_limit_above_one": (["--guidance-limit", "1.5"], "guidance limit must be above 0 and at most 1"),
    "seed_negative": (["--seed", "-1"], "seed must be between 0 and 2147483647"),
    "seed_too_big": (["--seed", str(2**31)], "seed must be between 0 and 2147483647"),
    "last_take_seed_too_big": (["--seed", str(2**31 - 1), "--takes", "3"], "seed must be between 0 and 2147483647"),
    "no_takes": (["--takes", "0"], "number of takes must be between 1 and 16"),
    "too_many_takes": (["--takes", "17"], "number of takes must be between 1 and 16"),
    "fps_zero": (["--fps", "0"], "frame rate must be a positive number"),
    "fps_negative": (["--fps", "-24"], "frame rate must be a positive number"),
    "fps_not_a_number": (["--fps", "nan"], "frame rate must be a positive number"),
    "fps_infinite": (["--fps", "inf"], "frame rate must be a positive number"),
    "unknown_style": (["--style", "whisper"], "no style named 'whisper'"),
    "max_audio_zero": (["--max-audio-minutes", "0"], "maximum audio length must be a positive number of minutes"),
    "max_audio_nan": (["--max-audio-minutes", "nan"], "maximum audio length must be a positive number of minutes"),
    "audio_over_the_limit": (["--max-audio-minutes", "0.01"], "lasts 0.01667 minutes, longer than the limit of 0.01"),
}


@pytest.mark.parametrize("kind", BAD_SETTINGS)
def test_impossible_settings_are_refused_before_any_work(capsys, tmp_path, model_folder, monkeypatch, kind):
    import engine.generation.pipeline

    monkeypatch.setattr(engine.generation.pipeline, "sample_motion", lambda *a, **k: pytest.fail("sampling started"))
    audio = tmp_path / "speech.wav"
    soundfile.write(audio, _speech(1.0, SAMPLE_RATE), SAMPLE_RATE)
    out = tmp_path / "takes.npz"
    flags, fragment = BAD_SETTINGS[kind]
    assert_refused(generate(capsys, audio, out, *flags, model=model_folder), out, fragment)


@pytest.mark.parametrize("out_name,fragment", [
    ("takes.txt", "Unknown output format .txt"),
    ("takes", "Unknown output format (none)"),
    ("no-such-folder/takes.npz", "does not exist"),
])
def test_a_bad_output_path_is_refused_before_the_model_loads(capsys, tmp_path, model_folder, monkeypatch,
                                                             out_name, fragment):
    import engine.models.checkpoint

    monkeypatch.setattr(engine.models.checkpoint, "load_model", lambda folder: pytest.fail("the model was loaded"))
    audio = tmp_path / "speech.wav"
    soundfile.write(audio, _speech(1.0, SAMPLE_RATE), SAMPLE_RATE)
    assert_refused(generate(capsys, audio, tmp_path / out_name, model=model_folder), tmp_path / out_name, fragment)


def test_the_command_itself_reports_one_line_and_exit_status_2(tmp_path, model_folder):
    out = tmp_path / "takes.npz"
    done = subprocess.run([sys.executable, "-m", "engine", "generate", str(tmp_path / "gone.wav"),
                           "--model", str(model_folder), "--out", str(out)],
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == f"error: The audio file '{tmp_path / 'gone.wav'}' does not exist.\n"
    assert not out.exists()


# --- The API beyond the command -----------------------------------------------------------------

def _request(n_frames, fps=30.0, **settings):
    samples = _speech(2.0, SAMPLE_RATE)[:, 0]
    return GenerationRequest(samples, fps, n_frames, SampleSettings(**settings))


@pytest.mark.parametrize("n_frames,fps,message", [
    (0, 30.0, "the frame range is empty"),
    (-5, 30.0, "the frame range is empty"),
    (10, float("nan"), "frame rate must be a positive number"),
])
def test_empty_ranges_and_broken_rates_in_a_request(n_frames, fps, message):
    with pytest.raises(UserError, match=message) as caught:
        GenerationJob(_randomised_model(), _request(n_frames, fps=fps))
    assert_one_sentence(str(caught.value))


def test_a_model_that_overflows_is_refused_rather_than_returning_non_finite_motion():
    model = _randomised_model()
    # Finite but enormous weights: decoding multiplies by the spread and float32 overflows to inf.
    torch.nn.init.constant_(model.face.out.bias, 3e38)
    model.face_norm.std[:] = 10.0
    unbounded = _request(20, steps=1)
    unbounded.face_range = np.tile([-np.inf, np.inf], (len(model.layout.face), 1))
    with pytest.raises(UserError, match="non-finite") as caught:
        run(GenerationJob(model, unbounded))
    assert_one_sentence(str(caught.value))
    # Shape-key channels keep their [0, 1] range on every step, so there the same model stays in range.
    face = run(GenerationJob(model, _request(20, steps=1)))[0].face
    assert np.isfinite(face).all() and face.min() >= 0.0 and face.max() <= 1.0


def test_two_generations_at_once_do_not_disturb_each_other():
    model = _randomised_model()
    alone = [run(GenerationJob(model, _request(40, steps=4, seed=s, takes=2))) for s in (1, 2)]
    first, second = GenerationJob(model, _request(40, steps=4, seed=1, takes=2)), \
        GenerationJob(model, _request(40, steps=4, seed=2, takes=2))
    for _ in itertools.zip_longest(first, second):  # interleaved step by step, as two Blender timers would run them
        # Between steps the thread is as the caller left it (a training run may share it).
        assert torch.is_grad_enabled() and not torch.is_inference_mode_enabled()
    assert torch.is_grad_enabled() and not torch.is_inference_mode_enabled()
    for together, single in zip((first.result, second.result), alone):
        for a, b in zip(together, single):
            assert np.array_equal(a.face, b.face) and np.array_equal(a.head, b.head)
