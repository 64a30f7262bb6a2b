"""Regenerate Range: its cost in a short and a long clip, and what capping the head's context costs.

The head network's receptive field (202 frames for the default model) is wider than the context
it needs: the pipeline shows it only HEAD_CONTEXT_FRAMES known frames on each side of a range.
`head_context_error` measures the price: the largest change inside the range between the capped
window and the full receptive field, both sampled with the same noise frame by frame.
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from engine.core.motion import Constraints, Motion
from engine.generation.pipeline import HEAD_CONTEXT_FRAMES, GenerationJob, GenerationRequest, context_window, run
from engine.generation.sampling import Noise

from .settings import default_settings


class RecordedNoise(Noise):
    """Seeded noise that keeps every draw, to be replayed into another window."""

    def __init__(self, seed: int, takes: int):
        super().__init__(seed, takes)
        self.draws: list[tuple[str, object]] = []

    def __call__(self, part, shape):
        drawn = super().__call__(part, shape)
        self.draws.append((part, drawn))
        return drawn


class ReplayedNoise:
    """The draws of a RecordedNoise, each part's cut to a window starting `offsets[part]` frames
    later: every frame gets the noise it had in the recorded run."""

    def __init__(self, recorded: RecordedNoise, offsets: dict[str, int]):
        self.draws = iter(recorded.draws)
        self.offsets = offsets

    def __call__(self, part, shape):
        recorded_part, drawn = next(self.draws)
        if recorded_part != part:
            raise RuntimeError("the replayed run draws noise in another order than the recorded one")
        start = self.offsets.get(part, 0)
        return drawn[:, start:start + shape[0]]


def range_constraints(source: Motion, start: int, end: int) -> Constraints:
    """Everything of `source` known except frames [start, end): a Regenerate Range request."""
    n = source.n_frames
    c = Constraints(source.face.copy(), np.ones_like(source.face, bool), source.head.copy(), np.ones(n, bool))
    c.face_mask[start:end] = False
    c.head_mask[start:end] = False
    return c


def head_context_error(model, audio: np.ndarray, source: Motion, ranges, seeds=(0, 1),
                       context: int = HEAD_CONTEXT_FRAMES) -> dict:
    """Largest |capped - full receptive field| inside the ranges (head, radians; face, its units).

    `source` is a take of `audio` at 30 fps (the model grid); each range is regenerated with the
    head's context capped at `context` and with its whole receptive field, with the same noise.
    """
    rf_head = model.receptive_fields()[1]
    context = min(context, rf_head)
    grid = model.head.factor
    head_err, face_err = [], []
    for start, end in ranges:
        c = range_constraints(source, start, end)
        unknown = ~c.head_mask
        offset = context_window(unknown, context, grid)[0] - context_window(unknown, rf_head, grid)[0]
        for seed in seeds:
            request = GenerationRequest(audio, 30.0, source.n_frames, default_settings(model, seed), c)
            recorded = RecordedNoise(seed, 1)
            full = run(GenerationJob(model, request, head_context=rf_head, noise=recorded))[0]
            capped = run(GenerationJob(model, request, head_context=context,
                                       noise=ReplayedNoise(recorded, {"head": offset})))[0]
            head_err.append(float(np.abs(capped.head - full.head)[start:end].max()))
            face_err.append(float(np.abs(capped.face - full.face)[start:end].max()))
    return {"context_frames": context, "receptive_field_frames": rf_head, "cases": len(head_err),
            "head_max_rad": max(head_err), "head_median_rad": statistics.median(head_err),
            "face_max": max(face_err)}


def regenerate_side_by_side(model, short: tuple[np.ndarray, Motion], long: tuple[np.ndarray, Motion],
                            range_frames: int = 60, repeats: int = 15) -> dict:
    """Median seconds of regenerating `range_frames` in the middle of each clip, the two timed in
    turn (so load changes on a shared machine hit both alike), and their ratio."""
    jobs = []
    for audio, source in (short, long):
        a = source.n_frames // 2
        request = GenerationRequest(audio, 30.0, source.n_frames, default_settings(model, seed=1),
                                    range_constraints(source, a, a + range_frames))
        jobs.append(lambda request=request: run(GenerationJob(model, request)))
    for job in jobs:
        job()  # warm-up
    times: list[list[float]] = [[], []]
    for _ in range(repeats):
        for i, job in enumerate(jobs):
            t = time.perf_counter()
            job()
            times[i].append(time.perf_counter() - t)
    short_s, long_s = statistics.median(times[0]), statistics.median(times[1])
    return {"short_clip_s": short_s, "long_clip_s": long_s, "ratio": long_s / short_s, "repeats": repeats}

