"""A synthetic target speaker for the personalisation measurement (tools/personalise_report.py).

    .venv/bin/python -m tools.personalise_speaker --out out/personalise/speaker [--seconds 165]

An espeak-ng voice none of the training voices uses (New York English, female variant 3) speaks
the corpus's held-out sentences with a style outside every training speaker's range: the
training styles draw openness from 0.8-1.2, articulation from 0.8-1.15 and smile bias from
0-0.15 (tools/corpus/voices.py); this speaker opens 1.7x, articulates 1.3x and smiles 0.35.
The utterances are written in the corpus format (tools/corpus/README.md), numbered in speaking
order; writing is resumable.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .corpus.build import PlanItem, corpus_sentences, make_utterance
from .corpus.voices import SpeakerStyle, Voice

TARGET_VOICE = Voice("espeak/en-us-nyc+f3", "espeak", "en-us-nyc+f3", 0.0, heldout=True)
TARGET_STYLE = SpeakerStyle(openness=1.7, articulation=1.3, smile_bias=0.35, asymmetry=0.0, brow_activity=0.7,
                            blink_interval_s=3.5, nod_deg=2.0, tilt_deg=1.0, drift_deg=1.5, tilt_bias_deg=0.0)
CORPUS_SEED = 1234  # the corpus's default seed: its held-out sentences are the ones used here


def utterance_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("*.npz") if not p.name.endswith(".tmp.npz"))


def build_speaker(folder: Path, seconds: float, seed: int = 7) -> list[Path]:
    """Write utterances until they hold at least `seconds` of speech; returns them in order."""
    folder.mkdir(parents=True, exist_ok=True)
    pool, _train, heldout = corpus_sentences(CORPUS_SEED, 2500)
    rng = np.random.default_rng(seed)
    total, k = 0.0, 0
    while total < seconds:
        if k >= len(heldout):
            raise SystemExit(f"only {total:.0f} s of held-out sentences exist")
        item = PlanItem(index=k, split="test", voice_id=TARGET_VOICE.id, sentence_index=heldout[k],
                        text=pool[heldout[k]], tempo=1.0, cents=0.0, words_per_minute=int(rng.integers(150, 181)),
                        espeak_pitch=int(rng.integers(40, 61)), seed=int(rng.integers(2**31)))
        path = folder / item.file_name
        if not path.exists():
            make_utterance(str(folder), TARGET_VOICE, TARGET_STYLE, item, None)
        with np.load(path) as data:
            total += float(json.loads(str(data["meta_json"]))["duration_s"])
        k += 1
    return utterance_files(folder)[:k]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/personalise/speaker"))
    parser.add_argument("--seconds", type=float, default=165.0)
    args = parser.parse_args(argv)
    files = build_speaker(args.out, args.seconds)
    print(f"{len(files)} utterances in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
