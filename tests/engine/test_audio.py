"""Audio front end: formats, channel mixing, resampling quality and every user error."""
import os
import re
import time
import tracemalloc

import numpy as np
import pytest
import soundfile

from engine.core.errors import UserError
from engine.speech.audio import SAMPLE_RATE, audio_duration_s, frame_count, load_audio, prepare_samples


def sine(freq_hz, sample_rate, seconds, amplitude=0.5):
    t = np.arange(int(round(seconds * sample_rate))) / sample_rate
    return (amplitude * np.sin(2 * np.pi * freq_hz * t)).astype(np.float32)


def peak_frequency(samples, sample_rate):
    spectrum = np.abs(np.fft.rfft(samples * np.hanning(len(samples))))
    return np.argmax(spectrum) * sample_rate / len(samples)


def assert_one_sentence_naming(error, name):
    message = str(error)
    assert name in message
    assert message.endswith(".") and ". " not in message.replace(name, "")
    assert "\n" not in message


@pytest.mark.parametrize("rate", [8000, 16000, 22050, 44100, 48000, 96000])
def test_wav_rates_are_resampled_to_16k_keeping_frequency(tmp_path, rate):
    path = tmp_path / f"tone_{rate}.wav"
    soundfile.write(path, sine(1000.0, rate, 1.5), rate, subtype="PCM_16")
    samples = load_audio(path)
    assert samples.dtype == np.float32 and samples.ndim == 1
    assert abs(len(samples) - 1.5 * SAMPLE_RATE) <= 1
    assert abs(peak_frequency(samples, SAMPLE_RATE) - 1000.0) <= 1.0
    # The HQ filter keeps the level of an in-band tone (checked away from the edges).
    assert np.max(np.abs(samples[2000:-2000])) == pytest.approx(0.5, abs=0.01)


def test_other_target_rate(tmp_path):
    path = tmp_path / "tone.wav"
    soundfile.write(path, sine(440.0, 44100, 2.0), 44100)
    samples = load_audio(path, target_rate=22050)
    assert abs(len(samples) - 2 * 22050) <= 1
    assert abs(peak_frequency(samples, 22050) - 440.0) <= 0.5


@pytest.mark.parametrize("fmt,subtype,tolerance_samples", [
    ("FLAC", "PCM_24", 1),
    ("OGG", "VORBIS", 1),
    ("MP3", "MPEG_LAYER_III", 1200),  # mp3 frames are 1152 samples long
])
def test_compressed_formats(tmp_path, fmt, subtype, tolerance_samples):
    path = tmp_path / f"tone.{fmt.lower()}"
    soundfile.write(path, sine(700.0, 44100, 2.0), 44100, format=fmt, subtype=subtype)
    samples = load_audio(path)
    assert abs(len(samples) - 2 * SAMPLE_RATE) <= tolerance_samples
    assert abs(peak_frequency(samples, SAMPLE_RATE) - 700.0) <= 1.0


@pytest.mark.parametrize("subtype", ["PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"])
def test_integer_and_float_files_have_the_same_level(tmp_path, subtype):
    path = tmp_path / "level.wav"
    soundfile.write(path, sine(500.0, SAMPLE_RATE, 0.5, amplitude=0.25), SAMPLE_RATE, subtype=subtype)
    samples = load_audio(path)
    assert len(samples) == SAMPLE_RATE // 2
    assert np.max(np.abs(samples)) == pytest.approx(0.25, rel=1e-3)


@pytest.mark.parametrize("n_channels", [2, 6])
def test_channels_are_averaged(tmp_path, n_channels):
    levels = np.linspace(-0.5, 0.7, n_channels, dtype=np.float32)
    data = np.tile(levels, (SAMPLE_RATE, 1))
    data[:, 0] += sine(300.0, SAMPLE_RATE, 1.0, amplitude=0.1)
    path = tmp_path / "multi.wav"
    soundfile.write(path, data, SAMPLE_RATE, subtype="FLOAT")
    samples = load_audio(path)
    np.testing.assert_allclose(samples, data.mean(axis=1), atol=1e-6)


def test_opposite_stereo_channels_cancel_and_silence_is_valid(tmp_path):
    tone = sine(300.0, 48000, 1.0)
    path = tmp_path / "cancel.wav"
    soundfile.write(path, np.stack([tone, -tone], axis=1), 48000, subtype="FLOAT")
    samples = load_audio(path)
    assert len(samples) == SAMPLE_RATE
    assert np.all(samples == 0.0)


def test_short_valid_audio(tmp_path):
    path = tmp_path / "short.wav"
    soundfile.write(path, sine(200.0, 44100, 0.2), 44100)
    assert abs(len(load_audio(path)) - 0.2 * SAMPLE_RATE) <= 1


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="does not exist") as caught:
        load_audio(tmp_path / "missing.wav")
    assert_one_sentence_naming(caught.value, "missing.wav")


def test_folder(tmp_path):
    folder = tmp_path / "speech.wav"
    folder.mkdir()
    with pytest.raises(UserError, match="folder") as caught:
        load_audio(folder)
    assert_one_sentence_naming(caught.value, "speech.wav")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.wav"
    path.write_bytes(b"")
    with pytest.raises(UserError, match="empty") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, "empty.wav")


def test_text_file_named_wav(tmp_path):
    path = tmp_path / "notes.wav"
    path.write_text("this is a text file, not audio\n" * 20)
    with pytest.raises(UserError, match="could not be decoded") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, "notes.wav")


def test_truncated_header(tmp_path):
    good = tmp_path / "good.wav"
    soundfile.write(good, sine(200.0, SAMPLE_RATE, 1.0), SAMPLE_RATE)
    path = tmp_path / "cut.wav"
    path.write_bytes(good.read_bytes()[:30])
    with pytest.raises(UserError, match="could not be decoded") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, "cut.wav")


def test_header_without_samples(tmp_path):
    path = tmp_path / "nothing.wav"
    soundfile.write(path, np.zeros(0, np.float32), SAMPLE_RATE)
    with pytest.raises(UserError, match="no audio samples") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, "nothing.wav")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_samples(tmp_path, bad):
    data = sine(200.0, SAMPLE_RATE, 1.0)
    data[1234] = bad
    path = tmp_path / "broken.wav"
    soundfile.write(path, data, SAMPLE_RATE, subtype="FLOAT")
    with pytest.raises(UserError, match="NaN or infinite") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, "broken.wav")


@pytest.mark.parametrize("n_samples,rate", [(1, 16000), (533, 16000), (1469, 44100)])
def test_shorter_than_one_frame(tmp_path, n_samples, rate):
    path = tmp_path / "blip.wav"
    soundfile.write(path, np.full(n_samples, 0.1, np.float32), rate)
    with pytest.raises(UserError, match="shorter than one motion frame") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, "blip.wav")


def test_exactly_one_frame_is_accepted():
    assert len(prepare_samples(np.zeros(1470, np.float32), 44100)) == pytest.approx(533, abs=1)


def test_prepare_samples_scales_integers_and_mixes():
    stereo = np.array([[16384, -16384], [32767, 32767], [-32768, 0]] * 400, dtype=np.int16)
    mono = prepare_samples(stereo, SAMPLE_RATE)
    np.testing.assert_allclose(mono[:3], [0.0, 32767 / 32768, -0.5], atol=1e-6)
    unsigned = prepare_samples(np.full(1000, 192, np.uint8), SAMPLE_RATE)
    np.testing.assert_allclose(unsigned, 0.5)


def test_prepare_samples_resamples_like_files():
    tone = sine(1000.0, 48000, 1.0)
    samples = prepare_samples(tone, 48000)
    assert len(samples) == SAMPLE_RATE
    assert abs(peak_frequency(samples, SAMPLE_RATE) - 1000.0) <= 1.0


@pytest.mark.parametrize("samples,rate,message", [
    (np.zeros((10, 2, 2), np.float32), 16000, "2-D"),
    (np.zeros(16000, np.float32), 0, "invalid sample rate"),
    (np.zeros(16000, np.float32), float("nan"), "invalid sample rate"),
    (np.array([0.0, np.nan] * 8000), 16000, "NaN or infinite"),
    (np.zeros(0, np.float32), 16000, "no audio samples"),
    (np.array(["a"] * 1000), 16000, "unsupported type"),
])
def test_prepare_samples_errors_name_the_source(samples, rate, message):
    with pytest.raises(UserError, match=message) as caught:
        prepare_samples(samples, rate, source="Sound strip 'voice'")
    assert_one_sentence_naming(caught.value, "Sound strip 'voice'")


@pytest.mark.parametrize("n_samples,rate,fps,expected", [
    (16000, 16000, 30, 30),
    (533, 16000, 30, 1),
    (1, 16000, 30, 1),
    (48000, 48000, 29.97, 30),
    (80000, 16000, 24, 120),
    (8800, 16000, 30, 17),  # 16.5 frames rounds half up
])
def test_frame_count(n_samples, rate, fps, expected):
    assert frame_count(n_samples, rate, fps) == expected


def test_audio_duration():
    assert audio_duration_s(24000, 16000) == 1.5


def test_twenty_minutes_load_with_bounded_memory(tmp_path):
    rate, minutes = 22050, 20
    path = tmp_path / "long.wav"
    block = sine(220.0, rate, 60.0, amplitude=0.3)
    with soundfile.SoundFile(path, "w", rate, 1, subtype="PCM_16") as out:
        for _ in range(minutes):
            out.write(block)
    tracemalloc.start()
    start = time.perf_counter()
    samples = load_audio(path)
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert abs(len(samples) - minutes * 60 * SAMPLE_RATE) <= 1
    # Blocks are mixed and resampled as they are read: the file is never held whole at 22 kHz.
    assert peak < 2.5 * samples.nbytes
    assert seconds < 30
    assert abs(peak_frequency(samples[: 10 * SAMPLE_RATE], SAMPLE_RATE) - 220.0) <= 0.2


# --- Length limit, absurd samples, paths that are not regular files ------------------------------

def test_a_small_file_declaring_two_hours_is_refused_from_its_header_before_decoding(tmp_path, monkeypatch):
    import engine.speech.audio

    path = tmp_path / "long.wav"
    soundfile.write(path, np.zeros(2 * 3600 * 100, np.int16), 100, subtype="PCM_16")  # 1.4 MB, 2 hours at 100 Hz
    assert path.stat().st_size < 1.5e6
    monkeypatch.setattr(engine.speech.audio._MonoConditioner, "feed", lambda *a: pytest.fail("decoding started"))
    started = time.perf_counter()
    with pytest.raises(UserError) as caught:
        load_audio(path)
    assert time.perf_counter() - started < 1.0
    assert_one_sentence_naming(caught.value, str(path))
    assert "lasts 120 minutes, longer than the limit of 30 minutes" in str(caught.value)
    assert "Maximum Audio Length" in str(caught.value) and "--max-audio-minutes" in str(caught.value)


def test_the_length_limit_is_a_parameter_for_files_and_arrays(tmp_path):
    path = tmp_path / "two_seconds.wav"
    soundfile.write(path, sine(200.0, 8000, 2.0), 8000)
    with pytest.raises(UserError, match="lasts 0.03333 minutes, longer than the limit of 0.01667 minutes"):
        load_audio(path, max_seconds=1.0)
    assert load_audio(path, max_seconds=3.0).shape == (2 * SAMPLE_RATE,)
    with pytest.raises(UserError, match="The take lasts 0.03333 minutes, longer than the limit of 0.01667"):
        prepare_samples(sine(200.0, 8000, 2.0), 8000, source="The take", max_seconds=1.0)


def test_decoded_samples_are_held_to_the_limit_even_when_a_header_understates_the_length():
    from engine.speech.audio import _MonoConditioner

    conditioner = _MonoConditioner(16000, SAMPLE_RATE, "The stream", max_seconds=1.5)
    conditioner.feed(np.zeros(16000, np.float32))
    with pytest.raises(UserError, match="The stream lasts 0.03333 minutes"):
        conditioner.feed(np.zeros(16000, np.float32))


def test_samples_of_absurd_size_are_damaged_audio_not_a_model_problem(tmp_path):
    path = tmp_path / "huge.wav"
    samples = sine(200.0, SAMPLE_RATE, 1.0)
    samples[100] = 1e30
    soundfile.write(path, samples, SAMPLE_RATE, subtype="FLOAT")
    with pytest.raises(UserError, match="is damaged: it holds samples as large as 1e[+]30") as caught:
        load_audio(path)
    assert_one_sentence_naming(caught.value, str(path))
    loud = tmp_path / "loud.wav"
    soundfile.write(loud, sine(200.0, SAMPLE_RATE, 1.0, amplitude=4.0), SAMPLE_RATE, subtype="FLOAT")
    assert np.abs(load_audio(loud)).max() > 3.9  # clipping-level float audio is still audio


def test_an_audio_path_that_is_not_a_regular_file_gets_its_true_sentence(tmp_path):
    fifo = tmp_path / "speech.wav"
    os.mkfifo(fifo)  # soundfile would wait on it forever
    loop = tmp_path / "loop.wav"
    loop.symlink_to(loop)
    zero = tmp_path / "zero.wav"
    zero.symlink_to("/dev/zero")
    dangling = tmp_path / "gone.wav"
    dangling.symlink_to(tmp_path / "deleted.wav")
    for path, fragment in ((fifo, "is a named pipe (FIFO), not a regular file"),
                           (loop, "is a link that points back to itself"),
                           (zero, "is a device, not a regular file"),
                           (dangling, "is a link to something that does not exist")):
        with pytest.raises(UserError, match=re.escape(fragment)) as caught:
            load_audio(path)
        assert_one_sentence_naming(caught.value, str(path))
