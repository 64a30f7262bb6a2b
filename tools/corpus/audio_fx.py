"""Speed and pitch variation of synthesised audio (sox), and conversion to the corpus format."""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np
import soundfile as sf
import soxr

from .synthesis import Phone, Synthesis, close_to_duration, scale_times

CORPUS_SAMPLE_RATE = 16000


def tempo_and_pitch(synthesis: Synthesis, tempo: float, cents: float) -> Synthesis:
    """sox tempo (WSOLA, pitch kept) and pitch shift; phone times scale with the duration."""
    if abs(tempo - 1.0) < 1e-3 and abs(cents) < 1.0:
        return synthesis
    with tempfile.TemporaryDirectory(prefix="sox_") as tmp:
        src, dst = Path(tmp) / "in.wav", Path(tmp) / "out.wav"
        sf.write(src, synthesis.audio, synthesis.sample_rate, subtype="FLOAT")
        effects = ["tempo", "-s", f"{tempo:.4f}"] if abs(tempo - 1.0) >= 1e-3 else []
        if abs(cents) >= 1.0:
            effects += ["pitch", f"{cents:.1f}"]
        subprocess.run(["sox", str(src), str(dst), *effects], check=True, capture_output=True, timeout=60)
        audio, sr = sf.read(dst, dtype="float32")
    factor = len(audio) / len(synthesis.audio)
    phones = close_to_duration(scale_times(synthesis.phones, factor), len(audio) / sr)
    return Synthesis(audio, sr, phones)


def to_corpus_audio(synthesis: Synthesis, level_dbfs: float) -> Synthesis:
    """16 kHz mono, loud frames at `level_dbfs` RMS, peaks kept below full scale."""
    audio = synthesis.audio.astype(np.float32)
    if audio.ndim > 1:
        audio = audio.mean(axis=1)
    if synthesis.sample_rate != CORPUS_SAMPLE_RATE:
        audio = soxr.resample(audio, synthesis.sample_rate, CORPUS_SAMPLE_RATE).astype(np.float32)
    hop = CORPUS_SAMPLE_RATE // 50
    n = max(1, len(audio) // hop)
    frame_rms = np.sqrt(np.mean(audio[: n * hop].reshape(n, hop) ** 2, axis=1) + 1e-12)
    loud_rms = np.percentile(frame_rms, 90) if len(audio) >= hop else 1.0
    audio = audio * (10 ** (level_dbfs / 20) / max(loud_rms, 1e-6))
    peak = np.abs(audio).max()
    if peak > 0.98:
        audio *= 0.98 / peak
    phones = close_to_duration(synthesis.phones, len(audio) / CORPUS_SAMPLE_RATE)
    return Synthesis(audio, CORPUS_SAMPLE_RATE, phones)


def pad_with_silence(synthesis: Synthesis, lead_s: float, trail_s: float) -> Synthesis:
    """Silence before and after the speech, so every clip starts and ends at rest
    (espeak-ng, for one, stops right at the last phone)."""
    sr = synthesis.sample_rate
    lead, trail = int(lead_s * sr), int(trail_s * sr)
    audio = np.concatenate([np.zeros(lead, np.float32), synthesis.audio.astype(np.float32),
                            np.zeros(trail, np.float32)])
    shift = lead / sr
    phones = [Phone(p.label, p.start + shift, p.end + shift) for p in synthesis.phones]
    return Synthesis(audio, sr, close_to_duration(phones, len(audio) / sr))
