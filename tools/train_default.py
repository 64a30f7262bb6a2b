"""Regenerate the shipped default model from nothing: corpus, face model, head model, card.

    .venv/bin/python -m tools.train_default [--work out/models/default] [--face-steps 6000] ...

Every stage resumes where it stopped (the corpus skips written utterances; training continues
from its state file), so the command can be rerun after an interruption. The finished model is
copied to assets/models/default with its measured quality in the card.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSET = ROOT / "assets" / "models" / "default"
DEFAULT_STYLE = "festival/slt_hts"  # the most natural training voice: a neutral default style


def run(*args: str) -> None:
    print("+", " ".join(args), flush=True)
    subprocess.run([sys.executable, *args], cwd=ROOT, check=True)


def stage_done(work: Path, part: str, steps: int) -> bool:
    card = work / "card.json"
    if not card.is_file():
        return False
    done = json.loads(card.read_text()).get("training", {}).get(part, {}).get("steps_done", 0)
    return done >= steps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--utterances", type=int, default=3000)
    p.add_argument("--work", type=Path, default=ROOT / "out" / "models" / "default")
    p.add_argument("--face-steps", type=int, default=4000)
    p.add_argument("--head-steps", type=int, default=1500)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)

    run("-m", "tools.corpus.build", "--out", str(args.corpus), "--utterances", str(args.utterances))
    common = ["--data", str(args.corpus), "--out", str(args.work), "--threads", str(args.threads),
              "--log-every", "100", "--save-every", "250"]
    if not stage_done(args.work, "face", args.face_steps):
        run("-m", "engine", "train", "--part", "face", "--steps", str(args.face_steps), "--closure-weight", "4",
            *common)
    if not stage_done(args.work, "head", args.head_steps):
        run("-m", "engine", "train", "--part", "head", "--steps", str(args.head_steps), "--window", "90",
            "--batch", "32", *common)
    card_path = args.work / "card.json"
    card = json.loads(card_path.read_text())
    card.update({"name": "3DiFACE default (synthetic voices, ARKit)", "default_style": DEFAULT_STYLE,
                 "data": json.loads((args.corpus / "manifest.json").read_text())["hours"]})
    card_path.write_text(json.dumps(card, indent=2))
    run("-m", "tools.quality", "--model", str(args.work), "--corpus", str(args.corpus), "--write-card")
    ASSET.mkdir(parents=True, exist_ok=True)
    for name in ("card.json", "weights.safetensors"):
        shutil.copy2(args.work / name, ASSET / name)
    print(f"default model written to {ASSET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
