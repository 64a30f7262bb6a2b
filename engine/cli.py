"""Command line: generate takes from audio, and train models, without Blender.

  python -m engine generate AUDIO [--model DIR] --out FILE.{npz,json,csv} [--fps 30] [--takes K]
                                  [--seed S] [--guidance s] [--steps N] [--style NAME]
  python -m engine train --data CORPUS --out MODEL_DIR --part face|head [--steps N] ...
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from .errors import UserError

DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "assets" / "models" / "default"


def _generate(args) -> int:
    from .audio import SAMPLE_RATE, load_audio
    from .checkpoint import load_model
    from .export import write_takes
    from .pipeline import GenerationJob, GenerationRequest, run
    from .sampling import SampleSettings
    from .timing import frames_for_duration

    model = load_model(args.model)
    samples = load_audio(args.audio)
    n = frames_for_duration(samples.shape[0] / SAMPLE_RATE, args.fps)
    settings = SampleSettings(takes=args.takes, seed=args.seed, guidance=args.guidance,
                              steps=None if args.steps == 0 else args.steps, style=args.style)
    started = time.perf_counter()
    takes = run(GenerationJob(model, GenerationRequest(samples, args.fps, n, settings)))
    meta = {"audio": str(args.audio), "model": str(args.model), "seed": args.seed, "guidance": args.guidance,
            "steps": args.steps, "takes": args.takes, "style": args.style or model.default_style}
    paths = write_takes(args.out, takes, model.layout, meta)
    print(json.dumps({"frames": n, "fps": args.fps, "takes": len(takes), "seconds": round(time.perf_counter() - started, 3),
                      "written": [str(p) for p in paths]}))
    return 0


def _train(args) -> int:
    from .datasets import load_corpus
    from .training import TrainConfig, Trainer, log_to, setup_distributed

    setup_distributed()
    cfg = TrainConfig(part=args.part, steps=args.steps, batch=args.batch, window=args.window, lr=args.lr,
                      seed=args.seed, closure_weight=args.closure_weight, augment=args.augment,
                      threads=args.threads, save_every=args.save_every, log_every=args.log_every)
    out = Path(args.out)
    continued = _existing_model(out)
    train_clips, val_clips, styles = load_corpus(args.data, styles=continued.styles if continued else None)
    model = continued or _new_model(args, styles)
    trainer = Trainer(model, train_clips, val_clips, cfg, out, log=log_to(out / f"train_{args.part}.log"))
    print(json.dumps(trainer.run()))
    return 0


def _existing_model(out: Path):
    """The model being continued in `out` (the head trains on the face model's encoder), if any."""
    from .checkpoint import CARD_NAME, load_model

    return load_model(out) if (out / CARD_NAME).is_file() else None


def _new_model(args, styles: list[str]):
    from .channels import ARKIT_LAYOUT
    from .model import TalkingHeadModel

    if args.part == "head":
        raise UserError(f"Train the face model into {args.out} first: the head model uses its audio encoder.")
    encoder = json.loads(args.encoder) if args.encoder else {"kind": "mel"}
    face = json.loads(args.face_config) if args.face_config else None
    return TalkingHeadModel.create(ARKIT_LAYOUT, styles, encoder_config=encoder, face_config=face)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m engine", description="3DiFACE engine without Blender.")
    sub = parser.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="generate takes of face and head motion from an audio file")
    g.add_argument("audio", type=Path)
    g.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    g.add_argument("--out", type=Path, required=True, help="output file: .npz, .json or .csv")
    g.add_argument("--fps", type=float, default=30.0)
    g.add_argument("--takes", type=int, default=1)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--guidance", type=float, default=0.5, help="classifier-free guidance scale s")
    g.add_argument("--steps", type=int, default=20, help="sampling steps; 0 = the full 1000-step DDPM")
    g.add_argument("--style", default=None)
    g.set_defaults(func=_generate)
    t = sub.add_parser("train", help="train the face or head model on a corpus folder")
    t.add_argument("--data", type=Path, required=True)
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--part", choices=["face", "head"], default="face")
    t.add_argument("--steps", type=int, default=2000)
    t.add_argument("--batch", type=int, default=64)
    t.add_argument("--window", type=int, default=30)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--closure-weight", type=float, default=0.0)
    t.add_argument("--augment", type=float, default=1.0)
    t.add_argument("--threads", type=int, default=0)
    t.add_argument("--save-every", type=int, default=500)
    t.add_argument("--log-every", type=int, default=50)
    t.add_argument("--encoder", default=None, help='encoder config as JSON, e.g. {"kind": "mel"}')
    t.add_argument("--face-config", default=None, help="face U-Net overrides as JSON")
    t.set_defaults(func=_train)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
