"""Audio front end: read speech from a file or an array as float32 mono at 16 kHz.

Files are decoded with soundfile (libsndfile: wav, flac, ogg, mp3 and more), mixed to mono by
averaging the channels and resampled with soxr's high-quality filter. Files are read and
resampled block by block, so a long recording never sits in memory at its original rate and
channel count. Every problem a user can cause raises UserError with one sentence naming the file.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import soundfile
import soxr

from ..core.errors import UserError
from ..core.safe_paths import regular_file
from .limits import MAX_AUDIO_SECONDS

SAMPLE_RATE = 16000

# Decoded audio lies in [-1, 1]; far beyond it the features overflow (1e30 squared is inf in
# float32), so such samples are refused as damaged audio instead of blamed on the model.
MAX_SAMPLE_MAGNITUDE = 1000.0

# The shortest audio that still covers one motion frame at the model's 30 fps.
_MIN_FRAMES_PER_SECOND = 30

_READ_BLOCK_FRAMES = 1 << 18


def load_audio(path, target_rate: int = SAMPLE_RATE, max_seconds: float = MAX_AUDIO_SECONDS) -> np.ndarray:
    """Decode an audio file to float32 mono samples at `target_rate`; at most `max_seconds` long."""
    path = Path(path)
    source = f"Audio file '{path}'"
    regular_file(path, "audio file")
    try:
        with soundfile.SoundFile(str(path)) as audio_file:
            _check_length(audio_file.frames, audio_file.samplerate, max_seconds, source)
            conditioner = _MonoConditioner(audio_file.samplerate, target_rate, source, max_seconds)
            for block in audio_file.blocks(_READ_BLOCK_FRAMES, dtype="float32", always_2d=True):
                conditioner.feed(block)
    except soundfile.LibsndfileError as error:
        # libsndfile's text may hold several sentences; join them so the message stays one.
        detail = "; ".join(part.strip() for part in str(error.error_string).split(".") if part.strip())
        raise UserError(f"{source} could not be decoded as wav, flac, ogg or mp3 ({detail}).") from error
    except OSError as error:
        raise UserError(f"{source} could not be read ({error.strerror or error}).") from error
    return conditioner.finish()


def prepare_samples(samples, sample_rate, target_rate: int = SAMPLE_RATE, source: str = "The audio",
                    max_seconds: float = MAX_AUDIO_SECONDS) -> np.ndarray:
    """Check, mix to mono and resample in-memory samples, shaped (S,) or (S, channels).

    Integer samples are scaled to [-1, 1) as audio files store them. `source` names the audio
    in error messages; it may last at most `max_seconds`.
    """
    samples = np.asarray(samples)
    if samples.ndim not in (1, 2):
        raise UserError(f"{source} must be a 1-D (samples) or 2-D (samples, channels) array, not {samples.ndim}-D.")
    conditioner = _MonoConditioner(sample_rate, target_rate, source, max_seconds)
    _check_length(samples.shape[0], conditioner.sample_rate, max_seconds, source)
    conditioner.feed(samples)
    return conditioner.finish()


def _check_length(n_samples: int, sample_rate: float, max_seconds: float, source: str) -> None:
    """One sentence with the length, the limit and where to raise it when the audio is too long."""
    _check_rate(sample_rate, source)
    seconds = audio_duration_s(n_samples, sample_rate)
    if seconds > max_seconds:
        raise UserError(f"{source} lasts {_minutes(seconds)}, longer than the limit of {_minutes(max_seconds)} "
                        "(raise Maximum Audio Length in the 3DiFACE preferences, or --max-audio-minutes).")


def _check_rate(sample_rate, source: str) -> None:
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise UserError(f"{source} has an invalid sample rate ({sample_rate}).")


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.4g} minutes"


def audio_duration_s(n_samples: int, sample_rate: float) -> float:
    """Length in seconds of `n_samples` samples at `sample_rate`."""
    return n_samples / float(sample_rate)


def frame_count(n_samples: int, sample_rate: float, fps: float) -> int:
    """Number of motion frames that cover the audio: round(duration * fps), at least 1."""
    return max(1, math.floor(n_samples * fps / sample_rate + 0.5))


class _MonoConditioner:
    """Mixes blocks to mono, rejects non-finite samples and resamples them as one continuous stream."""

    def __init__(self, sample_rate, target_rate, source: str, max_seconds: float = MAX_AUDIO_SECONDS):
        _check_rate(sample_rate, source)
        self.sample_rate = float(sample_rate)
        self.source = source
        self.max_seconds = max_seconds
        self.n_input = 0
        self._parts: list[np.ndarray] = []
        self._stream = None
        if float(sample_rate) != float(target_rate):
            self._stream = soxr.ResampleStream(self.sample_rate, float(target_rate), 1, dtype="float32", quality="HQ")

    def feed(self, block: np.ndarray) -> None:
        mono = _to_mono_float32(block, self.source)
        if not np.isfinite(mono).all():
            raise UserError(f"{self.source} contains NaN or infinite samples.")
        peak = float(np.abs(mono).max(initial=0.0))
        if peak > MAX_SAMPLE_MAGNITUDE:
            raise UserError(f"{self.source} is damaged: it holds samples as large as {peak:.3g}, "
                            "where audio lies between -1 and 1.")
        self.n_input += mono.shape[0]
        # Headers may understate the length (or give none): the decoded samples are checked too.
        _check_length(self.n_input, self.sample_rate, self.max_seconds, self.source)
        self._parts.append(mono if self._stream is None else self._stream.resample_chunk(mono))

    def finish(self) -> np.ndarray:
        if self.n_input == 0:
            raise UserError(f"{self.source} contains no audio samples.")
        if self.n_input * _MIN_FRAMES_PER_SECOND < self.sample_rate:
            duration_ms = 1000.0 * audio_duration_s(self.n_input, self.sample_rate)
            raise UserError(
                f"{self.source} is only {duration_ms:.1f} ms long, shorter than one motion frame "
                f"({1000.0 / _MIN_FRAMES_PER_SECOND:.1f} ms)."
            )
        if self._stream is not None:
            self._parts.append(self._stream.resample_chunk(np.zeros(0, np.float32), last=True))
        return np.ascontiguousarray(np.concatenate(self._parts), dtype=np.float32)


def _to_mono_float32(block: np.ndarray, source: str) -> np.ndarray:
    block = np.asarray(block)
    if block.dtype.kind in "iu":
        # Integer PCM: scale by the type's range, as decoders do, so levels match float files.
        info = np.iinfo(block.dtype)
        offset = (int(info.max) + int(info.min) + 1) / 2.0  # 0 for signed types, 128 for uint8
        block = (block.astype(np.float64) - offset) / (float(info.max) - offset + 1.0)
    elif block.dtype.kind != "f":
        raise UserError(f"{source} has samples of unsupported type {block.dtype}.")
    if block.ndim == 2:
        block = block.mean(axis=1, dtype=np.float64) if block.shape[1] > 1 else block[:, 0]
    return np.asarray(block, dtype=np.float32)
