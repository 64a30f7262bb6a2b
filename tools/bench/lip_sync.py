"""Lip-sync of our default sampler beside the paper's procedure on the same held-out clips and seeds.

Both run at the model card's guidance scale; clip i uses seed i in both. Scores per clip come from
tools/quality.py (closure and open-vowel shares on the demo head's lip aperture, lip DTW in mm),
so the comparison is paired: the standard error of the per-clip differences says how much of a
gap is sampling noise.
"""
from __future__ import annotations

import time

import numpy as np

from .settings import default_settings, paper_settings

METRICS = ("bilabial_closure_share", "open_vowel_share", "lip_dtw_mm")
TOLERANCE = 0.05  # the goal: shares at least 95 % of the paper's, DTW at most 105 %


def per_clip_scores(model, clips, settings_for) -> tuple[np.ndarray, float]:
    """(clips, 3) scores in METRICS order (NaN where a clip lacks the phones) and the seconds spent."""
    from tools.quality import DemoHeadAperture, generate_faces, lip_sync_scores

    aperture = DemoHeadAperture(model.layout.face)
    started = time.perf_counter()
    faces, _ = generate_faces(model, clips, settings_for)
    seconds = time.perf_counter() - started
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
    out["paired_se"] = {m: float(np.nanstd(diff[:, j], ddof=1) / np.sqrt(np.isfinite(diff[:, j]).sum()))
                        for j, m in enumerate(METRICS)}
    out["within_5_percent"] = {m: (out["ratio"][m] <= 1 + TOLERANCE) if m == "lip_dtw_mm"
                               else (out["ratio"][m] >= 1 - TOLERANCE) for m in METRICS}
    return out
