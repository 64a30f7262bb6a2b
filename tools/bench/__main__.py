"""`make bench`: speed, memory and lip-sync of our sampler beside the paper's, in one run.

    .venv/bin/python -m tools.bench [--model assets/models/default] [--quick]

Prints a table and writes the same figures to out/bench.json. Everything is measured side by
side in this run on this machine (it is noisy: compare ratios, not absolute numbers across runs).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from . import blender_io, engine_speed

ROOT = Path(__file__).resolve().parents[2]


def lip_sync_side_by_side(model, clips) -> dict:
    from tools.quality import DemoHeadAperture, generate_faces, lip_sync_scores

    aperture = DemoHeadAperture(model.layout.face)
    out = {}
    for name, settings_for in (("paper", lambda i: engine_speed.paper_settings(seed=i)),
                               ("ours", lambda i: engine_speed.default_settings(model, seed=i))):
        faces, _ = generate_faces(model, clips, settings_for)
        out[name] = lip_sync_scores(aperture, clips, faces)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--quality-clips", type=int, default=12)
    p.add_argument("--quick", action="store_true", help="short lengths only (a smoke run)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "bench.json")
    args = p.parse_args(argv)
    from engine.checkpoint import load_model
    from engine.datasets import load_split

    model = load_model(args.model)
    model.receptive_fields()
    clips = load_split(args.corpus, "test", 60)
    lengths = (5, 10) if args.quick else (5, 10, 30, 60)
    scaling = engine_speed.thread_scaling(model, clips)
    threads = min(scaling, key=scaling.get)  # the faster setting on this machine, used below
    torch.set_num_threads(threads)
    r: dict = {"threads": threads, "params": model.parameter_counts(), "thread_scaling_10s": scaling}
    r["full_generation"] = engine_speed.full_generation(model, clips, lengths)
    r["lip_sync"] = lip_sync_side_by_side(model, clips[: 3 if args.quick else args.quality_clips])
    r["regenerate_2s"] = {"in_10s_clip_s": engine_speed.regenerate_range(model, clips, 10),
                          "in_60s_clip_s": engine_speed.regenerate_range(model, clips, 20 if args.quick else 60)}
    r["regenerate_2s"]["ratio"] = r["regenerate_2s"]["in_60s_clip_s"] / r["regenerate_2s"]["in_10s_clip_s"]
    flops = engine_speed.flops_per_second_of_motion(model, engine_speed.default_settings(model))
    peak = engine_speed.cpu_peak_flops(threads)
    ten = next(row["ours_s"] for row in r["full_generation"] if row["seconds_audio"] == 10)
    r["flops"] = {"per_generated_second": flops, "cpu_peak_flops_per_s": peak,
                  "achieved_flops_per_s": flops * 10 / ten, "fraction_of_peak": flops * 10 / ten / peak}
    r["memory_10min"] = engine_speed.peak_memory_long_audio(args.model, 2.0 if args.quick else 10.0)
    r["blender"] = blender_io.measure(args.model)
    print_table(r)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(r, indent=2, default=float))
    return 0


def print_table(r: dict) -> None:
    print(f"threads: {r['threads']} (10 s face+head: {', '.join(f'{k} thr {v:.3f} s' for k, v in r['thread_scaling_10s'].items())})")
    print(f"parameters: {r['params']}")
    print(f"{'audio':>6} {'paper (DDPM-1000) s':>20} {'ours s':>8} {'speed-up':>9}")
    for row in r["full_generation"]:
        paper = f"{row['paper_s']:.2f}" if "paper_s" in row else "-"
        ratio = f"{row['speedup']:.0f}x" if "speedup" in row else "-"
        print(f"{row['seconds_audio']:>5}s {paper:>20} {row['ours_s']:>8.3f} {ratio:>9}")
    print(f"{'lip-sync (held-out)':<22}{'closure':>9}{'open':>7}{'DTW mm':>8}")
    for name, q in r["lip_sync"].items():
        print(f"{name:<22}{q['bilabial_closure_share']:>9.3f}{q['open_vowel_share']:>7.3f}{q['lip_dtw_mm']:>8.3f}")
    g = r["regenerate_2s"]
    print(f"regenerate 2 s: in 10 s clip {g['in_10s_clip_s']:.3f} s, in 60 s clip {g['in_60s_clip_s']:.3f} s, ratio {g['ratio']:.2f}")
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
