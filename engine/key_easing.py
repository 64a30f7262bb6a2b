"""Shaping the clean-motion prediction x0 at every denoising step: dials, range, keys.

In-painting by replacement (paper sec. 4.3) writes known entries into x0 but leaves their
neighbours as the network predicted them. Around a single key the network mostly ignores the
key (a one-frame spike in x_t looks like noise to it), so the key stood alone as a spike, and the
seam blend that used to follow (engine.seams) added the gap between key and prediction plus the
generated slope on top of the neighbours: with a rising take that overshot the key (jawOpen keyed
0.8 became 1.17-1.26 one to three frames later).

Here, on every step and in the model's normalised space:
1. dial gains scale the prediction about the training mean (Articulation, Head Motion);
2. the prediction is bounded to each channel's range (ARKit keys [0, 1], or what the request
   passes), so a value never leaves it, with no clipping afterwards;
3. entries near known ones are eased towards them: a convex mix of the prediction and the
   nearby known values, with weight 1 at a known entry falling to 0 over `width` frames, the way
   an animator's clamped tangents approach a key. A convex mix never exceeds the larger of the
   prediction and the known values, so a key cannot make its neighbours overshoot it.
The network sees the eased x0 through the next x_t, so the take around a key stays coherent.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

# Shepard exponent of the eased target: close to a known entry its own value dominates, while
# the mix of two keys closer than 2 * width stays continuous between them.
_SHEPARD_POWER = 4.0
_INSIDE = 1e-6


def _shifted(a: np.ndarray, d: int, fill) -> np.ndarray:
    """a[t + d] for every t of a (T, C) array, `fill` beyond its ends."""
    out = np.full_like(a, fill)
    t = a.shape[0]
    if abs(d) < t:
        out[max(0, -d):t - max(0, d)] = a[max(0, d):t + min(0, d)]
    return out


def ease_weights(known: np.ndarray, values: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The easing weight W and target of every entry of a (T, C) known mask and its values.

    W is 1 at known entries and a raised cosine of the distance to the nearest known entry of
    the same channel, 0 from `width` frames on. The target mixes the known entries within reach
    with Shepard weights, so it is a convex mix of known values. Returns float32 (W, target).
    """
    weight = np.zeros(known.shape, np.float64)
    mixed = np.zeros(known.shape, np.float64)
    total = np.zeros(known.shape, np.float64)
    for d in range(-width + 1, width):
        near = _shifted(known, d, False)
        eased = 0.5 * (1.0 + np.cos(np.pi * abs(d) / width))
        weight = np.where(near, np.maximum(weight, eased), weight)
        shepard = near * (abs(d) + 1e-6) ** -_SHEPARD_POWER
        mixed += shepard * _shifted(values, d, 0.0)
        total += shepard
    target = np.divide(mixed, total, out=np.zeros_like(mixed), where=total > 0)
    return weight.astype(np.float32), target.astype(np.float32)


@dataclass
class PredictionShaper:
    """Applied to every x0 prediction of one network's window (normalised space, (K, T, C))."""

    gain: torch.Tensor  # (C,) dial gain about `pivot`
    pivot: torch.Tensor  # (C,) normalised value the gain scales about
    low: torch.Tensor  # (C,) normalised lower bound (-inf: none)
    high: torch.Tensor  # (C,)
    weight: torch.Tensor  # (T, C) easing weight, 0 where nothing is eased
    target: torch.Tensor  # (T, C) the known values mixed for each entry

    @classmethod
    def build(cls, known: torch.Tensor, ease_mask: np.ndarray, width: int, gain: np.ndarray, pivot: np.ndarray,
              low: np.ndarray, high: np.ndarray) -> "PredictionShaper":
        """known: (T, C) normalised known values; ease_mask: (T, C) entries to ease towards.

        The bounds widen to the known values themselves: a key the animator placed beyond the
        range (a widened slider) is approached, not cut off.
        """
        kn = np.where(ease_mask, known.numpy().astype(np.float64), 0.0)
        w, target = ease_weights(ease_mask, kn, width)
        keyed_low = np.where(ease_mask, kn, np.inf).min(axis=0)
        keyed_high = np.where(ease_mask, kn, -np.inf).max(axis=0)
        return cls(torch.as_tensor(np.asarray(gain, np.float32)), torch.as_tensor(np.asarray(pivot, np.float32)),
                   torch.as_tensor(np.minimum(low, keyed_low).astype(np.float32)),
                   torch.as_tensor(np.maximum(high, keyed_high).astype(np.float32)),
                   torch.from_numpy(w), torch.from_numpy(target))

    def __call__(self, x0: torch.Tensor) -> torch.Tensor:
        x0 = torch.clamp(self.pivot + self.gain * (x0 - self.pivot), min=self.low, max=self.high)
        return x0 + self.weight * (self.target - x0)


def normalised_bounds(value_range: np.ndarray | None, norm, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A (C, 2) range in channel units as normalised (low, high); None: unbounded."""
    if value_range is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    r = np.asarray(value_range, np.float64)
    # A hair inside (1e-6 of a spread), so that decoding in float32 cannot round past the range.
    low = (r[:, 0] - norm.mean) / norm.std + _INSIDE
    high = (r[:, 1] - norm.mean) / norm.std - _INSIDE
    return np.where(np.isfinite(low), low, -np.inf), np.where(np.isfinite(high), high, np.inf)
