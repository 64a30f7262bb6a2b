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

SAMPLE_RATE = 16000

# The shortest audio that still covers one motion frame at the model's 30 fps.
_MIN_FRAMES_PER_SECOND = 30

_READ_BLOCK_FRAMES = 1 << 18


def load_audio(path, target_rate: int = SAMPLE_RATE) -> np.ndarray:
    """Decode an audio file to float32 mono samples at `target_rate`."""
    path = Path(path)
    source = f"Audio file '{path}'"
    if not path.exists():
        raise UserError(f"{source} does not exist.")
    if path.is_dir():
        raise UserError(f"'{path}' is a folder, not an audio file.")
    if path.stat().st_size == 0:
        raise UserError(f"{source} is empty (0 bytes).")
    try:
        with soundfile.SoundFile(str(path)) as audio_file:
            conditioner = _MonoConditioner(audio_file.samplerate, target_rate, source)
            for block in audio_file.blocks(_READ_BLOCK_FRAMES, dtype="float32", always_2d=True):
                conditioner.feed(block)
    except soundfile.LibsndfileError as error:
        # libsndfile's text may hold several sentences; join them so the message stays one.
        detail = "; ".join(part.strip() for part in str(error.error_string).split(".") if part.strip())
        raise UserError(f"{source} could not be decoded as wav, flac, ogg or mp3 ({detail}).") from error
    except OSError as error:
        raise UserError(f"{source} could not be read ({error.strerror or error}).") from error
    return conditioner.finish()


def prepare_samples(samples, sample_rate, target_rate: int = SAMPLE_RATE, source: str = "The audio") -> np.ndarray:
    """Check, mix to mono and resample in-memory samples, shaped (S,) or (S, channels).

    Integer samples are scaled to [-1, 1) as audio files store them. `source` names the audio
    in error messages.
    """
    samples = np.asarray(samples)
    if samples.ndim not in (1, 2):
        raise UserError(f"{source} must be a 1-D (samples) or 2-D (samples, channels) array, not {samples.ndim}-D.")
    conditioner = _MonoConditioner(sample_rate, target_rate, source)
    conditioner.feed(samples)
    return conditioner.finish()


def audio_duration_s(n_samples: int, sample_rate: float) -> float:
    """Length in seconds of `n_samples` samples at `sample_rate`."""
    return n_samples / float(sample_rate)


def frame_count(n_samples: int, sample_rate: float, fps: float) -> int:
    """Number of motion frames that cover the audio: round(duration * fps), at least 1."""
    return max(1, math.floor(n_samples * fps / sample_rate + 0.5))


class _MonoConditioner:
    """Mixes blocks to mono, rejects non-finite samples and resamples them as one continuous stream."""

    def __init__(self, sample_rate, target_rate, source: str):
        if not (np.isfinite(sample_rate) and sample_rate > 0):
            raise UserError(f"{source} has an invalid sample rate ({sample_rate}).")
        self.sample_rate = float(sample_rate)
        self.source = source
        self.n_input = 0
        self._parts: list[np.ndarray] = []
        self._stream = None
        if float(sample_rate) != float(target_rate):
            self._stream = soxr.ResampleStream(self.sample_rate, float(target_rate), 1, dtype="float32", quality="HQ")

    def feed(self, block: np.ndarray) -> None:
        mono = _to_mono_float32(block, self.source)
        if not np.isfinite(mono).all():
            raise UserError(f"{self.source} contains NaN or infinite samples.")
        self.n_input += mono.shape[0]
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
