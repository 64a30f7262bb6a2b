"""Audio encoders: 16 kHz speech in, one feature vector per motion frame out.

Every encoder is an `AudioEncoder`: `encoder(wave (B, S), n_frames) -> (B, n_frames, out_dim)`.
The features are stretched to exactly `n_frames` over the wave's duration: output frame j
describes the audio around time (j + 0.5) * duration / n_frames, the centre of its share.

- `MelEncoder` (default, offline): log-mel front end computed in torch plus a small dilated
  residual conv network. Its receptive field is finite (`receptive_field_frames`), so a range
  of frames can be re-encoded from the range plus `context_frames` on each side.
- `Wav2Vec2Encoder`: a Hugging Face wav2vec2 model read from a local folder (safetensors weights
  only; a model card's folder lies inside the model folder, see checkpoint.py), CNN frozen, CNN
  features interpolated to the motion frame count before the transformer (as the peers do).
  Its attention sees the whole clip, so it has no finite receptive field.

`encoder.config()` is a JSON-able dict from which `build_encoder(config)` rebuilds the encoder.
"""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from torch import nn

from ..core.errors import UserError
from ..core.safe_paths import regular_file
from ..speech.audio import SAMPLE_RATE
from .card import MAX_CARD_BYTES

MOTION_FPS = 30
# What a wav2vec2 folder is read for; weights only as safetensors (pytorch_model.bin is a pickle).
WAV2VEC2_WEIGHTS = "model.safetensors"
WAV2VEC2_FILES = ("config.json", "preprocessor_config.json", WAV2VEC2_WEIGHTS)


class AudioEncoder(nn.Module):
    """Common interface: forward(wave (B, S) at 16 kHz, n_frames) -> (B, n_frames, out_dim).

    Subclasses set `kind`, `out_dim`, `context_frames` (frames of audio context on each side
    that determine one output frame, None when every frame sees the whole clip) and
    `always_frozen` (parameter-name prefixes that stay frozen whatever `set_trainable` says).
    """

    kind: str = ""
    out_dim: int
    context_frames: int | None = None
    always_frozen: tuple[str, ...] = ()

    @property
    def receptive_field_frames(self) -> int | None:
        """Width in motion frames of the audio span one output frame depends on (None: all)."""
        return None if self.context_frames is None else 2 * self.context_frames + 1

    def config(self) -> dict:
        raise NotImplementedError

    def frozen_parameters(self) -> dict[str, nn.Parameter]:
        """Parameters that receive no gradient, by name."""
        return {name: p for name, p in self.named_parameters() if not p.requires_grad}

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def set_trainable(self, trainable: bool) -> None:
        """Freeze or unfreeze the whole encoder; `always_frozen` parameters stay frozen."""
        for name, parameter in self.named_parameters():
            parameter.requires_grad_(trainable and not name.startswith(self.always_frozen))

    def encode_range(self, wave: torch.Tensor, n_frames: int, start: int, end: int) -> torch.Tensor:
        """Features of frames [start, end) of a clip of `n_frames`, computed from that range only
        plus `context_frames` on each side; equal to `self(wave, n_frames)[:, start:end]`."""
        _check_range(n_frames, start, end)
        if self.context_frames is None:
            return self(wave, n_frames)[:, start:end]
        first = max(0, start - self.context_frames)
        stop = min(n_frames, end + self.context_frames)
        features = self._encode_frames(wave, n_frames, first, stop)
        return features[:, start - first : end - first]

    def _encode_frames(self, wave: torch.Tensor, n_frames: int, first: int, stop: int) -> torch.Tensor:
        """Frames [first, stop) of the clip, computed from the audio they cover; encoders with a
        finite `context_frames` implement it."""
        raise NotImplementedError


class MelEncoder(AudioEncoder):
    """Log-mel features (80 bins, 25 ms window, 10 ms hop) and a dilated residual conv encoder.

    Level normalisation: mel energies are divided by the clip's speech level, the 90th
    percentile of per-frame loudness in dBFS (floored at -65 dBFS), before the log, whose floor
    sits `dynamic_range_db` below that level. A gain change scales the energies, the reference
    and the floor alike, so it cancels exactly; silence maps to a fixed value far below speech
    (no division by a standard deviation, so nothing can become NaN), and unlike a mean over time
    the reference barely depends on how much of the clip is pause.

    Network: mel rate (100 Hz) conv + `mel_dilations` residual blocks, linear interpolation to
    the motion frames, then `motion_dilations` residual blocks at the motion rate and a 1x1
    output conv. All convolutions are zero-padded "same" convolutions, so the network is fully
    convolutional and non-causal with a finite receptive field: an output frame depends on
    `context_frames` = sum(motion_dilations) + the mel-rate context in motion frames = 15 + 2 =
    17 frames on each side by default, so `receptive_field_frames` is 35 (1.17 s at 30 fps).
    The level reference is the one clip-wide statistic; `encode_range` takes it from the whole
    clip, which makes a range's features equal to the same frames of the full encoding.
    Defaults: 118,656 parameters; 60 s of audio in about 0.04 s on one CPU thread.
    """

    kind = "mel"
    n_fft = 512
    win_length = 400  # 25 ms
    hop_length = 160  # 10 ms
    level_floor_dbfs = -65.0
    level_percentile = 0.9
    dynamic_range_db = 80.0

    def __init__(self, out_dim: int = 64, channels: int = 64, n_mels: int = 80,
                 mel_dilations=(1, 2), motion_dilations=(1, 2, 4, 8), motion_fps: float = MOTION_FPS):
        super().__init__()
        self.out_dim = int(out_dim)
        self.channels = int(channels)
        self.n_mels = int(n_mels)
        self.mel_dilations = tuple(int(d) for d in mel_dilations)
        self.motion_dilations = tuple(int(d) for d in motion_dilations)
        self.motion_fps = float(motion_fps)
        # The 25 ms Hann window centred in the 512-point FFT frame, as torch.stft would place it.
        side = (self.n_fft - self.win_length) // 2
        self.register_buffer("stft_window", F.pad(torch.hann_window(self.win_length), (side, side)), persistent=False)
        self._window_energy = float(self.stft_window.square().sum())
        self.register_buffer("mel_filters", mel_filterbank(self.n_mels, self.n_fft, SAMPLE_RATE), persistent=False)
        self.mel_in = nn.Conv1d(self.n_mels, self.channels, 3, padding=1)
        self.mel_blocks = nn.Sequential(*(ResidualBlock(self.channels, d) for d in self.mel_dilations))
        self.motion_blocks = nn.Sequential(*(ResidualBlock(self.channels, d) for d in self.motion_dilations))
        self.out = nn.Conv1d(self.channels, self.out_dim, 1)
        self._mel_context = 1 + sum(self.mel_dilations)
        motion_context = sum(d for d in self.motion_dilations)
        # Mel-rate context (+1 for interpolation, + half an STFT window) expressed in motion frames.
        mel_side = (self._mel_context + 1 + self.n_fft / 2 / self.hop_length) * self.motion_fps * self.hop_length / SAMPLE_RATE
        self.context_frames = motion_context + math.ceil(mel_side)

    def config(self) -> dict:
        return {
            "kind": self.kind, "out_dim": self.out_dim, "channels": self.channels, "n_mels": self.n_mels,
            "mel_dilations": list(self.mel_dilations), "motion_dilations": list(self.motion_dilations),
            "motion_fps": self.motion_fps,
        }

    def forward(self, wave: torch.Tensor, n_frames: int) -> torch.Tensor:
        _check_wave(wave, n_frames)
        mel = self.log_mel(wave)
        positions = _frame_positions(wave.shape[-1], n_frames, 0, n_frames) / self.hop_length
        return self._encode_mel(mel, 0, positions)

    def log_mel(self, wave: torch.Tensor) -> torch.Tensor:
        """Level-normalised log-mel energies, (B, n_mels, 1 + S // hop); frame k is centred on sample k * hop."""
        padded = self._pad(wave)
        return self._log_mel_frames(padded, self._speech_level(padded), 0, 1 + wave.shape[-1] // self.hop_length)

    def _encode_frames(self, wave, n_frames, first, stop):
        # Exact windowed encoding: the level reference is the whole clip's (a cheap time-domain
        # pass); the spectrogram and the network run on the range plus context only.
        _check_wave(wave, n_frames)
        padded = self._pad(wave)
        positions = _frame_positions(wave.shape[-1], n_frames, first, stop) / self.hop_length
        lo = max(0, math.floor(positions[0]) - self._mel_context)
        hi = min(1 + wave.shape[-1] // self.hop_length, math.floor(positions[-1]) + 2 + self._mel_context)
        mel = self._log_mel_frames(padded, self._speech_level(padded), lo, hi)
        return self._encode_mel(mel, lo, positions)

    def _pad(self, wave: torch.Tensor) -> torch.Tensor:
        half = self.n_fft // 2
        mode = "reflect" if wave.shape[-1] > half else "constant"
        return F.pad(wave.float().unsqueeze(1), (half, half), mode=mode).squeeze(1)

    def _speech_level(self, padded: torch.Tensor) -> torch.Tensor:
        """(B,) the reference in mel-power units: the 90th percentile of the frames' mean square."""
        # Mean square of each windowed STFT frame, computed in the time domain (one strided conv).
        frame_energy = F.conv1d(padded.square().unsqueeze(1), self.stft_window.square()[None, None], stride=self.hop_length)
        loudness_db = 10.0 * torch.log10(frame_energy.squeeze(1) / self._window_energy + 1e-20)
        reference_db = torch.quantile(loudness_db, self.level_percentile, dim=-1).clamp_min(self.level_floor_dbfs)
        # In mel-power units white noise at this level gives log(sum of the band's filter weights)
        # in [-0.5, 1.6] nats, and silence -18.4 nats (80 dB below).
        return torch.exp(reference_db * (math.log(10.0) / 10.0)) * self._window_energy

    def _log_mel_frames(self, padded: torch.Tensor, level: torch.Tensor, lo: int, hi: int) -> torch.Tensor:
        """Normalised log-mel frames [lo, hi) of the padded wave."""
        segment = padded[:, lo * self.hop_length : (hi - 1) * self.hop_length + self.n_fft]
        spectrum = torch.stft(segment, self.n_fft, self.hop_length, window=self.stft_window,
                              center=False, return_complex=True)
        power = spectrum.real.square() + spectrum.imag.square()  # (B, bins, hi - lo)
        mel = torch.einsum("mf,bft->bmt", self.mel_filters, power) / level[:, None, None]
        return torch.log(mel + 10.0 ** (-self.dynamic_range_db / 10.0)) / 4.0  # /4: inputs near unit scale

    def _encode_mel(self, mel: torch.Tensor, mel_start: int, positions: np.ndarray) -> torch.Tensor:
        hidden = self.mel_blocks(self.mel_in(mel))
        hidden = _interpolate_frames(hidden, positions - mel_start)
        return self.out(self.motion_blocks(hidden)).transpose(1, 2)


class ResidualBlock(nn.Module):
    """x + Conv1x1(GELU(DilatedConv3(GELU(x)))); adds 2 * dilation frames of receptive field."""

    def __init__(self, channels: int, dilation: int):
        super().__init__()
        self.dilated = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.mix = nn.Conv1d(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.mix(F.gelu(self.dilated(F.gelu(x))))


class Wav2Vec2Encoder(AudioEncoder):
    """Hugging Face Wav2Vec2Model from a local folder (facebook/wav2vec2-base-960h layout).

    feature_extractor (CNN, frozen, 50 Hz) -> linear interpolation to n_frames ->
    feature_projection -> transformer encoder (trainable) -> Linear(hidden_size -> out_dim).
    The wave is normalised to zero mean and unit variance first when the folder's
    preprocessor_config.json asks for it (base-960h does; it is the default).
    Attention memory grows with the square of n_frames: callers split long clips into windows.
    """

    kind = "wav2vec2"
    # masked_spec_embed only serves SpecAugment, which is not applied: transformers draws its masks
    # from numpy's global RNG (unseeded training) and rejects windows shorter than the mask length.
    always_frozen = ("model.feature_extractor.", "model.masked_spec_embed")
    cnn_min_samples = 400  # the CNN's receptive field: shorter input yields no feature frame

    def __init__(self, path, out_dim: int = 64):
        super().__init__()
        from transformers import Wav2Vec2Model  # imported lazily: transformers is slow to import

        self.path = Path(path).expanduser().resolve()
        _check_wav2vec2_folder(self.path)
        try:
            self.model = Wav2Vec2Model.from_pretrained(str(self.path), local_files_only=True, use_safetensors=True)
        except (OSError, ValueError, RuntimeError, SafetensorError) as error:
            raise UserError(f"The wav2vec2 model in '{self.path}' could not be loaded ({_first_line(error)}).") from error
        self.model.freeze_feature_encoder()
        self.set_trainable(True)
        self.normalize_input = _reads_normalize_flag(self.path)
        self.out_dim = int(out_dim)
        self.project = nn.Linear(self.model.config.hidden_size, self.out_dim)

    def config(self) -> dict:
        return {"kind": self.kind, "path": str(self.path), "out_dim": self.out_dim}

    def forward(self, wave: torch.Tensor, n_frames: int) -> torch.Tensor:
        _check_wave(wave, n_frames)
        wave = wave.float()
        if self.normalize_input:
            wave = (wave - wave.mean(-1, keepdim=True)) / torch.sqrt(wave.var(-1, unbiased=False, keepdim=True) + 1e-7)
        if wave.shape[-1] < self.cnn_min_samples:
            wave = F.pad(wave, (0, self.cnn_min_samples - wave.shape[-1]))
        with torch.no_grad():
            cnn = self.model.feature_extractor(wave)  # (B, conv_dim, T50)
        cnn = F.interpolate(cnn, size=n_frames, mode="linear", align_corners=False)
        hidden, _ = self.model.feature_projection(cnn.transpose(1, 2))
        hidden = self.model.encoder(hidden, return_dict=True).last_hidden_state
        return self.project(hidden)


ENCODER_KINDS = {MelEncoder.kind: MelEncoder, Wav2Vec2Encoder.kind: Wav2Vec2Encoder}


def build_encoder(config: dict) -> AudioEncoder:
    """Rebuild an encoder from `encoder.config()` (untrained weights; load the state dict after)."""
    settings = dict(config)
    kind = settings.pop("kind", None)
    if kind not in ENCODER_KINDS:
        raise UserError(f"The model names an unknown audio front end {kind!r} (known: {', '.join(ENCODER_KINDS)}).")
    try:
        return ENCODER_KINDS[kind](**settings)
    except TypeError as error:
        raise UserError(f"The model's {kind} audio front end settings are invalid ({error}).") from error


def mel_filterbank(n_mels: int, n_fft: int, sample_rate: int) -> torch.Tensor:
    """(n_mels, n_fft // 2 + 1) triangular filters, HTK mel scale, 0 Hz to Nyquist, peak 1."""
    def hz_to_mel(hz):
        return 2595.0 * np.log10(1.0 + np.asarray(hz) / 700.0)

    def mel_to_hz(mel):
        return 700.0 * (10.0 ** (np.asarray(mel) / 2595.0) - 1.0)

    edges = mel_to_hz(np.linspace(hz_to_mel(0.0), hz_to_mel(sample_rate / 2), n_mels + 2))
    freqs = np.arange(n_fft // 2 + 1) * sample_rate / n_fft
    rising = (freqs[None, :] - edges[:-2, None]) / (edges[1:-1, None] - edges[:-2, None])
    falling = (edges[2:, None] - freqs[None, :]) / (edges[2:, None] - edges[1:-1, None])
    return torch.from_numpy(np.maximum(0.0, np.minimum(rising, falling))).float()


def _frame_positions(n_samples: int, n_frames: int, first: int, stop: int) -> np.ndarray:
    """Sample positions of the centres of frames [first, stop) when n_frames share n_samples."""
    return (np.arange(first, stop, dtype=np.float64) + 0.5) * (n_samples / n_frames)


def _interpolate_frames(hidden: torch.Tensor, positions: np.ndarray) -> torch.Tensor:
    """Linear interpolation of (B, C, M) at fractional indices `positions` (clamped) -> (B, C, n)."""
    last = hidden.shape[-1] - 1
    positions = np.clip(positions, 0.0, last)
    left = np.minimum(np.floor(positions).astype(np.int64), max(last - 1, 0))
    right = np.minimum(left + 1, last)
    weight = torch.from_numpy((positions - left).astype(np.float32)).to(hidden.device)
    left, right = torch.from_numpy(left).to(hidden.device), torch.from_numpy(right).to(hidden.device)
    return hidden[..., left] * (1.0 - weight) + hidden[..., right] * weight


def _check_wave(wave: torch.Tensor, n_frames: int) -> None:
    if wave.ndim != 2 or wave.shape[-1] == 0:
        raise ValueError(f"wave must be (batch, samples) with samples > 0, got {tuple(wave.shape)}")
    if int(n_frames) != n_frames or n_frames < 1:
        raise ValueError(f"n_frames must be a positive integer, got {n_frames}")


def _check_range(n_frames: int, start: int, end: int) -> None:
    if not 0 <= start < end <= n_frames:
        raise ValueError(f"frame range [{start}, {end}) is not inside [0, {n_frames})")


def _check_wav2vec2_folder(path: Path) -> None:
    hint = "point to a local copy of a Hugging Face wav2vec2 model such as facebook/wav2vec2-base-960h"
    if not path.is_dir():
        raise UserError(f"The wav2vec2 model folder '{path}' does not exist; {hint}.")
    config_file = path / "config.json"
    if not config_file.is_file():
        raise UserError(f"The wav2vec2 model folder '{path}' has no config.json; {hint}.")
    if not os.path.lexists(path / WAV2VEC2_WEIGHTS):
        if any(os.path.lexists(path / name) for name in ("pytorch_model.bin", "pytorch_model.bin.index.json")):
            raise UserError(f"The wav2vec2 model folder '{path}' has only pytorch_model.bin weights, a pickle that is "
                            f"never loaded; convert them to {WAV2VEC2_WEIGHTS} (transformers' save_pretrained does).")
        raise UserError(f"The wav2vec2 model folder '{path}' has no weights ({WAV2VEC2_WEIGHTS}); {hint}.")
    regular_file(path / WAV2VEC2_WEIGHTS, "wav2vec2 weights file")  # a FIFO would block the loader
    model_type = _read_json_object(config_file).get("model_type")
    if model_type != "wav2vec2":
        raise UserError(f"The model in '{path}' is a {model_type!r} model, not wav2vec2.")


def _reads_normalize_flag(path: Path) -> bool:
    preprocessor = path / "preprocessor_config.json"
    if not preprocessor.is_file():
        return True
    return bool(_read_json_object(preprocessor).get("do_normalize", True))


def _read_json_object(file: Path) -> dict:
    """A small JSON object file of a wav2vec2 folder, its size checked before it is read."""
    regular_file(file, "wav2vec2 settings file", MAX_CARD_BYTES)
    try:
        settings = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise UserError(f"The {file.name} in '{file.parent}' could not be read ({_first_line(error)}).") from error
    if not isinstance(settings, dict):
        raise UserError(f"The {file.name} in '{file.parent}' is not a JSON object.")
    return settings


def _first_line(error: Exception) -> str:
    """The first sentence of an error's text: the message it goes into must stay one sentence."""
    lines = str(error).strip().splitlines()
    if not lines:
        return type(error).__name__
    return re.split(r"(?<=\.)\s+(?=[A-Z])", lines[0])[0].rstrip(".")
