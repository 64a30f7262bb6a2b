"""Personalisation measured (issue 8): a synthetic speaker outside the training styles, 30 / 60 / 100 s
of reference, lip-sync DTW and style distance on their held-out speech before and after.

    .venv/bin/python -m tools.personalise_report [--base assets/models/default] [--budgets 30,60,100]
                                                 [--no-sweep] [--json out/personalise/report.json]

1. The speaker (tools/personalise_speaker.py): ~165 s of held-out sentences; the last utterances
   (at least 55 s, whole) are the test part, the first 100 s of the rest the reference pool.
   A reference of B seconds is the first B s of the pool; its last 20 % is held out for early
   stopping (engine.reference_data.split_held_out).
2. Sweep (at --sweep-budget seconds): parameter group x learning rate, nearest-style start; then
   the start (nearest vs mean) for the best of them. "Best" = lowest held-out loss on the
   reference, the one criterion a user has; the test metrics are printed beside it.
3. Table: before (the base model's default style, and the existing style nearest to the
   speaker), after (the authors' style_out group and the swept choice) for every budget, with
   the seconds fine-tuning took on this machine (one thread).
Lip aperture in mm on the demo head (tools.quality.DemoHeadAperture); style distance as defined
in engine.personalise.style_distance. Two takes per test clip (seeds 0 and 1000), 20 sampler
steps, guidance 0.5.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TEST_SECONDS, POOL_SECONDS, VAL_FRACTION = 55.0, 100.0, 0.2
SWEEP_LRS = (3e-4, 1e-3, 3e-3)
TAKE_SEEDS = (0, 1000)


def speaker_parts(folder: Path) -> tuple[list, list]:
    """(reference pool, test clips) of the synthetic speaker, built when missing."""
    from engine.datasets import read_utterance
    from engine.personalise import seconds_of
    from engine.reference_data import split_by_seconds
    from engine.training import Clip

    from .personalise_speaker import build_speaker

    files = build_speaker(folder, TEST_SECONDS + POOL_SECONDS + 10.0)
    clips = [Clip(u.samples, u.face, u.head, 0) for u in map(read_utterance, files)]
    n_test = 0
    while seconds_of(clips[len(clips) - n_test:]) < TEST_SECONDS:
        n_test += 1
    pool = split_by_seconds(clips[:-n_test], [POOL_SECONDS])[0]
    return pool, clips[-n_test:]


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


def fine_tune(base, pool, seconds: float, test, aperture, **config) -> dict:
    from engine.personalise import PersonaliseConfig, personalise
    from engine.reference_data import split_by_seconds, split_held_out

    train, val = split_held_out(split_by_seconds(pool, [seconds])[0], VAL_FRACTION)
    result = personalise(base, train, val, PersonaliseConfig(**config))
    report = result.report
    row = {"reference_s": seconds, "params": report["config"]["params"], "lr": report["config"]["lr"],
           "init": report["init"]["kind"], "nearest_style": report["init"].get("style"),
           "steps_done": report["steps_done"], "best_step": report["best_step"],
           "stopped_by": report["stopped_by"], "val_loss": report["val_loss"], "seconds": report["seconds"],
           "test": measure(result.model, test, None, aperture)}
    print(json.dumps(row), file=sys.stderr, flush=True)
    return row


def sweep(base, pool, test, aperture, seconds: float, steps: int) -> tuple[list[dict], dict]:
    from engine.personalise import PARAM_GROUPS

    rows = [fine_tune(base, pool, seconds, test, aperture, params=group, lr=lr, steps=steps)
            for group in PARAM_GROUPS for lr in SWEEP_LRS]
    best = min(rows, key=lambda r: r["val_loss"]["best"])
    rows.append(fine_tune(base, pool, seconds, test, aperture, params=best["params"], lr=best["lr"], steps=steps,
                          init="mean"))
    best = min(rows, key=lambda r: r["val_loss"]["best"])
    return rows, {"params": best["params"], "lr": best["lr"], "init": best["init"]}


def budget_table(base, pool, test, aperture, budgets, choice: dict, steps: int) -> list[dict]:
    rows = []
    for seconds in budgets:
        authors = fine_tune(base, pool, seconds, test, aperture, params="style_out", lr=choice["lr"], steps=steps)
        chosen = (authors if choice["params"] == "style_out" and choice["init"] == "nearest"
                  else fine_tune(base, pool, seconds, test, aperture, steps=steps, **choice))
        rows.append({"reference_s": seconds, "before_nearest": measure(base, test, authors["nearest_style"], aperture),
                     "nearest_style": authors["nearest_style"], "after_style_out": authors, "after_chosen": chosen})
    return rows


def print_report(report: dict) -> None:
    def line(label, m, seconds=""):
        print(f"| {label:<40} | {m['lip_dtw_mm']:>11.3f} | {m['style_distance']:>10.4f} | "
              f"{m['aperture_mean_mm']:>5.2f} / {m['aperture_std_mm']:<5.2f} | {seconds:>6} |")

    gt = report["before_default"]
    print(f"\nbase {report['base']}; test {report['test_s']:.0f} s of the held-out speaker; "
          f"GT aperture mean / std {gt['gt_aperture_mean_mm']:.2f} / {gt['gt_aperture_std_mm']:.2f} mm")
    if report.get("sweep"):
        print(f"\nsweep at {report['sweep_budget']:.0f} s (chosen by held-out loss: {report['choice']})")
        print("| params    | lr     | init    | steps (best) | val loss  | lip DTW mm | style dist | s    |")
        for r in report["sweep"]:
            print(f"| {r['params']:<9} | {r['lr']:<6g} | {r['init']:<7} | {r['steps_done']:>4} ({r['best_step']:>4}) "
                  f"| {r['val_loss']['best']:.4f}    | {r['test']['lip_dtw_mm']:>10.3f} | {r['test']['style_distance']:>10.4f} "
                  f"| {r['seconds']:>4.0f} |")
    print("\n| reference / model                        | lip DTW mm  | style dist | aperture mm   | tune s |")
    line("before: base, default style", gt)
    for row in report["budgets"]:
        s = row["reference_s"]
        line(f"{s:.0f} s before: nearest ({row['nearest_style']})"[:40], row["before_nearest"])
        a, c = row["after_style_out"], row["after_chosen"]
        line(f"{s:.0f} s after: style_out (authors)", a["test"], f"{a['seconds']:.0f}")
        if c is not a:
            line(f"{s:.0f} s after: {c['params']} lr {c['lr']:g} {c['init']}", c["test"], f"{c['seconds']:.0f}")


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
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--init", default="nearest")
    p.add_argument("--steps", type=int, default=600, help="most fine-tuning steps (early stopping may end sooner)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "personalise" / "report.json")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    started = time.perf_counter()
    base = load_model(args.base)
    pool, test = speaker_parts(args.speaker)
    aperture = DemoHeadAperture(base.layout.face)
    report = {"base": str(args.base), "test_s": sum(c.n_frames for c in test) / 30.0,
              "before_default": measure(base, test, None, aperture)}
    if args.no_sweep:
        choice = {"params": args.params, "lr": args.lr, "init": args.init}
    else:
        report["sweep"], choice = sweep(base, pool, test, aperture, args.sweep_budget, args.steps)
        report["sweep_budget"] = args.sweep_budget
    report["choice"] = choice
    budgets = [float(b) for b in args.budgets.split(",")]
    report["budgets"] = budget_table(base, pool, test, aperture, budgets, choice, args.steps)
    report["total_seconds"] = round(time.perf_counter() - started, 1)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))
    print_report(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
