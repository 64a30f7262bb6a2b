"""The speech model from nothing, the first half of `make model`: corpus, face model, head model, card.

    .venv/bin/python -m tools.train_default [--work out/models/speech] [--face-steps 4000] ...

Stages: face model (encoder + U-Net, plus a phone classification loss on the audio features in
which the bilabials weigh most), head model, a U-Net pass with the encoder frozen, and the closure
fine-tune of configs/default_model/closure.json (the U-Net alone again, on windows that cover its
receptive field, with a loss on the demo head's lip aperture). Every stage resumes where it
stopped (the corpus skips written utterances; training continues from its state file), so the
command can be rerun after an interruption.
The finished model (24 ARKit speech channels, no emotion; the default until the emotion model
replaced it) is measured into its card and copied to assets/models/speech, where it ships beside
the default; tools.train_emotion then grows it into the default.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSET = ROOT / "assets" / "models" / "speech"  # engine.models.card.BUNDLED_MODEL_FOLDERS["speech"]
CLOSURE_RECIPE = ROOT / "configs" / "default_model" / "closure.json"
DEFAULT_STYLE = "festival/slt_hts"  # the most natural training voice: a neutral default style
# Chosen by measurement on the held-out split (README, "Quality"): 10 steps matched 20 and 50;
# a scale other than 1 acts below 0.8 of the noise schedule (engine.generation.sampling.SampleSettings).
SAMPLER = {"steps": 10, "eta": 0.5, "guidance": 1.0, "guidance_limit": 0.8}
# The face stage also learns to name each frame's phone from its audio features: denser supervision
# that carries over to voices never heard (README, "The default model and its quality").
PHONE_WEIGHT = 2.0
# Within that loss P, B and M weigh 4x: rare, brief, and the closures the lips must not miss.
BILABIAL_PHONE_WEIGHT = 4.0
# Every stage saves an exponential moving average of its weights: the last stage stops while its
# learning rate is still high, where single checkpoints swing (README, "The default model and its quality").
EMA = 0.999
# The shipped run's seed: of seeds 0 and 1 it closed more bilabials on the validation split.
SEED = 1


def run(*args: str) -> None:
    print("+", " ".join(args), flush=True)
    subprocess.run([sys.executable, *args], cwd=ROOT, check=True)


def install(work: Path, folder: Path) -> None:
    """Copy a trained model's card and weights from its work folder to where it ships."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("card.json", "weights.safetensors"):
        shutil.copy2(work / name, folder / name)


def runs(work: Path) -> list[dict]:
    """Every training run recorded in the card: earlier ones (history) and the latest per part."""
    card = work / "card.json"
    if not card.is_file():
        return []
    training = json.loads(card.read_text()).get("training", {})
    latest = [{"part": part, **run} for part, run in training.items() if part in ("face", "head")]
    return training.get("history", []) + latest


def _matches(run_config: dict, config: dict) -> bool:
    """Whether a recorded run used these settings (a setting older cards lack has its default)."""
    from engine.learning.training import TrainConfig

    defaults = asdict(TrainConfig())
    return all(run_config.get(name, defaults[name]) == value for name, value in config.items())


def stage_done(work: Path, part: str, steps: int, /, **config) -> bool:
    """Whether a run of `part` with these settings finished `steps` steps."""
    return any(r["part"] == part and r["steps_done"] >= steps and _matches(r["config"], config) for r in runs(work))


def start_stage(work: Path, part: str, /, **config) -> None:
    """A new stage of a part trained before must not resume the finished run's state file; an
    interrupted run of this very stage (the card's latest run of the part) does resume."""
    state, card = work / "state.pt", work / "card.json"
    if not (state.is_file() and card.is_file()):
        return
    latest = json.loads(card.read_text()).get("training", {}).get(part)
    if latest is None or not _matches(latest["config"], config):
        state.unlink()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--utterances", type=int, default=3000)
    p.add_argument("--work", type=Path, default=ROOT / "out" / "models" / "speech")
    p.add_argument("--face-steps", type=int, default=4000)
    p.add_argument("--head-steps", type=int, default=1500)
    p.add_argument("--finetune-steps", type=int, default=1500)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=SEED, help="another seed trains another model of the same recipe")
    args = p.parse_args(argv)

    run("-m", "tools.corpus.build", "--out", str(args.corpus), "--utterances", str(args.utterances))
    common = ["--data", str(args.corpus), "--out", str(args.work), "--threads", str(args.threads),
              "--log-every", "100", "--save-every", "250", "--seed", str(args.seed), "--ema", str(EMA)]
    run_settings = {"seed": args.seed, "ema": EMA}
    if not stage_done(args.work, "face", args.face_steps, train_encoder=True, lr=0.001, phone_weight=PHONE_WEIGHT,
                      bilabial_phone_weight=BILABIAL_PHONE_WEIGHT, **run_settings):
        run("-m", "engine", "train", "--part", "face", "--steps", str(args.face_steps), "--closure-weight", "4",
            "--phone-weight", str(PHONE_WEIGHT), "--bilabial-phone-weight", str(BILABIAL_PHONE_WEIGHT), *common)
    if not stage_done(args.work, "head", args.head_steps, lr=0.001, **run_settings):
        run("-m", "engine", "train", "--part", "head", "--steps", str(args.head_steps), "--window", "90",
            "--batch", "32", *common)
    # Passes on the face U-Net alone, at a lower rate: the encoder stays as the head learned it.
    if not stage_done(args.work, "face", args.finetune_steps, train_encoder=False, window=30, **run_settings):
        run("-m", "engine", "train", "--part", "face", "--steps", str(args.finetune_steps), "--lr", "0.0003",
            "--freeze-encoder", "--closure-weight", "4", *common)
    # Then the closure fine-tune: long windows and the lip-aperture loss (its recipe says why).
    closure = json.loads(CLOSURE_RECIPE.read_text())["train"]
    if not stage_done(args.work, "face", closure["stop_at"], **closure, **run_settings):
        start_stage(args.work, "face", **closure, **run_settings)
        run("-m", "engine", "train", "--config", str(CLOSURE_RECIPE), *common)
    card_path = args.work / "card.json"
    card = json.loads(card_path.read_text())
    card.update({"name": "3DiFACE speech (synthetic voices, ARKit)", "default_style": DEFAULT_STYLE,
                 "sampler": SAMPLER,
                 "data": {"corpus": "tools/corpus (synthetic voices with exact phone timings)",
                          "training_voices": card["styles"],
                          "hours": json.loads((args.corpus / "manifest.json").read_text())["hours"]}})
    card_path.write_text(json.dumps(card, indent=2))
    run("-m", "tools.quality", "--model", str(args.work), "--corpus", str(args.corpus), "--write-card")
    install(args.work, ASSET)
    print(f"speech model written to {args.work} and {ASSET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
