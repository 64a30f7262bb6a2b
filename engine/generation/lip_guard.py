"""Emotion never opens the lips where neutral speech shuts them.

A take with an emotion other than neutral is sampled beside its neutral twin: the same seed and
noise, the emotion replaced by neutral (both given, engine.core.emotion), one batch through the
face network. The twin is exactly the neutral take of that seed, so it knows where this clip's
closures are without asking the emotion. On every step the emotional prediction's shapes that
part the lips (LIP_PARTING_SHAPES) are drawn towards the twin's, by how shut the twin has the
lips on that frame: fully where its jawOpen - mouthClose is below GAP_SHUT, not at all above
GAP_OPEN. Everything else (brows, lids, cheeks, corners, a lip press, the jaw's energy on open
syllables, the head) stays the emotion's. A pause is shut in the twin too, so an emotion's
open-mouthed pause (surprise's jaw drop) is not shown.

The corpus teaches the same rule (tools/corpus/emotion_layers.py keeps the emotion's offsets on
these shapes off closures), but a short fine-tune leaves a lip tightener or an aroused jaw that
opens P, B and M (docs/emotion.md). Guarding against the emotional chain's own neutral
prediction does not work: late in sampling that prediction follows the noisy motion it is given,
lips opened by the emotion included.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core.emotion import EmotionCurve

# jawOpen - mouthClose (ARKit weights) follows the demo head's inner-lip gap closely (correlation
# 0.99 on the validation targets); a bilabial counts as shut below about 0.03 (0.15 x the clip's
# 95th-percentile gap, engine.research.metrics), speech vowels sit at 0.3-0.5.
GAP_SHUT, GAP_OPEN = 0.03, 0.15
# What opens the lips (mouthClose by its absence; a tongue between them too). A press (the lip
# tightener of anger) keeps them shut, so it is left to the emotion.
LIP_PARTING_SHAPES = ("jawOpen", "mouthClose", "mouthLowerDown_L", "mouthLowerDown_R", "mouthUpperUp_L",
                      "mouthUpperUp_R", "tongueOut")


@dataclass
class LipGuard:
    """Draws an emotional x0 prediction's lip-parting shapes towards its neutral twin's (normalised (K, T, C))."""

    neutral: torch.Tensor  # (T, EMOTION_DIM) the twin's condition over the window
    lips: torch.Tensor  # (C,) bool: the channels of LIP_PARTING_SHAPES
    jaw: int
    close: int
    # jawOpen - mouthClose of a normalised prediction x: offset + std_jaw * x_jaw - std_close * x_close
    offset: float
    std_jaw: float
    std_close: float

    @classmethod
    def build(cls, emotion: torch.Tensor, channels, norm) -> "LipGuard | None":
        """The face window's guard; None where the channels lack jawOpen or mouthClose."""
        channels = list(channels)
        if "jawOpen" not in channels or "mouthClose" not in channels:
            return None
        jaw, close = channels.index("jawOpen"), channels.index("mouthClose")
        mean, std = np.asarray(norm.mean, np.float64), np.asarray(norm.std, np.float64)
        neutral = torch.from_numpy(EmotionCurve.constant("neutral", 0.0, emotion.shape[0]).features()).to(emotion.dtype)
        return cls(neutral, torch.tensor([c in LIP_PARTING_SHAPES for c in channels]), jaw, close,
                   float(mean[jaw] - mean[close]), float(std[jaw]), float(std[close]))

    def __call__(self, emotional: torch.Tensor, neutral: torch.Tensor) -> torch.Tensor:
        gap = self.offset + self.std_jaw * neutral[..., self.jaw] - self.std_close * neutral[..., self.close]
        opened = torch.clamp((gap - GAP_SHUT) / (GAP_OPEN - GAP_SHUT), 0.0, 1.0).unsqueeze(-1)
        return torch.where(self.lips, neutral + opened * (emotional - neutral), emotional)


def needs_guard(curve: EmotionCurve | None) -> bool:
    """Whether a take's emotion differs from neutral on some frame (else no twin is sampled)."""
    return curve is not None and not curve.is_neutral()
