"""Engine timings: the paper's sampling procedure beside ours, threads, memory, FLOPs.

Run through tools/bench/__main__.py; each function returns plain figures for the table.
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings

from .settings import card_sampler, default_settings, paper_settings

ROOT = Path(__file__).resolve().parents[2]


def speech_of_length(clips, seconds: float) -> np.ndarray:
    """Held-out utterances joined until `seconds` of audio: real sentence rhythm, not noise."""
    parts, total = [], 0
    need = int(seconds * 16000)
    while total < need:
        for u in clips:
            parts.append(u.samples)
            total += u.samples.size
            if total >= need:
                break
    return np.concatenate(parts)[:need]


def timed(fn, repeats: int) -> float:
    """Median wall seconds of `repeats` calls."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def generate(model, samples: np.ndarray, settings: SampleSettings, constraints=None):
    n = int(round(samples.size / 16000 * 30))
    return run(GenerationJob(model, GenerationRequest(samples, 30.0, n, settings, constraints)))


def full_generation(model, clips, lengths=(5, 10, 30, 60), paper_lengths=None) -> list[dict]:
    rows = []
    for seconds in lengths:
        audio = speech_of_length(clips, seconds)
        ours = timed(lambda: generate(model, audio, default_settings(model)), 5)
        row = {"seconds_audio": seconds, "ours_s": ours}
        if paper_lengths is None or seconds in paper_lengths:
            row["paper_s"] = timed(lambda: generate(model, audio, paper_settings(model)), 1)
            row["speedup"] = row["paper_s"] / ours
        rows.append(row)
    return rows


def thread_scaling(model, clips, lengths=(10, 60), repeats: int = 5) -> dict:
    """{seconds of audio: {threads: median seconds}}, face + head; 1 and 2 threads timed in turn."""
    before = torch.get_num_threads()
    out = {}
    for seconds in lengths:
        audio = speech_of_length(clips, seconds)
        times: dict[int, list[float]] = {1: [], 2: []}
        for _ in range(repeats):
            for threads in times:
                torch.set_num_threads(threads)
                times[threads].append(timed(lambda: generate(model, audio, default_settings(model)), 1))
        out[seconds] = {threads: statistics.median(t) for threads, t in times.items()}
    torch.set_num_threads(before)
    return out


def flops_per_second_of_motion(model, settings: SampleSettings) -> float:
    """FLOPs the sampler spends per generated second (30 frames), counted by torch."""
    from torch.utils.flop_counter import FlopCounterMode

    audio = np.zeros(16000 * 10, np.float32)
    counter = FlopCounterMode(display=False)
    with counter:
        generate(model, audio, settings)
    return counter.get_total_flops() / 10.0


def cpu_peak_flops(threads: int) -> float:
    """Measured fp32 matmul throughput on this CPU: the practical peak the sampler can reach."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    a @ b
    t = timed(lambda: a @ b, 10)
    torch.set_num_threads(before)
    return 2 * 1024 ** 3 / t


def peak_memory_long_audio(model, model_dir: Path, minutes: float = 10.0) -> dict:
    """Peak resident memory of a fresh process generating `minutes` of audio (face + head)."""
    code = f"""
import json, resource, time, numpy as np, torch
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.models.checkpoint import load_model
torch.set_num_threads(1)
m = load_model({str(model_dir)!r})
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
rng = np.random.default_rng(0)
n_s = int({minutes} * 60 * 16000)
audio = (np.sin(np.arange(n_s) * 0.05) * (rng.random(n_s) > 0.5) * 0.2).astype(np.float32)
t = time.perf_counter()
takes = run(GenerationJob(m, GenerationRequest(audio, 30.0, int({minutes} * 60 * 30), SampleSettings(**{card_sampler(model.card)!r}))))
print(json.dumps({{"seconds": time.perf_counter() - t, "rss_before_mb": before / 1024,
                  "rss_peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "frames": takes[0].n_frames}}))
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    return json.loads(out.stdout.strip().splitlines()[-1])

