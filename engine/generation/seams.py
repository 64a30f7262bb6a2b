"""Closing the small steps where generated frames meet known ones.

In-painting by replacement (paper sec. 4.3) conditions the network on the known frames, but a
few-step sampler can still leave a step at the border of a regenerated range, most visibly on
slow channels such as the smile. We remove it the way motion editors blend a patch in: the
generated run gets an offset that makes its first (and last) frame continue the known side's
motion, fading out over a few frames. Known entries are never touched, so keys stay exact.

The pipeline uses it for the head at range borders. Face channels ease into their known entries
inside the sampler instead (engine.generation.key_easing): continuing the generated slope past a single key
overshot it.
"""
from __future__ import annotations

import numpy as np


def _fade(n_run: int, width: int) -> np.ndarray:
    """Weights 1 -> 0 over `width` frames (cosine), clipped to the run length."""
    k = np.arange(min(n_run, width), dtype=np.float32)
    return 0.5 * (1.0 + np.cos(np.pi * (k + 0.5) / width)) if width > 0 else k[:0]


def _runs(unknown: np.ndarray):
    """(start, end) of each run of True values."""
    edges = np.diff(np.concatenate([[0], unknown.astype(np.int8), [0]]))
    return zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0])


def blend_seams(values: np.ndarray, known: np.ndarray, width: int = 8) -> np.ndarray:
    """values (T, C) with known mask (T, C) or (T, 1); returns a copy with seams blended."""
    out = np.array(values, np.float32, copy=True)
    t = out.shape[0]
    known = np.broadcast_to(known, out.shape) if known.shape[1] == 1 else known
    for c in range(out.shape[1]):
        col = out[:, c]
        for s, e in _runs(~known[:, c]):
            n = e - s
            if s > 0:
                # Continue the known side: x[s] should sit one generated-side velocity past x[s-1].
                inner = col[s + 1] - col[s] if n > 1 else 0.0
                col[s:s + min(n, width)] += (col[s - 1] + inner - col[s]) * _fade(n, width)
            if e < t:
                inner = col[e - 1] - col[e - 2] if n > 1 else 0.0
                col[e - min(n, width):e] += ((col[e] - inner - col[e - 1]) * _fade(n, width))[::-1]
    return out
