"""Style from Reference against Learn Style on the same held-out speaker (issue 25, item 4).

    .venv/bin/python -m tools.reference_style_report [--reference-seconds 3,10,20] [--learn-seconds 10,30]
                                                     [--steps 600] [--ablation-seconds 10]
                                                     [--json out/reference_style/report.json]

The speaker is tools/personalise_report.py's: a synthetic voice and style outside every training
speaker (tools/personalise_speaker.py: opens 1.7x, articulates 1.3x, smiles 0.35), cut into a
reference pool (the first 100 s), a selection part and a test part (the last >= 55 s, whole
utterances). Every condition is scored on the same test part, two takes per clip (seeds 0 and
1000, the sampler's defaults):
- default: the base model, its default style;
- reference N s: the base model with a Style from Reference taken from the first N s of the pool
  (engine/generation/reference_style.py), no training;
- Learn Style N s: the base model fine-tuned on the first N s of the pool with Learn Style's
  measured default (engine.learning.personalise.PersonaliseConfig: the whole face network,
  early stopping on the last 20 %), at most --steps steps on one CPU thread;
- Learn Style + reference N s: that fine-tuned model with a Style from Reference of the same N s;
- reference without its lip rules (--ablation-seconds): the same map with the rules that keep
  closures shut taken away (ABLATIONS), to show what each one does.
Figures: style distance (engine.research.style_measures.style_distance); velocity-spread
difference (mean over channels of |std of frame-to-frame change, generated - speaker|: the
speech-band motion, which the reference style does not set directly); head-spread difference
(degrees, mean over the 3 axes); lip DTW (mm, demo head aperture); bilabial closure and
open-vowel shares (engine.research.metrics, pooled over phones) and their change from default.
Intervals: 95 % percentile bootstrap over test clips (both takes of a clip resampled together;
changes paired on the same clips).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .personalise_report import TAKE_SEEDS, VAL_FRACTION, floor, speaker_parts, speaker_utterances

ROOT = Path(__file__).resolve().parents[1]
N_RESAMPLES = 1000


def first_seconds(pool: list, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """(face, head) of the pool's first `seconds`, its clips played back to back."""
    face = np.concatenate([c.face for c in pool])
    head = np.concatenate([c.head for c in pool])
    n = int(round(seconds * 30.0))
    if n > face.shape[0]:
        raise SystemExit(f"the pool holds {face.shape[0] / 30.0:.0f} s, not {seconds:g} s")
    return face[:n], head[:n]


def takes_per_clip(model, test, style=None, reference=None) -> list[list]:
    """takes[i] = the Motions of test clip i, one per seed of TAKE_SEEDS."""
    from engine.research.style_measures import generate_takes

    runs = [generate_takes(model, test, style, seed=seed, reference=reference) for seed in TAKE_SEEDS]
    return [[run[i] for run in runs] for i in range(len(test))]


def clip_units(takes: list[list], test: list, aperture) -> list[dict]:
    """What each test clip contributes to the figures (so the bootstrap resamples clips)."""
    from engine.research.metrics import bilabial_closures, lip_sync_dtw, vowel_openings

    units = []
    for motions, u in zip(takes, test):
        gt_ap = aperture(u.face)
        closed = [hit for m in motions for _l, hit in bilabial_closures(aperture(m.face), u.phones)]
        opened = [hit for m in motions for _l, hit in vowel_openings(aperture(m.face), u.phones)]
        # The takes on the speaker's channels: the model's first ones (a take appends the gaze's,
        # and the default's emotion shapes, which the speaker's targets lack).
        units.append({"faces": [m.face[:, :u.face.shape[1]] for m in motions], "heads": [m.head for m in motions],
                      "gt_face": u.face, "gt_head": u.head,
                      "dtw": float(np.mean([lip_sync_dtw(gt_ap, aperture(m.face)) for m in motions])),
                      "closed": (sum(closed), len(closed)), "opened": (sum(opened), len(opened))})
    return units


def _spread_of_change(faces: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([np.diff(np.asarray(f, np.float64), axis=0) for f in faces]).std(axis=0)


def style_figures(units: list[dict]) -> dict:
    """Style distance, velocity-spread and head-spread differences of a set of clips."""
    from engine.research.style_measures import style_distance

    pred = [f for u in units for f in u["faces"]]
    gt = [u["gt_face"] for u in units]
    heads = np.concatenate([h for u in units for h in u["heads"]]).std(axis=0)
    gt_heads = np.concatenate([u["gt_head"] for u in units]).std(axis=0)
    return {"style_distance": style_distance(pred, gt)["style_distance"],
            "velocity_spread_diff": float(np.abs(_spread_of_change(pred) - _spread_of_change(gt)).mean()),
            "head_spread_diff_deg": float(np.degrees(np.abs(heads - gt_heads)).mean())}


def _interval(values: np.ndarray) -> list[float]:
    return [float(np.percentile(values, 2.5)), float(np.percentile(values, 97.5))]


def summarise(units: list[dict], default_units: list[dict] | None, seed: int = 0) -> dict:
    """The condition's figures with bootstrap intervals over clips (and changes from default)."""
    from engine.research.metrics import bootstrap_paired_change, bootstrap_ratio

    out = style_figures(units)
    draws = np.random.default_rng(seed).integers(0, len(units), size=(N_RESAMPLES, len(units)))
    resampled = [style_figures([units[i] for i in draw]) for draw in draws]
    for key in list(out):
        out[key + "_ci"] = _interval(np.array([r[key] for r in resampled]))
    dtw = np.array([u["dtw"] for u in units])
    out["lip_dtw_mm"], out["lip_dtw_mm_ci"] = float(dtw.mean()), _interval(dtw[draws].mean(axis=1))
    for name in ("closed", "opened"):
        num, den = (np.array([u[name][j] for u in units]) for j in (0, 1))
        share, low, high = bootstrap_ratio(num, den, N_RESAMPLES, seed=seed)
        out[f"{name}_share"], out[f"{name}_share_ci"] = share, [low, high]
        if default_units is not None:
            base_num, base_den = (np.array([u[name][j] for u in default_units]) for j in (0, 1))
            change, low, high = bootstrap_paired_change(base_num, base_den, num, den, N_RESAMPLES, seed=seed)
            out[f"{name}_change"], out[f"{name}_change_ci"] = change, [low, high]
    return out


def learn_style(base, pool, seconds: float, steps: int):
    """Learn Style's measured default on the pool's first `seconds`; (model, run report)."""
    from engine.learning.personalise import PersonaliseConfig, personalise
    from engine.learning.reference_data import split_by_seconds, split_held_out

    train, val = split_held_out(split_by_seconds(pool, [seconds])[0], VAL_FRACTION)
    result = personalise(base, train, val, PersonaliseConfig(steps=steps))
    r = result.report
    return result.model, {"steps_done": r["steps_done"], "best_step": r["best_step"], "tune_s": r["seconds"],
                          "params": r["config"]["params"], "lr": r["config"]["lr"], "init": r["init"]["kind"]}


# The lip rules of engine/generation/reference_style.py, taken away one at a time (the module's
# constants are read when a style is taken and when its map is built, so setting them for one
# condition measures the map without that rule): (label, constants).
ABLATIONS = (("no lip rules", {"FOLLOWS": {}, "LIP_OPENING": (), "KEEP_OWN": ()}),
             ("mouthClose follows jawOpen", {"LIP_OPENING": (), "KEEP_OWN": ()}),
             ("+ lip opening scaled about 0", {"KEEP_OWN": ()}))


@contextlib.contextmanager
def without_rules(constants: dict):
    from engine.generation import reference_style as module

    saved = {name: getattr(module, name) for name in constants}
    try:
        for name, value in constants.items():
            setattr(module, name, value)
        yield
    finally:
        for name, value in saved.items():
            setattr(module, name, value)


def ablation_rows(base, pool, test, aperture, seconds: float, default_units, log) -> list[dict]:
    from engine.generation.reference_style import reference_style

    rows = []
    face, head = first_seconds(pool, seconds)
    for label, constants in ABLATIONS:
        with without_rules(constants):
            style = reference_style(face, 30.0, base.layout.face, head=head)
            units = clip_units(takes_per_clip(base, test, reference=style), test, aperture)
        rows.append({"condition": "ablation", "label": label, "seconds": seconds, **summarise(units, default_units)})
        log(rows[-1])
    return rows


def measure_all(base, pool, test, aperture, reference_seconds, learn_seconds, steps, log,
                ablation_seconds: float | None = None) -> dict:
    from engine.generation.reference_style import reference_style

    rows = []
    default_units = clip_units(takes_per_clip(base, test), test, aperture)
    rows.append({"condition": "default", "seconds": None, **summarise(default_units, None)})
    log(rows[-1])
    for seconds in reference_seconds:
        face, head = first_seconds(pool, seconds)
        style = reference_style(face, 30.0, base.layout.face, head=head)
        units = clip_units(takes_per_clip(base, test, reference=style), test, aperture)
        rows.append({"condition": "reference", "seconds": seconds, **summarise(units, default_units)})
        log(rows[-1])
    for seconds in learn_seconds:
        model, run = learn_style(base, pool, seconds, steps)
        units = clip_units(takes_per_clip(model, test), test, aperture)
        rows.append({"condition": "learn_style", "seconds": seconds, **run, **summarise(units, default_units)})
        log(rows[-1])
        face, head = first_seconds(pool, seconds)  # both: the learnt model with the same seconds as reference
        style = reference_style(face, 30.0, model.layout.face, head=head)
        units = clip_units(takes_per_clip(model, test, reference=style), test, aperture)
        rows.append({"condition": "both", "seconds": seconds, **run, **summarise(units, default_units)})
        log(rows[-1])
    if ablation_seconds:
        rows += ablation_rows(base, pool, test, aperture, ablation_seconds, default_units, log)
    return {"rows": rows}


def print_report(report: dict) -> None:
    def ci(row, key, digits, signed=False):
        value, (low, high) = row[key], row[key + "_ci"]
        fmt = f"{{:{'+' if signed else ''}.{digits}f}}"
        return f"{fmt.format(value)} [{fmt.format(low)}, {fmt.format(high)}]"

    print(f"\nbase {report['base']}; test {report['test_s']:.0f} s of the held-out speaker ({report['test_clips']} clips, "
          f"{len(TAKE_SEEDS)} takes each); speaker's own closure / open-vowel share "
          f"{report['gt']['closed_share']:.3f} / {report['gt']['opened_share']:.3f}; floor (the speaker's "
          f"reference pool against the test part): style distance {report['floor']['style_distance']:.4f}\n")
    print("| condition | style distance | velocity spread diff | head spread diff deg | lip DTW mm | closure share "
          "| closure change | open-vowel share | open-vowel change | tune s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in report["rows"]:
        label = "default model" if row["condition"] == "default" else {
            "reference": "reference", "learn_style": "Learn Style", "both": "Learn Style + reference",
            "ablation": f"reference, {row.get('label')},"}[row["condition"]] + f" {row['seconds']:g} s"
        changes = ([ci(row, "closed_change", 3, True), ci(row, "opened_change", 3, True)]
                   if "closed_change" in row else ["", ""])
        tune = f"{row['tune_s']:.0f} ({row['steps_done']} steps)" if "tune_s" in row else ""
        print(f"| {label} | {ci(row, 'style_distance', 4)} | {ci(row, 'velocity_spread_diff', 4)} | "
              f"{ci(row, 'head_spread_diff_deg', 2)} | {ci(row, 'lip_dtw_mm', 2)} | {ci(row, 'closed_share', 3)} | "
              f"{changes[0]} | {ci(row, 'opened_share', 3)} | {changes[1]} | {tune} |")


def on_model_layout(pool: list, model) -> list:
    """The speaker's clips on the model's face channels: its speech channels where they are, the
    channels a model grown for emotion adds at 0 (still, so a Style from Reference leaves them to
    the model, and Learn Style learns them as the speaker's rest)."""
    from .emotion_quality import corpus_face_on

    return [replace(c, face=corpus_face_on(c.face, model.layout.face)) for c in pool]


def main(argv=None) -> int:
    import torch

    from engine.models.checkpoint import load_model
    from engine.research.metrics import bilabial_closures, vowel_openings

    from .quality import DemoHeadAperture

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--speaker", type=Path, default=ROOT / "out" / "personalise" / "speaker")
    p.add_argument("--reference-seconds", default="3,10,20")
    p.add_argument("--learn-seconds", default="10,30")
    p.add_argument("--steps", type=int, default=600, help="most fine-tuning steps (early stopping may end sooner)")
    p.add_argument("--ablation-seconds", type=float, default=10.0,
                   help="also score the reference of this many seconds without its lip rules, one at a time (0: no)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "reference_style" / "report.json")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    started = time.perf_counter()
    base = load_model(args.base)
    pool, _selection, test_clips = speaker_parts(args.speaker)
    test = speaker_utterances(args.speaker)[-len(test_clips):]
    aperture = DemoHeadAperture(base.layout.face)
    closed = [hit for u in test for _l, hit in bilabial_closures(aperture(u.face), u.phones)]
    opened = [hit for u in test for _l, hit in vowel_openings(aperture(u.face), u.phones)]
    report = {"base": str(args.base), "test_s": sum(u.face.shape[0] for u in test) / 30.0, "test_clips": len(test),
              "gt": {"closed_share": float(np.mean(closed)), "opened_share": float(np.mean(opened))},
              "floor": floor(pool, test_clips)}
    numbers = lambda text: [float(x) for x in text.split(",") if x.strip()]  # noqa: E731
    def log(row: dict) -> None:
        print(json.dumps(row), file=sys.stderr, flush=True)

    report.update(measure_all(base, on_model_layout(pool, base), test, aperture, numbers(args.reference_seconds),
                              numbers(args.learn_seconds), args.steps, log, args.ablation_seconds))
    report["total_seconds"] = round(time.perf_counter() - started, 1)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))
    print_report(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
