"""Sampling face and head motion with guidance and in-painting, one step at a time.

`sample_motion` is a generator: it yields a Progress after every denoising step, so a Blender
modal operator can advance it on a timer and abandon it at any step, and it returns the K takes
when exhausted. Face and head are denoised in the same loop (they only share the audio features).

In-painting (paper sec. 4.3, Algorithm 2):
- face, per frame and channel: known entries are imposed on x_t through the forward process
  and on every x0 prediction, after the prediction is shaped (dial gains, each channel's
  range, easing towards the known entries: engine.generation.key_easing);
- head, per frame: known clean frames enter the SGDiff denoiser with guidance flag 1 and are
  imposed on every x0 prediction.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from ..core.errors import UserError
from ..models.model import TalkingHeadModel
from .diffusion import Schedule
from .head_energy import HeadEnergy
from .key_easing import PredictionShaper
from .lip_guard import LipGuard
from .settings import SampleSettings

@dataclass
class Progress:
    step: int
    total: int

    @property
    def fraction(self) -> float:
        return self.step / self.total


@dataclass
class Inpainting:
    """One network's window: audio features and normalised known values on the model grid.

    Face masks are per frame and channel (T, F); head masks per frame (T, 1).
    """

    features: torch.Tensor  # (T, A)
    known: torch.Tensor  # (T, C)
    mask: torch.Tensor  # (T, C) or (T, 1) bool
    shaper: PredictionShaper | None = None  # applied to every x0 prediction before known entries
    # Applied to every x0 prediction before the shaper: Style from Reference
    # (engine.generation.reference_style.MomentShaper); None: the model's own style.
    restyle: Callable[[torch.Tensor], torch.Tensor] | None = None
    # (T, EMOTION_DIM) per-frame emotion for a model that reads one (engine.core.emotion); None: none
    emotion: torch.Tensor | None = None
    # An emotion other than neutral: the window is sampled beside its neutral twin (same noise,
    # one batch), and this maps each emotional x0 prediction with the twin's: the face's lips
    # (engine.generation.lip_guard), the head's motion energy (engine.generation.head_energy).
    twin: LipGuard | HeadEnergy | None = None


def _scale_at(scale: float, t: int, settings: SampleSettings, schedule: Schedule) -> float:
    """The guidance scale of step t: 1 (conditional alone) from guidance_limit * T up."""
    return scale if t < settings.guidance_limit * schedule.n_steps else 1.0


def _guided(net, x, t, audio, style, scale: float, batched: bool = True, emotion=None) -> torch.Tensor:
    """Classifier-free guidance on the audio, the conditional and unconditional passes in one batch
    by default. The emotion is a condition of both passes: guidance trades lip-sync for variety,
    never the emotion the animator chose."""
    if scale == 1.0:
        return net(x, t, audio, style, emotion)
    silent = torch.zeros_like(audio)
    if scale == 0.0:
        return net(x, t, silent, style, emotion)
    if not batched:
        cond, uncond = net(x, t, audio, style, emotion), net(x, t, silent, style, emotion)
        return uncond + scale * (cond - uncond)
    both = net(torch.cat([x, x]), torch.cat([t, t]), torch.cat([audio, silent]),
               None if style is None else torch.cat([style, style]),
               None if emotion is None else torch.cat([emotion, emotion]))
    cond, uncond = both.chunk(2)
    return uncond + scale * (cond - uncond)


class Noise:
    """The sampler's Gaussian noise, one generator per take: take k with seed s is the same
    whatever the number of takes. `part` ("face" or "head") says which window a draw is for, so
    a measurement can hand both runs of a comparison the same noise frame by frame."""

    def __init__(self, seed: int, takes: int):
        self.generators = [torch.Generator().manual_seed(int(seed) + k) for k in range(takes)]

    def __call__(self, part: str, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.stack([torch.randn(shape, generator=g) for g in self.generators])


def sample_motion(model: TalkingHeadModel, face: Inpainting | None, head: Inpainting | None,
                  settings: SampleSettings, schedule: Schedule | None = None, noise: Noise | None = None):
    """Yield Progress per step; return (face (K, T, F) or None, head (K, T', 3) or None), normalised.

    Face and head may cover different windows: each network only denoises the frames it must
    generate plus its context. `noise` defaults to Noise(settings.seed, settings.takes).
    """
    schedule = schedule or Schedule.cosine()
    steps = schedule.timesteps(settings.steps)
    eta = settings.eta if settings.eta is not None else (1.0 if settings.steps is None else 0.5)
    k = settings.takes
    noise = noise if noise is not None else Noise(settings.seed, k)
    face_twins, head_twins = (p is not None and p.twin is not None for p in (face, head))
    # With twins a batch holds the K takes, then their K neutral twins, on the same noise.
    face_noise = _Twice(noise) if face_twins else noise
    head_noise = _Twice(noise) if head_twins else noise
    style = model.style_vector(settings.style, 2 * k if face_twins else k)
    x = face_noise("face", tuple(face.known.shape)) if face is not None else None
    y = head_noise("head", tuple(head.known.shape)) if head is not None else None
    total = len(steps)
    for i, t in enumerate(steps):
        t_prev = steps[i + 1] if i + 1 < total else -1
        if x is not None:
            x = _face_step(model, face, x, t, t_prev, eta, style, settings, schedule, face_noise)
        if y is not None:
            y = _head_step(model, head, y, t, t_prev, eta, settings, schedule, head_noise)
        yield Progress(i + 1, total)
    return (x[:k] if face_twins else x), (y[:k] if head_twins else y)


class _Twice:
    """The same draws for the takes and their twins."""

    def __init__(self, noise: Noise):
        self.noise = noise

    def __call__(self, part: str, shape: tuple[int, ...]) -> torch.Tensor:
        draw = self.noise(part, shape)
        return torch.cat([draw, draw])


def _face_step(model, p: Inpainting, x, t, t_prev, eta, style, settings, schedule, noise):
    """Known entries enter x_t through the forward process and replace the x0 prediction."""
    tt = torch.full((x.shape[0],), t, dtype=torch.long)
    known, mask = p.known.unsqueeze(0), p.mask.unsqueeze(0)
    audio = p.features.unsqueeze(0).expand(x.shape[0], -1, -1)
    if bool(p.mask.any()):
        x = torch.where(mask, schedule.q_sample(known.expand_as(x), tt, noise("face", tuple(x.shape[1:]))), x)
    scale = _scale_at(settings.guidance, t, settings, schedule)
    x0 = _predicted(p, x.shape[0], lambda emotion: _guided(model.face, x, tt, audio, style, scale,
                                                           settings.batched_guidance, emotion))
    x0 = torch.where(mask, known, _shaped(p, x0, t_prev < 0))
    return schedule.step(x, x0, t, t_prev, eta, lambda: noise("face", tuple(x.shape[1:])))


def _head_step(model, p: Inpainting, y, t, t_prev, eta, settings, schedule, noise):
    """SGDiff (Algorithm 2): known frames enter clean with flag 1 and replace the x0 prediction."""
    tt = torch.full((y.shape[0],), t, dtype=torch.long)
    known, mask = p.known.unsqueeze(0), p.mask.unsqueeze(0)
    audio = p.features.unsqueeze(0).expand(y.shape[0], -1, -1)
    flag = mask.to(y.dtype).expand(y.shape[0], -1, -1)
    y = torch.where(mask, known, y)
    scale = _scale_at(settings.head_guidance, t, settings, schedule)
    y0 = _predicted(p, y.shape[0], lambda emotion: _guided(model.head, torch.cat([y, flag], dim=2), tt, audio, None,
                                                           scale, settings.batched_guidance, emotion))
    y0 = _shaped(p, y0, t_prev < 0)
    y0 = torch.where(mask, known, y0)
    return schedule.step(y, y0, t, t_prev, eta, lambda: noise("head", tuple(y.shape[1:])))


def _predicted(p: Inpainting, n: int, net: Callable[[torch.Tensor | None], torch.Tensor]) -> torch.Tensor:
    """x0 of a batch of n from net(per-take emotion), restyled; with a twin, the first half
    emotional and mapped by the second half, the neutral twins."""
    if p.twin is None:
        x0 = net(_per_take(p.emotion, n))
        return x0 if p.restyle is None else p.restyle(x0)
    half = n // 2
    emotional, neutral = net(torch.cat([_per_take(p.emotion, half), _per_take(p.twin.neutral, half)])).chunk(2)
    if p.restyle is not None:
        # The reference restyles the twin, and the emotion's difference over it stays on top:
        # restyled by its own moments an angry brow would go back to the reference's mean, and
        # mapped by the twin's the difference would be scaled again on every step.
        styled = p.restyle(neutral)
        emotional, neutral = styled + (emotional - neutral), styled
    return torch.cat([p.twin(emotional, neutral), neutral])


def _per_take(values: torch.Tensor | None, n: int) -> torch.Tensor | None:
    """A window's per-frame condition for each of the n takes of a batch."""
    return None if values is None else values.unsqueeze(0).expand(n, -1, -1)


NON_FINITE_MOTION = ("The model produced non-finite motion (NaN or Inf): it is damaged or unsuitable, "
                     "choose another model.")


def _shaped(p: Inpainting, x0: torch.Tensor, last: bool) -> torch.Tensor:
    # Checked before the range bound, which would turn an overflowing prediction into plausible values.
    if not bool(torch.isfinite(x0).all()):
        raise UserError(NON_FINITE_MOTION)
    return x0 if p.shaper is None else p.shaper(x0, last)
