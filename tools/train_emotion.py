"""Fine-tune the shipped default model into the emotion model: emotion as a per-frame input of
both U-Nets, and the ARKit shapes emotion drives as more face channels.

    .venv/bin/python -m tools.train_emotion [--work out/models/emotion] [--face-steps 400] [--head-steps 150]

Stages (each resumes where it stopped, so the command can be rerun after an interruption):
1. the emotion corpus (tools.corpus.emotion_build) from data/corpus, when missing;
2. the grown model: the shipped weights with the new ones zero (engine.models.extend), so for
   neutral it starts out sampling exactly as the shipped model; the new channels' normalisation
   and the direct emotion path's start (each emotion's mean offset per channel, lip-gap shapes
   excepted) are fitted on the emotion corpus's training split. With every emotion weight at
   zero instead, 300 steps left the new channels all but unmoved (an emotion changed them by
   less than 0.01), as two zero weights in series learn slowly;
3. the face U-Net (encoder frozen: the head model's features stay valid) with the closure
   fine-tune's losses (configs/default_model/closure.json: long windows, lip aperture on shut
   and open-vowel frames), over a whole cosine schedule;
4. the head U-Net, with the same frozen encoder.
Then tools.emotion_quality measures it (docs/emotion.md).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from engine.core.channels import ARKIT_EMOTION_CHANNELS, ARKIT_TONGUE_CHANNELS
from tools.train_default import CLOSURE_RECIPE, EMA, ROOT, SEED, install, run, stage_done, start_stage

ASSET = ROOT / "assets" / "models" / "default"
BUNDLED = ROOT / "assets" / "models" / "emotion"  # engine.models.card.BUNDLED_MODEL_FOLDERS["emotion"]
EMOTION_CORPUS = ROOT / "data" / "emotion_corpus"
# The face stage: the closure stage's losses and windows; a whole schedule at its rate, and the
# emotion dropped on 10 % of the samples (classifier-free), as the audio is.
# The new weights start at zero and must learn within a short CPU budget: the first face stage's
# rate (1e-3, not the closure stage's 3e-4, which after 150 steps had left the emotion input
# unused) and 16 windows a batch rather than 20.
FACE_STAGE = {"lr": 0.001, "batch": 16, "emotion_drop": 0.1}
# The shapes grown for this model (the emotions', the tongue's) and the smile (AU 12, which speech
# moves only a little): their signal is on some frames alone (emotional ones, TH and DH), averaged
# with the speech channels and outweighed by the lip aperture's terms; at weight 1 the lower face
# learnt slowest (docs/emotion.md).
EMOTION_SHAPE_WEIGHTED = ARKIT_EMOTION_CHANNELS + ARKIT_TONGUE_CHANNELS + ("mouthSmile_L", "mouthSmile_R")
HEAD_STAGE = {"lr": 0.001, "window": 90, "batch": 32, "emotion_drop": 0.1, "train_encoder": False}


def grow(base: Path, corpus: Path, work: Path) -> None:
    """Write the shipped model grown for emotion into `work` (once)."""
    from engine.models.checkpoint import load_model, save_model
    import torch

    from engine.models.extend import fit_emotion_offsets, with_emotion
    from tools.corpus.emotion_layers import LIP_GAP_SHAPES
    from engine.models.model import Normaliser
    from engine.research.datasets import load_split

    if (work / "card.json").is_file():
        return
    model = load_model(base)
    train = load_split(corpus, "train")
    manifest = json.loads((corpus / "manifest.json").read_text())
    channels = manifest["face_channels"]
    if tuple(channels[:len(model.layout.face)]) != tuple(model.layout.face):
        raise SystemExit(f"the emotion corpus's channels must begin with the model's {model.layout.face}")
    new = tuple(channels[len(model.layout.face):])
    norm = Normaliser.fit(np.concatenate([u.face[:, len(model.layout.face):] for u in train]))
    if model.emotion_dim:  # an emotion model gaining channels (the tongue) keeps its trained emotion path
        grown = with_emotion(model, new, norm)
    else:
        features = np.concatenate([u.emotion for u in train])
        face_norm = Normaliser(np.concatenate([model.face_norm.mean, norm.mean]),
                               np.concatenate([model.face_norm.std, norm.std]))
        faces = face_norm.encode(torch.from_numpy(np.concatenate([u.face for u in train]))).numpy()
        heads = model.head_norm.encode(torch.from_numpy(np.concatenate([u.head for u in train]))).numpy()
        # The direct path starts at each emotion's mean offset, except on the shapes that move the
        # lip gap: there the emotion must give way to closures and open vowels, which only the
        # network's levels, hearing the audio, can learn.
        keep = np.array([c not in LIP_GAP_SHAPES for c in channels])
        grown = with_emotion(model, new, norm, fit_emotion_offsets(features, faces, keep),
                             fit_emotion_offsets(features, heads))
    grown.card["name"] = "3DiFACE emotion (synthetic voices, ARKit + emotion)"
    save_model(grown, work, {"grown_from": {"model": str(base.relative_to(ROOT)) if base.is_relative_to(ROOT) else str(base),
                                            "weights_sha256": model.card.get("weights_sha256")}})


def channel_weight(text: str) -> tuple[str, float]:
    """'noseSneer_L=8' as (channel, weight)."""
    name, _, weight = text.partition("=")
    try:
        return name.strip(), float(weight)
    except ValueError:
        raise SystemExit(f"--weigh takes CHANNEL=WEIGHT, not {text!r}") from None


def recipe(work: Path, name: str, part: str, train: dict) -> Path:
    """A recipe file in the work folder: the closure recipe's training section under `train`."""
    closure = json.loads(CLOSURE_RECIPE.read_text())
    base = dict(closure["train"]) if part == "face" else {}
    base.pop("stop_at", None)
    body = {"description": f"emotion fine-tune, {part} (tools/train_emotion.py)", "dataset": "corpus",
            "part": part, "train": {**base, **train}}
    path = work / f"{name}.json"
    path.write_text(json.dumps(body, indent=1))
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source-corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--corpus", type=Path, default=EMOTION_CORPUS)
    p.add_argument("--base", type=Path, default=ASSET)
    p.add_argument("--work", type=Path, default=ROOT / "out" / "models" / "emotion")
    p.add_argument("--face-steps", type=int, default=400)
    p.add_argument("--head-steps", type=int, default=150)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--install", action="store_true", help=f"copy the finished model to {BUNDLED.relative_to(ROOT)}")
    p.add_argument("--shape-weight", type=float, default=1.0,
                   help="weight of the shapes grown for this model (EMOTION_SHAPE_WEIGHTED) in the face stage's channel loss")
    p.add_argument("--weigh", action="append", default=[], metavar="CHANNEL=WEIGHT",
                   help="a channel's weight in the face stage's channel loss, over --shape-weight (repeatable)")
    p.add_argument("--face-lr", type=float, default=FACE_STAGE["lr"], help="the face stage's learning rate")
    p.add_argument("--teacher", type=Path, default=None,
                   help="a model (the grown model's start, default: --base) whose predictions the face stage also learns on neutral frames")
    p.add_argument("--teacher-weight", type=float, default=0.0,
                   help="the weight of that loss (0: no teacher); it keeps neutral lip-sync where the start had it")
    p.add_argument("--teacher-aperture-weight", type=float, default=0.0,
                   help="the same on the two predictions' lip aperture (the demo head's, as the closure recipe measures it)")
    p.add_argument("--keep-every", type=int, default=0,
                   help="keep the face stage's model every this many steps in WORK/snapshots, to choose from on the validation split")
    p.add_argument("--skip-face", action="store_true",
                   help="keep the face stage as far as it got (its last saved average) and go on to the head")
    args = p.parse_args(argv)
    if not (args.corpus / "manifest.json").is_file():
        run("-m", "tools.corpus.emotion_build", "--source", str(args.source_corpus), "--out", str(args.corpus))
    args.work.mkdir(parents=True, exist_ok=True)
    grow(args.base, args.corpus, args.work)
    common = ["--data", str(args.corpus), "--out", str(args.work), "--threads", str(args.threads),
              "--log-every", "50", "--save-every", "100", "--seed", str(args.seed), "--ema", str(EMA)]
    face = {**FACE_STAGE, "steps": args.face_steps, "lr": args.face_lr}
    weights = {c: args.shape_weight for c in EMOTION_SHAPE_WEIGHTED} if args.shape_weight != 1.0 else {}
    weights.update(channel_weight(w) for w in args.weigh)
    if weights:
        face["channel_weights"] = weights
    if args.teacher_weight or args.teacher_aperture_weight:
        face.update(teacher=str(args.teacher or args.base), teacher_weight=args.teacher_weight,
                    teacher_aperture_weight=args.teacher_aperture_weight)
    if args.keep_every:
        face["keep_every"] = args.keep_every
    if not (args.skip_face or stage_done(args.work, "face", args.face_steps, **face)):
        start_stage(args.work, "face", **face)
        run("-m", "engine", "train", "--config", str(recipe(args.work, "face_recipe", "face", face)), *common)
    head = {**HEAD_STAGE, "steps": args.head_steps}
    if not stage_done(args.work, "head", args.head_steps, **head):
        start_stage(args.work, "head", **head)
        run("-m", "engine", "train", "--config", str(recipe(args.work, "head_recipe", "head", head)), *common)
    card_path = args.work / "card.json"
    card = json.loads(card_path.read_text())
    card.update({"name": "3DiFACE emotion (synthetic voices, ARKit + emotion)",
                 "data": {**card.get("data", {}), "corpus": "tools/corpus/emotion_build.py (the synthetic corpus with "
                          "emotion layers, tools/corpus/emotion_layers.py)",
                          "hours": json.loads((args.corpus / "manifest.json").read_text())["hours"]}})
    card_path.write_text(json.dumps(card, indent=2))
    print(f"emotion model written to {args.work}")
    if args.install:
        install(args.work, BUNDLED)
        print(f"installed as {BUNDLED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
