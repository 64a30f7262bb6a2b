"""Personalisation measured (issue 8): a synthetic speaker outside the training styles, 30 / 60 / 100 s
of reference, lip-sync DTW and style distance on their held-out speech before and after.

    .venv/bin/python -m tools.personalise_report [--base assets/models/default] [--budgets 30,60,100]
                                                 [--no-sweep] [--json out/personalise/report.json]

1. The speaker (tools/personalise_speaker.py): ~190 s of held-out sentences in speaking order:
   the reference pool (the first 100 s), a selection part (the next >= 30 s, whole utterances)
   and the test part (the last >= 55 s, whole utterances). A reference of B seconds is the
   first B s of the pool; its last 20 % is held out for early stopping
   (engine.reference_data.split_held_out).
2. Sweep (at --sweep-budget seconds): parameter group x learning rate from the nearest style,
   then the mean start for the best of them. Chosen on the selection part: the lowest style
   distance among the runs whose lip DTW is no worse than the authors' group (style_out) at its
   best learning rate. The test part plays no role in the choice.
3. Table on the test part: before (the base model's default style, and the existing style
   nearest to the speaker), after (the authors' style_out group and the chosen one) for every
   budget, with the seconds fine-tuning took on this machine (one thread). "Floor" compares the
   speaker's own reference pool with the test part: what a perfect model of the speaker scores.
Lip aperture in mm on the demo head (tools.quality.DemoHeadAperture); style distance as defined
in engine.personalise.style_distance. Two takes per test clip (seeds 0 and 1000) with the
sampler's defaults (engine.sampling.SampleSettings).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TEST_SECONDS, SELECTION_SECONDS, POOL_SECONDS, VAL_FRACTION = 55.0, 30.0, 100.0, 0.2
SWEEP_LRS = (3e-4, 1e-3, 3e-3)
TAKE_SEEDS = (0, 1000)


def _last_seconds(clips: list, seconds: float) -> int:
    """How many clips from the end hold at least `seconds`."""
    from engine.personalise import seconds_of

    n = 0
    while seconds_of(clips[len(clips) - n:]) < seconds:
        n += 1
    return n


def speaker_parts(folder: Path) -> tuple[list, list, list]:
    """(reference pool, selection clips, test clips) of the synthetic speaker, built when missing."""
    from engine.datasets import read_utterance
    from engine.reference_data import split_by_seconds
    from engine.training import Clip

    from .personalise_speaker import build_speaker

    files = build_speaker(folder, TEST_SECONDS + SELECTION_SECONDS + POOL_SECONDS + 10.0)
    clips = [Clip(u.samples, u.face, u.head, 0) for u in map(read_utterance, files)]
    test = clips[len(clips) - _last_seconds(clips, TEST_SECONDS):]
    rest = clips[:len(clips) - len(test)]
    selection = rest[len(rest) - _last_seconds(rest, SELECTION_SECONDS):]
    pool = split_by_seconds(rest[:len(rest) - len(selection)], [POOL_SECONDS])[0]
    return pool, selection, test


def measure(model, test, style, aperture) -> dict:
    """Metrics averaged over the take seeds."""
    from engine.personalise import measure as measure_once

    runs = [measure_once(model, test, style, aperture, seed=seed) for seed in TAKE_SEEDS]
    keys = ("style_distance", "mean_diff", "std_diff", "lip_dtw_mm")
    out = {k: round(float(np.mean([r[k] for r in runs])), 4) for k in keys}
    out["aperture_mean_mm"] = round(float(np.mean([r["aperture_mm"]["mean"] for r in runs])), 3)
    out["aperture_std_mm"] = round(float(np.mean([r["aperture_mm"]["std"] for r in runs])), 3)
    out["gt_aperture_mean_mm"] = round(runs[0]["aperture_mm"]["gt_mean"], 3)
    out["gt_aperture_std_mm"] = round(runs[0]["aperture_mm"]["gt_std"], 3)
    return out


def fine_tune(base, pool, seconds: float, evaluation: list, aperture, **config) -> dict:
    """Personalise on the first `seconds` of the pool; the run with its metrics on `evaluation`."""
    from engine.personalise import PersonaliseConfig, personalise
    from engine.reference_data import split_by_seconds, split_held_out

    train, val = split_held_out(split_by_seconds(pool, [seconds])[0], VAL_FRACTION)
    result = personalise(base, train, val, PersonaliseConfig(**config))
    report = result.report
    row = {"reference_s": seconds, "params": report["config"]["params"], "lr": report["config"]["lr"],
           "init": report["init"]["kind"], "nearest_style": report["init"].get("style"),
           "steps_done": report["steps_done"], "best_step": report["best_step"],
           "stopped_by": report["stopped_by"], "val_loss": report["val_loss"], "seconds": report["seconds"],
           "metrics": measure(result.model, evaluation, None, aperture)}
    print(json.dumps(row), file=sys.stderr, flush=True)
    return row


def sweep(base, pool, selection, aperture, seconds: float, steps: int) -> tuple[list[dict], dict]:
    from engine.personalise import PARAM_GROUPS

    rows = [fine_tune(base, pool, seconds, selection, aperture, params=group, lr=lr, steps=steps)
            for group in PARAM_GROUPS for lr in SWEEP_LRS]

    def choose(candidates):
        authors = min((r for r in rows if r["params"] == "style_out"), key=lambda r: r["metrics"]["style_distance"])
        fair = [r for r in candidates if r["metrics"]["lip_dtw_mm"] <= authors["metrics"]["lip_dtw_mm"]]
        return min(fair, key=lambda r: r["metrics"]["style_distance"])

    best = choose(rows)
    rows.append(fine_tune(base, pool, seconds, selection, aperture, params=best["params"], lr=best["lr"],
                          steps=steps, init="mean"))
    best = choose(rows)
    return rows, {"params": best["params"], "lr": best["lr"], "init": best["init"]}


def budget_table(base, pool, test, aperture, budgets, choice: dict, authors_lr: float, steps: int) -> list[dict]:
    rows = []
    for seconds in budgets:
        authors = fine_tune(base, pool, seconds, test, aperture, params="style_out", lr=authors_lr, steps=steps)
        chosen = fine_tune(base, pool, seconds, test, aperture, steps=steps, **choice)
        rows.append({"reference_s": seconds, "before_nearest": measure(base, test, authors["nearest_style"], aperture),
                     "nearest_style": authors["nearest_style"], "after_style_out": authors, "after_chosen": chosen})
    return rows


def floor(pool, test) -> dict:
    """The speaker's own reference pool against the test part (style only; no lip sync across texts)."""
    from engine.personalise import style_distance

    return style_distance([c.face for c in pool], [c.face for c in test])


def print_report(report: dict) -> None:
    def line(label, m, seconds=""):
        print(f"| {label:<40} | {m['lip_dtw_mm']:>11.3f} | {m['style_distance']:>10.4f} | "
              f"{m['aperture_mean_mm']:>5.2f} / {m['aperture_std_mm']:<5.2f} | {seconds:>6} |")

    gt = report["before_default"]
    print(f"\nbase {report['base']}; test {report['test_s']:.0f} s of the held-out speaker; "
          f"GT aperture mean / std {gt['gt_aperture_mean_mm']:.2f} / {gt['gt_aperture_std_mm']:.2f} mm")
    if report.get("sweep"):
        print(f"\nsweep at {report['sweep_budget']:.0f} s, metrics on the selection part (chosen: {report['choice']})")
        print("| params    | lr     | init    | steps (best) | val loss  | lip DTW mm | style dist | s    |")
        for r in report["sweep"]:
            print(f"| {r['params']:<9} | {r['lr']:<6g} | {r['init']:<7} | {r['steps_done']:>4} ({r['best_step']:>4}) "
                  f"| {r['val_loss']['best']:.4f}    | {r['metrics']['lip_dtw_mm']:>10.3f} | {r['metrics']['style_distance']:>10.4f} "
                  f"| {r['seconds']:>4.0f} |")
    print("\n| reference / model                        | lip DTW mm  | style dist | aperture mm   | tune s |")
    label = "floor: the speaker's own reference"
    print(f"| {label:<40} | {'':>11} | {report['floor']['style_distance']:>10.4f} | {'':13} | {'':>6} |")
    line("before: base, default style", gt)
    for row in report["budgets"]:
        s = row["reference_s"]
        line(f"{s:.0f} s before: nearest ({row['nearest_style']})"[:40], row["before_nearest"])
        a, c = row["after_style_out"], row["after_chosen"]
        line(f"{s:.0f} s after: style_out lr {a['lr']:g} (authors)", a["metrics"], f"{a['seconds']:.0f}")
        line(f"{s:.0f} s after: {c['params']} lr {c['lr']:g} {c['init']}", c["metrics"], f"{c['seconds']:.0f}")


def main(argv=None) -> int:
    import torch

    from engine.checkpoint import load_model

    from .quality import DemoHeadAperture

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--speaker", type=Path, default=ROOT / "out" / "personalise" / "speaker")
    p.add_argument("--budgets", default="30,60,100")
    p.add_argument("--sweep-budget", type=float, default=60.0)
    p.add_argument("--no-sweep", action="store_true", help="skip the sweep; use --params/--lr/--init")
    p.add_argument("--params", default="decoder")
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--init", default="mean")
    p.add_argument("--steps", type=int, default=600, help="most fine-tuning steps (early stopping may end sooner)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "personalise" / "report.json")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    started = time.perf_counter()
    base = load_model(args.base)
    pool, selection, test = speaker_parts(args.speaker)
    aperture = DemoHeadAperture(base.layout.face)
    report = {"base": str(args.base), "test_s": sum(c.n_frames for c in test) / 30.0,
              "before_default": measure(base, test, None, aperture), "floor": floor(pool, test)}
    if args.no_sweep:
        choice, authors_lr = {"params": args.params, "lr": args.lr, "init": args.init}, args.lr
    else:
        report["sweep"], choice = sweep(base, pool, selection, aperture, args.sweep_budget, args.steps)
        report["sweep_budget"] = args.sweep_budget
        authors_lr = min((r for r in report["sweep"] if r["params"] == "style_out"),
                         key=lambda r: r["metrics"]["style_distance"])["lr"]
    report["choice"] = choice
    budgets = [float(b) for b in args.budgets.split(",")]
    report["budgets"] = budget_table(base, pool, test, aperture, budgets, choice, authors_lr, args.steps)
    report["total_seconds"] = round(time.perf_counter() - started, 1)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))
    print_report(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
