"""Lip-sync of our default sampler beside the paper's procedure on the same held-out clips and seeds.

Both run at the model card's guidance scale; clip i uses seed i in both. Scores per clip come from
tools/quality.py (closure and open-vowel shares on the demo head's lip aperture, lip DTW in mm),
so the comparison is paired: the standard error of the per-clip differences says how much of a
gap is sampling noise. The head is held (fully keyed), so both spend their time on the face
alone: lip-sync does not depend on the head network, and the 1000-step run takes half as long.
"""
from __future__ import annotations

import time
import warnings

import numpy as np

from engine.core.motion import Constraints
from engine.generation.pipeline import GenerationJob, GenerationRequest, run

from .settings import default_settings, paper_settings

METRICS = ("bilabial_closure_share", "open_vowel_share", "lip_dtw_mm")
TOLERANCE = 0.05  # the goal: shares at least 95 % of the paper's, DTW at most 105 %


def faces_with_held_head(model, clips, settings_for) -> list[np.ndarray]:
    """One face take per clip (settings_for(i) for clip i), the head keyed at rest throughout."""
    faces = []
    for i, clip in enumerate(clips):
        n = clip.face.shape[0]
        held = Constraints.empty(n, len(model.layout.face))
        held.head_mask[:] = True
        job = GenerationJob(model, GenerationRequest(clip.samples, 30.0, n, settings_for(i), held))
        faces.append(run(job)[0].face)
    return faces


def per_clip_scores(model, clips, settings_for) -> tuple[np.ndarray, float]:
    """(clips, 3) scores in METRICS order (NaN where a clip lacks the phones) and the seconds spent."""
    from tools.quality import DemoHeadAperture, lip_sync_scores

    aperture = DemoHeadAperture(model.layout.face)
    started = time.perf_counter()
    faces = faces_with_held_head(model, clips, settings_for)
    seconds = time.perf_counter() - started
    with warnings.catch_warnings():  # a clip without bilabials scores NaN, as tools/quality means it
        warnings.simplefilter("ignore", RuntimeWarning)
        rows = [[lip_sync_scores(aperture, [clip], [face])[m] for m in METRICS] for clip, face in zip(clips, faces)]
    return np.asarray(rows, np.float64), seconds


def side_by_side(model, clips) -> dict:
    paper, paper_s = per_clip_scores(model, clips, lambda i: paper_settings(model, seed=i))
    ours, ours_s = per_clip_scores(model, clips, lambda i: default_settings(model, seed=i))
    out = {"clips": len(clips), "paper_s": paper_s, "ours_s": ours_s, "speedup": paper_s / ours_s}
    for name, scores in (("paper", paper), ("ours", ours)):
        out[name] = {m: float(np.nanmean(scores[:, j])) for j, m in enumerate(METRICS)}
    out["ratio"] = {m: out["ours"][m] / out["paper"][m] for m in METRICS}
    diff = ours - paper
    out["paired_se"] = {m: _standard_error(diff[:, j]) for j, m in enumerate(METRICS)}
    out["within_5_percent"] = {m: (out["ratio"][m] <= 1 + TOLERANCE) if m == "lip_dtw_mm"
                               else (out["ratio"][m] >= 1 - TOLERANCE) for m in METRICS}
    return out


def _standard_error(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.std(ddof=1) / np.sqrt(finite.size)) if finite.size > 1 else float("nan")
