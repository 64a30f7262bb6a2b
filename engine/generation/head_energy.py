"""An emotion moves the head more or less than neutral speech does, by engine.core.emotion's HEAD_ENERGY.

The emotion corpus scales each utterance's head motion about its mean pose by that gain, but a
fine-tune learns the posture and hardly the gain (docs/emotion.md: sadness moved 0.86 of neutral
where the corpus asks 0.55, anger 1.00 where it asks 1.35). So a take with an emotion has its head
sampled beside its neutral twin (same seed and noise, neutral condition, one batch), as the face's
lip guard does, and on every step the emotional x0 prediction's spread about its own mean is
held, per take and axis, to the twin's spread times the frame's gain:

    y0' = m + (y0 - m) * clip(gain * s_twin / s, GAIN_LIMITS)

with m and s the prediction's mean and spread over the window. The posture (m) and the shape of
the motion stay the emotion's; the twin only says how much neutral speech of this clip moves.
Because the twin is sampled on its own chain, the map does not compound over steps. Known frames
(keys, frames outside a regenerated range) are imposed after it, as with every x0 map.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..core.emotion import EmotionCurve, head_energy

GAIN_LIMITS = (0.25, 4.0)  # the most one step shrinks or grows the emotional spread
MIN_SPREAD = 1e-4  # normalised units: a window this still has no motion to scale


@dataclass
class HeadEnergy:
    """Holds an emotional head prediction's motion to its neutral twin's times the emotion's gain (normalised (K, T, 3))."""

    neutral: torch.Tensor  # (T, EMOTION_DIM) the twin's condition over the window
    gain: torch.Tensor  # (T, 1) the emotion's motion gain per frame

    @classmethod
    def build(cls, emotion: torch.Tensor) -> "HeadEnergy":
        neutral = torch.from_numpy(EmotionCurve.constant("neutral", 0.0, emotion.shape[0]).features()).to(emotion.dtype)
        gain = torch.from_numpy(head_energy(emotion.numpy())).to(emotion.dtype).unsqueeze(-1)
        return cls(neutral, gain)

    def __call__(self, emotional: torch.Tensor, neutral: torch.Tensor) -> torch.Tensor:
        mean = emotional.mean(dim=1, keepdim=True)
        spread = emotional.std(dim=1, keepdim=True)
        ratio = neutral.std(dim=1, keepdim=True) / spread.clamp_min(MIN_SPREAD)
        gain = torch.where(spread > MIN_SPREAD, (self.gain * ratio).clamp(*GAIN_LIMITS), torch.ones_like(ratio))
        return mean + (emotional - mean) * gain
