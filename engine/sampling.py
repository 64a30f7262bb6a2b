"""Sampling face and head motion with guidance and in-painting, one step at a time.

`sample_motion` is a generator: it yields a Progress after every denoising step, so a Blender
modal operator can advance it on a timer and abandon it at any step, and it returns the K takes
when exhausted. Face and head are denoised in the same loop (they only share the audio features).

In-painting (paper sec. 4.3, Algorithm 2):
- face, per frame and channel: known entries are imposed on x_t through the forward process
  and on every x0 prediction;
- head, per frame: known clean frames enter the SGDiff denoiser with guidance flag 1 and are
  imposed on every x0 prediction.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .diffusion import Schedule
from .model import TalkingHeadModel

DEFAULT_STEPS = 20


@dataclass
class SampleSettings:
    takes: int = 1
    seed: int = 0
    guidance: float = 0.5  # face classifier-free guidance scale s (paper default 0.5)
    head_guidance: float = 1.0  # the authors run the head model without guidance
    steps: int | None = DEFAULT_STEPS  # None: the paper's full 1000-step ancestral DDPM
    eta: float | None = None  # None: 1.0 for the full DDPM, 0.5 for respaced sampling
    style: str | None = None


@dataclass
class Progress:
    step: int
    total: int

    @property
    def fraction(self) -> float:
        return self.step / self.total


@dataclass
class KnownValues:
    """Normalised known values and masks on the model grid (shared by all takes)."""

    face: torch.Tensor  # (T, F)
    face_mask: torch.Tensor  # (T, F) bool
    head: torch.Tensor  # (T, 3)
    head_mask: torch.Tensor  # (T,) bool


def _guided(net, x, t, audio, style, scale: float) -> torch.Tensor:
    """Classifier-free guidance with the conditional and unconditional passes in one batch."""
    if scale == 1.0:
        return net(x, t, audio, style)
    silent = torch.zeros_like(audio)
    if scale == 0.0:
        return net(x, t, silent, style)
    both = net(torch.cat([x, x]), torch.cat([t, t]), torch.cat([audio, silent]),
               None if style is None else torch.cat([style, style]))
    cond, uncond = both.chunk(2)
    return uncond + scale * (cond - uncond)


def _generators(seed: int, takes: int) -> list[torch.Generator]:
    # One generator per take: take k with seed s is the same whatever the number of takes.
    return [torch.Generator().manual_seed(int(seed) + k) for k in range(takes)]


def _randn(gens: list[torch.Generator], shape: tuple[int, ...]) -> torch.Tensor:
    return torch.stack([torch.randn(shape, generator=g) for g in gens])


def sample_motion(model: TalkingHeadModel, features: torch.Tensor, known: KnownValues,
                  settings: SampleSettings, schedule: Schedule | None = None):
    """Yield Progress per step; return (face (K, T, F), head (K, T, 3)) in normalised units.

    features: (T, A) audio features on the model grid, already encoded.
    """
    schedule = schedule or Schedule.cosine()
    steps = schedule.timesteps(settings.steps)
    eta = settings.eta if settings.eta is not None else (1.0 if settings.steps is None else 0.5)
    k = settings.takes
    n, n_face = known.face.shape
    gens = _generators(settings.seed, k)
    audio = features.unsqueeze(0).expand(k, -1, -1)
    style = model.style_vector(settings.style, k)
    face_known = known.face.unsqueeze(0)
    face_mask = known.face_mask.unsqueeze(0)
    head_known = known.head.unsqueeze(0)
    head_mask = known.head_mask[None, :, None]
    flag = head_mask.to(features.dtype).expand(k, -1, -1)
    any_face_known = bool(known.face_mask.any())

    x = _randn(gens, (n, n_face))
    y = _randn(gens, (n, 3)) if model.head is not None else None
    total = len(steps)
    for i, t in enumerate(steps):
        t_prev = steps[i + 1] if i + 1 < total else -1
        tt = torch.full((k,), t, dtype=torch.long)
        if any_face_known:
            noisy_known = schedule.q_sample(face_known.expand(k, -1, -1), tt, _randn(gens, (n, n_face)))
            x = torch.where(face_mask, noisy_known, x)
        x0 = _guided(model.face, x, tt, audio, style, settings.guidance)
        x0 = torch.where(face_mask, face_known, x0)
        x = schedule.step(x, x0, t, t_prev, eta, lambda: _randn(gens, (n, n_face)))
        if y is not None:
            y = torch.where(head_mask, head_known, y)
            y0 = _guided(model.head, torch.cat([y, flag], dim=2), tt, audio, None, settings.head_guidance)
            y0 = torch.where(head_mask, head_known, y0)
            y = schedule.step(y, y0, t, t_prev, eta, lambda: _randn(gens, (n, 3)))
        yield Progress(i + 1, total)
    head = y if y is not None else head_known.expand(k, -1, -1).clone()
    return x, head

