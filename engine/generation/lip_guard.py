"""Emotion never opens the lips where neutral speech shuts them, nor shuts them where it opens them.

A take with an emotion other than neutral is sampled beside its neutral twin: the same seed and
noise, the emotion replaced by neutral (both given, engine.core.emotion), one batch through the
face network. The twin is exactly the neutral take of that seed, so it knows where this clip's
closures and open vowels are without asking the emotion. On every step, with "shut" read from
the twin's jawOpen - mouthClose (fully below GAP_SHUT, not at all above GAP_OPEN):
- where the twin shuts the lips, the emotional prediction's shapes that part them
  (LIP_PARTING_SHAPES) are the twin's, and those that press or roll them together
  (LIP_SEALING_SHAPES) are at least the twin's: an emotion may press harder, never looser;
- where the twin opens them, the emotional gap is at least the twin's times the emotion's own
  jaw energy (the ratio of the two gaps' 95th percentiles over the window), lifted by jawOpen
  alone: a smile or a lip press keeps its shape, the jaw opens the vowel as far as this emotion
  opens its others. Share tests count a vowel against the take's own widest gaps, so an emotion
  that opens its loud vowels wider must open its quiet ones wider too.
Everything else (brows, lids, cheeks, corners, the jaw's energy above the floor, the head) stays
the emotion's. A pause is shut in the twin too, but it is no closure: inside a long shut run
(pause_interior) the emotion's own lips show, surprise's dropped jaw among them.

The corpus teaches the same rule (tools/corpus/emotion_layers.py keeps the emotion's offsets on
these shapes off closures and open vowels), but a short fine-tune leaves a lip tightener or an
aroused jaw that opens P, B and M, and a smile or a press that narrows quiet vowels
(docs/emotion.md). Guarding against the emotional chain's own neutral prediction does not work:
late in sampling that prediction follows the noisy motion it is given, lips opened by the
emotion included.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from ..core.emotion import EmotionCurve
from ..speech.transcript_constraints import LIP_CLOSING_CHANNELS

# jawOpen - mouthClose (ARKit weights) follows the demo head's inner-lip gap closely (correlation
# 0.99 on the validation targets); a bilabial counts as shut below about 0.03 (0.15 x the clip's
# 95th-percentile gap, engine.research.metrics), speech vowels sit at 0.3-0.5.
GAP_SHUT, GAP_OPEN = 0.03, 0.15
# What opens the lips (mouthClose by its absence; a tongue between them too).
LIP_PARTING_SHAPES = ("jawOpen", "mouthClose", "mouthLowerDown_L", "mouthLowerDown_R", "mouthUpperUp_L",
                      "mouthUpperUp_R", "tongueOut")
# What presses or rolls the lips together: on a shut frame the emotion may use more of it than the twin, never less.
LIP_SEALING_SHAPES = tuple(sorted(LIP_CLOSING_CHANNELS - {"mouthClose"}))
# A run of shut frames this long in the twin is a pause, not a closure: inside it, beyond
# PAUSE_MARGIN frames from its ends, the emotion's own lips show (surprise's dropped jaw). A
# bilabial closure lasts 2-5 frames at 30 fps.
PAUSE_FRAMES, PAUSE_MARGIN = 13, 4
# The emotion's jaw energy (its gap's 95th percentile over the twin's), as far as the open-vowel floor follows it.
ENERGY_LIMITS = (0.6, 1.6)


@dataclass
class LipGuard:
    """Holds an emotional x0 prediction's lips to its neutral twin's closures and openings (normalised (K, T, C))."""

    neutral: torch.Tensor  # (T, EMOTION_DIM) the twin's condition over the window
    lips: torch.Tensor  # (C,) bool: the channels of LIP_PARTING_SHAPES
    seals: torch.Tensor  # (C,) bool: the channels of LIP_SEALING_SHAPES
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
        return cls(neutral, torch.tensor([c in LIP_PARTING_SHAPES for c in channels]),
                   torch.tensor([c in LIP_SEALING_SHAPES for c in channels]), jaw, close,
                   float(mean[jaw] - mean[close]), float(std[jaw]), float(std[close]))

    def gap(self, x: torch.Tensor) -> torch.Tensor:
        """jawOpen - mouthClose in ARKit weights, (K, T)."""
        return self.offset + self.std_jaw * x[..., self.jaw] - self.std_close * x[..., self.close]

    def __call__(self, emotional: torch.Tensor, neutral: torch.Tensor) -> torch.Tensor:
        twin_gap = self.gap(neutral)
        opened = torch.clamp((twin_gap - GAP_SHUT) / (GAP_OPEN - GAP_SHUT), 0.0, 1.0)
        opened = torch.maximum(opened, pause_interior(twin_gap < GAP_SHUT)).unsqueeze(-1)
        out = torch.where(self.lips, neutral + opened * (emotional - neutral), emotional)
        out = torch.where(self.seals, out + (1.0 - opened) * torch.relu(neutral - out), out)
        # Open vowels: the gap at least the twin's, times the emotion's own jaw energy.
        energy = torch.quantile(self.gap(out), 0.95, dim=-1, keepdim=True) / \
            torch.quantile(twin_gap, 0.95, dim=-1, keepdim=True).clamp_min(GAP_OPEN)
        floor = energy.clamp(*ENERGY_LIMITS) * twin_gap
        lift = opened[..., 0] * torch.relu(floor - self.gap(out)) / self.std_jaw
        out = out.clone()
        out[..., self.jaw] += lift
        return out


def pause_interior(shut: torch.Tensor) -> torch.Tensor:
    """(K, T) in [0, 1]: how far inside a pause each frame of `shut` ((K, T) bool) is. A pause is a
    run of at least PAUSE_FRAMES shut frames (the window's ends count as inside one); 0 up to
    PAUSE_MARGIN frames from its ends, rising to 1 over the next few, so the emotion's lips come
    in smoothly."""
    reach = PAUSE_FRAMES // 2
    padded = F.pad(shut.to(torch.float32).unsqueeze(1), (reach, reach), mode="replicate")
    core = -F.max_pool1d(-padded, 2 * reach + 1, stride=1)  # 1 where PAUSE_FRAMES around are shut
    ramp = reach - PAUSE_MARGIN
    return F.avg_pool1d(F.pad(core, (ramp, ramp), mode="replicate"), 2 * ramp + 1, stride=1)[:, 0]


def needs_guard(curve: EmotionCurve | None) -> bool:
    """Whether a take's emotion differs from neutral on some frame (else no twin is sampled)."""
    return curve is not None and not curve.is_neutral()
