"""Fine-tune the speech model into the shipped default: emotion as a per-frame input of both
U-Nets, and the ARKit shapes emotion drives as more face channels.

    .venv/bin/python -m tools.train_emotion [--base out/models/speech] [--work out/models/emotion]
        [--face-steps 400] [--head-steps 150] [--install]
    .venv/bin/python -m tools.train_emotion --recipe shipped --install   # what `make model` runs

Stages (each resumes where it stopped, so the command can be rerun after an interruption):
1. the emotion corpus (tools.corpus.emotion_build) from data/corpus, when missing;
2. the grown model: the speech model's weights (tools.train_default) with the new ones zero
   (engine.models.extend), so for neutral it starts out sampling exactly as the speech model; the
   new channels' normalisation and the direct emotion path's start (each emotion's mean offset
   per channel, lip-gap shapes excepted) are fitted on the emotion corpus's training split. With
   every emotion weight at zero instead, 300 steps left the new channels all but unmoved (an
   emotion changed them by less than 0.01), as two zero weights in series learn slowly;
3. the face U-Net (encoder frozen: the head model's features stay valid) with the closure
   fine-tune's losses (configs/default_model/closure.json: long windows, lip aperture on shut
   and open-vowel frames), over a whole cosine schedule; optionally with the speech model as a
   teacher on neutral frames;
4. the head U-Net, with the same frozen encoder.
`--recipe shipped` runs instead every run that made the shipped default, in order (SHIPPED_RUNS).
Then tools.quality records the model's lip-sync in its card, and tools.emotion_quality measures
its emotions (docs/emotion.md).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from engine.core.channels import ARKIT_EMOTION_CHANNELS, ARKIT_TONGUE_CHANNELS
from tools.train_default import CLOSURE_RECIPE, EMA, ROOT, SEED, install, run, stage_done, start_stage

SPEECH_MODEL = ROOT / "out" / "models" / "speech"  # tools.train_default's work folder
BUNDLED = ROOT / "assets" / "models" / "default"  # engine.models.card.DEFAULT_MODEL_FOLDER
NAME = "3DiFACE default (synthetic voices, ARKit, emotions)"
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
_SHAPES_X4 = {c: 4.0 for c in EMOTION_SHAPE_WEIGHTED if c not in ARKIT_TONGUE_CHANNELS}
_DISGUST_AND_TONGUE = {"noseSneer_L": 12.0, "noseSneer_R": 12.0, "mouthFrown_L": 4.0, "mouthFrown_R": 4.0,
                       "tongueOut": 4.0}
# The runs that made the shipped default from the speech model, in order (sessions 9-12, the
# commands in docs/emotion.md; the card's training history records each): (part, steps it ran,
# its settings over FACE_STAGE or HEAD_STAGE). With the encoder frozen the face and the head
# networks train apart, so only each part's own order matters. The first two were stopped part way
# through their schedules and are replayed so. The first runs had the corpus without the tongue,
# grown by tongueOut later; a replay has it from the start.
SHIPPED_RUNS = (
    ("face", 200, {"steps": 400}),
    ("face", 600, {"steps": 1000}),
    ("face", 2000, {"steps": 2000}),
    ("face", 3000, {"steps": 3000, "channel_weights": _SHAPES_X4}),
    ("face", 2000, {"steps": 2000, "channel_weights": {**_SHAPES_X4, "tongueOut": 4.0}}),
    ("face", 1500, {"steps": 1500, "lr": 0.0003}),
    ("face", 1500, {"steps": 1500, "lr": 0.0003, "channel_weights": _DISGUST_AND_TONGUE}),
    # The speech model as teacher on neutral frames: neutral lip-sync back at the speech model's
    # on the training voices (40), then closer to it on real speech (200; docs/emotion.md).
    ("face", 1500, {"steps": 1500, "lr": 0.0003, "channel_weights": _DISGUST_AND_TONGUE, "teacher_weight": 40.0}),
    ("face", 1500, {"steps": 1500, "lr": 0.0003, "channel_weights": _DISGUST_AND_TONGUE, "teacher_weight": 200.0}),
    ("head", 150, {"steps": 150}),
    ("head", 500, {"steps": 500}),
    ("head", 1000, {"steps": 1000}),
)


def stage_settings(part: str, settings: dict, teacher: Path) -> dict:
    """A run's full settings: its stage's, the run's own, the teacher's folder when it has one."""
    full = {**(FACE_STAGE if part == "face" else HEAD_STAGE), "channel_weights": {}, **settings}
    if full.get("teacher_weight"):  # the card records it inside the repository as a relative path
        full["teacher"] = str(teacher.resolve().relative_to(ROOT)) if teacher.resolve().is_relative_to(ROOT) else str(teacher)
    return full


def matched(settings: dict) -> dict:
    """The settings a finished run is recognised by: not where its teacher lay, nor where it stopped."""
    return {k: v for k, v in settings.items() if k not in ("teacher", "stop_at", "keep_every")}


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
    grown.card["name"] = NAME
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
    p.add_argument("--base", type=Path, default=SPEECH_MODEL, help="the speech model (tools.train_default)")
    p.add_argument("--work", type=Path, default=ROOT / "out" / "models" / "emotion")
    p.add_argument("--face-steps", type=int, default=400)
    p.add_argument("--head-steps", type=int, default=150)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--install", action="store_true", help=f"copy the finished model to {BUNDLED.relative_to(ROOT)}")
    p.add_argument("--recipe", choices=("shipped",), default=None,
                   help="run every run that made the shipped default (SHIPPED_RUNS) instead of one face and one head stage")
    p.add_argument("--shape-weight", type=float, default=1.0,
                   help="weight of the shapes grown for this model (EMOTION_SHAPE_WEIGHTED) in the face stage's channel loss")
    p.add_argument("--weigh", action="append", default=[], metavar="CHANNEL=WEIGHT",
                   help="a channel's weight in the face stage's channel loss, over --shape-weight (repeatable)")
    p.add_argument("--face-lr", type=float, default=FACE_STAGE["lr"], help="the face stage's learning rate")
    p.add_argument("--teacher", type=Path, default=None,
                   help="a model (the grown model's start, default: --base) whose predictions the face stage also learns on neutral frames")
    p.add_argument("--teacher-weight", type=float, default=0.0,
                   help="the weight of that loss (0: no teacher); it keeps neutral lip-sync where the start had it")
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
    teacher = args.teacher or args.base
    if args.recipe == "shipped":
        stages = [(part, ran, stage_settings(part, settings, teacher)) for part, ran, settings in SHIPPED_RUNS]
    else:
        face = {"steps": args.face_steps, "lr": args.face_lr}
        weights = {c: args.shape_weight for c in EMOTION_SHAPE_WEIGHTED} if args.shape_weight != 1.0 else {}
        weights.update(channel_weight(w) for w in args.weigh)
        face["channel_weights"] = weights
        if args.teacher_weight:
            face["teacher_weight"] = args.teacher_weight
        if args.keep_every:
            face["keep_every"] = args.keep_every
        stages = [] if args.skip_face else [("face", args.face_steps, stage_settings("face", face, teacher))]
        stages.append(("head", args.head_steps, stage_settings("head", {"steps": args.head_steps}, teacher)))
    for part, ran, settings in stages:
        if stage_done(args.work, part, ran, **matched(settings)):
            continue
        if ran < settings["steps"]:
            settings = {**settings, "stop_at": ran}
        start_stage(args.work, part, **matched(settings))
        run("-m", "engine", "train", "--config", str(recipe(args.work, f"{part}_recipe", part, settings)), *common)
    card_path = args.work / "card.json"
    card = json.loads(card_path.read_text())
    card.update({"name": NAME,
                 "data": {**card.get("data", {}), "corpus": "tools/corpus/emotion_build.py (the synthetic corpus with "
                          "emotion layers, tools/corpus/emotion_layers.py)",
                          "hours": json.loads((args.corpus / "manifest.json").read_text())["hours"]}})
    card_path.write_text(json.dumps(card, indent=2))
    print(f"emotion model written to {args.work}")
    if args.install:
        run("-m", "tools.quality", "--model", str(args.work), "--corpus", str(args.source_corpus), "--write-card")
        install(args.work, BUNDLED)
        print(f"installed as {BUNDLED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
