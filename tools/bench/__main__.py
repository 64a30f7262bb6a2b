"""`make bench`: speed, memory and lip-sync of our sampler beside the paper's, in one run.

    .venv/bin/python -m tools.bench [--model assets/models/default] [--quick]

Prints a table and writes the same figures to out/bench.json (the table to out/bench.txt).
Everything is measured side by side in this run on this machine (it is noisy: compare ratios,
not absolute numbers across runs). Both samplers run at the model card's settings, so the
bench works with whichever model is installed.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np
import torch

from . import blender_io, engine_speed, lip_sync, regeneration
from .settings import card_sampler, default_settings

ROOT = Path(__file__).resolve().parents[2]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--quality-clips", type=int, default=90, help="held-out clips for the lip-sync comparison")
    p.add_argument("--quick", action="store_true", help="short lengths only (a smoke run)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "bench.json")
    args = p.parse_args(argv)
    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split

    model = load_model(args.model)
    model.receptive_fields()
    clips = load_split(args.corpus, "test", max(60, args.quality_clips))
    lengths = (5, 10) if args.quick else (5, 10, 30, 60)
    scaling = engine_speed.thread_scaling(model, clips, (10, 20) if args.quick else (10, 60))
    # The faster setting on this machine over both lengths, used below.
    threads = min((1, 2), key=lambda n: sum(times[n] for times in scaling.values()))
    torch.set_num_threads(threads)
    r: dict = {"threads": threads, "params": model.parameter_counts(), "thread_scaling": scaling}
    r["full_generation"] = engine_speed.full_generation(model, clips, lengths)
    r["sampler"] = card_sampler(model.card)
    r["lip_sync"] = lip_sync.side_by_side(model, clips[: 3 if args.quick else args.quality_clips])
    r["regenerate_2s"] = regenerate_2s(model, clips, 20 if args.quick else 60)
    flops = engine_speed.flops_per_second_of_motion(model, default_settings(model))
    peak = engine_speed.cpu_peak_flops(threads)
    ten = next(row["ours_s"] for row in r["full_generation"] if row["seconds_audio"] == 10)
    r["flops"] = {"per_generated_second": flops, "cpu_peak_flops_per_s": peak,
                  "achieved_flops_per_s": flops * 10 / ten, "fraction_of_peak": flops * 10 / ten / peak}
    r["memory_10min"] = engine_speed.peak_memory_long_audio(model, args.model, 2.0 if args.quick else 10.0)
    r["blender"] = blender_io.measure(args.model)
    table = io.StringIO()
    with contextlib.redirect_stdout(table):
        print_table(r)
    print(table.getvalue(), end="")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(r, indent=2, default=float))
    args.json.with_suffix(".txt").write_text(table.getvalue())
    return 0


def regenerate_2s(model, clips, long_seconds: float) -> dict:
    """2 s regenerated inside a 10 s and a long clip, and the error of the capped head context."""
    takes = {}
    for seconds in (10, long_seconds, 30):
        audio = engine_speed.speech_of_length(clips, seconds)
        takes[seconds] = (audio, engine_speed.generate(model, audio, default_settings(model, seed=5))[0])
    out = regeneration.regenerate_side_by_side(model, takes[10], takes[long_seconds])
    out["long_clip_seconds"] = long_seconds
    if model.head is not None:
        audio, source = takes[30]
        ranges = [(250, 310), (421, 481), (607, 667)]
        out["head_context"] = regeneration.head_context_error(model, audio, source, ranges)
        # The curve the cap was chosen from: the largest change for other contexts.
        out["head_context_sweep_max_rad"] = {
            context: regeneration.head_context_error(model, audio, source, ranges, context=context)["head_max_rad"]
            for context in (30, 60, 120)}
    return out


def print_table(r: dict) -> None:
    scaling = "; ".join(f"{seconds} s: " + ", ".join(f"{n} thr {t:.3f} s" for n, t in times.items())
                        for seconds, times in r["thread_scaling"].items())
    print(f"threads: {r['threads']} (face+head, medians of turns: {scaling})")
    print(f"parameters: {r['params']}")
    print(f"{'audio':>6} {'paper (DDPM-1000) s':>20} {'ours s':>8} {'speed-up':>9}")
    for row in r["full_generation"]:
        paper = f"{row['paper_s']:.2f}" if "paper_s" in row else "-"
        ratio = f"{row['speedup']:.0f}x" if "speedup" in row else "-"
        print(f"{row['seconds_audio']:>5}s {paper:>20} {row['ours_s']:>8.3f} {ratio:>9}")
    q = r["lip_sync"]
    print(f"sampler (model card): {r['sampler']}; lip-sync on {q['clips']} held-out clips, same seeds, head held: "
          f"paper {q['paper_s']:.0f} s, ours {q['ours_s']:.1f} s ({q['speedup']:.0f}x)")
    print(f"{'':<26}{'closure':>9}{'open':>9}{'DTW mm':>9}")
    for name in ("paper", "ours"):
        print(f"{name:<26}" + "".join(f"{q[name][m]:>9.3f}" for m in lip_sync.METRICS))
    print(f"{'ours / paper':<26}" + "".join(f"{q['ratio'][m]:>9.3f}" for m in lip_sync.METRICS))
    print(f"{'paired s.e. (ours-paper)':<26}" + "".join(f"{q['paired_se'][m]:>9.3f}" for m in lip_sync.METRICS))
    print(f"{'within 5 %':<26}" + "".join(f"{'yes' if q['within_5_percent'][m] else 'NO':>9}" for m in lip_sync.METRICS))
    g = r["regenerate_2s"]
    print(f"regenerate 2 s: in 10 s clip {g['short_clip_s']:.3f} s, in {g['long_clip_seconds']} s clip "
          f"{g['long_clip_s']:.3f} s, ratio {g['ratio']:.2f} (medians of {g['repeats']}, timed in turn)")
    h = g.get("head_context")
    if h:
        print(f"head context {h['context_frames']} of {h['receptive_field_frames']} frames: largest change inside the "
              f"range {h['head_max_rad']:.1e} rad ({np.degrees(h['head_max_rad']):.3f} deg; median {h['head_median_rad']:.1e}), "
              f"face {h['face_max']:.1e}, over {h['cases']} ranges x seeds")
        print("  other contexts, largest change: " + ", ".join(
            f"{context} frames {err:.1e} rad" for context, err in g["head_context_sweep_max_rad"].items()))
    f = r["flops"]
    print(f"FLOPs per generated second {f['per_generated_second'] / 1e9:.2f} G; achieved {f['achieved_flops_per_s'] / 1e9:.1f} "
          f"GFLOP/s of a measured {f['cpu_peak_flops_per_s'] / 1e9:.1f} GFLOP/s peak ({100 * f['fraction_of_peak']:.1f} %)")
    m = r["memory_10min"]
    print(f"long audio: {m['frames']} frames in {m['seconds']:.1f} s, peak RSS {m['rss_peak_mb']:.0f} MB "
          f"(model loaded: {m['rss_before_mb']:.0f} MB)")
    for k, v in r["blender"].items():
        print(f"blender {k}: {v:.3f} s" if isinstance(v, float) else f"blender {k}: {v}")


if __name__ == "__main__":
    sys.exit(main())
