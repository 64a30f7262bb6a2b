"""festival: one process synthesises a batch of texts (its start-up costs ~0.2 s).

A generated Scheme script selects the voice, synthesises each text, and saves the wave and
the segment end times (utt.save.segs) next to each other.
"""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import soundfile as sf

from engine.speech.phonemes import festival_to_arpabet

from .synthesis import Synthesis, close_to_duration, phones_from_ends


def scheme_string(text: str) -> str:
    cleaned = text.replace("\\", " ").replace('"', " ")
    return f'"{cleaned}"'


def parse_segs(text: str) -> list[tuple[str, float]]:
    """utt.save.segs: a '#' header line, then 'end_time 100 phone' per segment."""
    pairs = []
    for line in text.splitlines():
        fields = line.split()
        if len(fields) == 3 and fields[0] != "#":
            pairs.append((festival_to_arpabet(fields[2]), float(fields[0])))
    return pairs


def synthesize_festival(texts: list[str], voice: str) -> list[Synthesis]:
    with tempfile.TemporaryDirectory(prefix="festival_") as tmp:
        tmp = Path(tmp)
        lines = [f"(voice_{voice})"]
        for i, text in enumerate(texts):
            lines += [
                f"(set! u (Utterance Text {scheme_string(text)}))",
                "(utt.synth u)",
                f'(utt.save.wave u "{tmp}/{i}.wav" \'riff)',
                f'(utt.save.segs u "{tmp}/{i}.segs")',
            ]
        script = tmp / "batch.scm"
        script.write_text("\n".join(lines) + "\n")
        subprocess.run(["festival", "-b", str(script)], capture_output=True, check=True,
                       timeout=60 + 10 * len(texts))
        out = []
        for i in range(len(texts)):
            audio, sr = sf.read(tmp / f"{i}.wav", dtype="float32")
            pairs = parse_segs((tmp / f"{i}.segs").read_text())
            out.append(Synthesis(audio, sr, close_to_duration(phones_from_ends(pairs), len(audio) / sr)))
    return out
