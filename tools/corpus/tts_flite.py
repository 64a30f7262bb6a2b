"""flite: one process per utterance (it starts in milliseconds); timings from -psdur."""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import soundfile as sf

from engine.speech.phonemes import festival_to_arpabet

from .synthesis import Synthesis, close_to_duration, phones_from_ends


def parse_psdur(text: str) -> list[tuple[str, float]]:
    """flite -psdur prints 'phone:end_time' pairs separated by spaces."""
    pairs = []
    for token in text.split():
        label, _, end = token.rpartition(":")
        if label:
            pairs.append((festival_to_arpabet(label), float(end)))
    return pairs


def synthesize_flite(text: str, voice: str) -> Synthesis:
    with tempfile.TemporaryDirectory(prefix="flite_") as tmp:
        wav = Path(tmp) / "out.wav"
        result = subprocess.run(
            ["flite", "-voice", voice, "-psdur", "-t", text, "-o", str(wav)],
            capture_output=True, text=True, check=True, timeout=120,
        )
        audio, sr = sf.read(wav, dtype="float32")
    phones = close_to_duration(phones_from_ends(parse_psdur(result.stdout)), len(audio) / sr)
    return Synthesis(audio, sr, phones)
