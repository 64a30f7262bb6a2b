"""Gaussian diffusion with x0 prediction: cosine schedule, forward noising, two samplers.

The reference sampler is the full ancestral DDPM over all training steps (the paper's procedure).
The fast sampler walks a respaced subset of the steps with the DDIM update (eta = 0 makes it
deterministic given x_T; eta > 0 adds fresh noise like DDPM). Both work on x0 predictions, which
is what in-painting needs: known entries can be imposed on the prediction at every step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

TRAIN_STEPS = 1000


def cosine_alphas_cumprod(n_steps: int = TRAIN_STEPS, s: float = 0.008) -> torch.Tensor:
    """alpha-bar_t of Nichol & Dhariwal's cosine schedule, betas clipped at 0.999 (float64)."""
    t = torch.arange(n_steps + 1, dtype=torch.float64) / n_steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    betas = torch.clamp(1 - f[1:] / f[:-1], max=0.999)
    return torch.cumprod(1 - betas, dim=0)


@dataclass
class Schedule:
    """alpha-bar for every training step, t = 0 .. n-1 (t = 0 is the least noisy)."""

    alphas_cumprod: torch.Tensor

    @classmethod
    def cosine(cls, n_steps: int = TRAIN_STEPS) -> "Schedule":
        return cls(cosine_alphas_cumprod(n_steps))

    @property
    def n_steps(self) -> int:
        return int(self.alphas_cumprod.shape[0])

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) eps, t given per batch item."""
        ab = self.alphas_cumprod.to(x0.device)[t].to(x0.dtype)
        shape = (-1,) + (1,) * (x0.dim() - 1)
        return ab.sqrt().view(shape) * x0 + (1 - ab).sqrt().view(shape) * noise

    def timesteps(self, n_sample_steps: int | None) -> list[int]:
        """Descending training steps visited by a sampler with `n_sample_steps` (None = all)."""
        if n_sample_steps is None or n_sample_steps >= self.n_steps:
            return list(range(self.n_steps - 1, -1, -1))
        if n_sample_steps < 1:
            raise ValueError("the sampler needs at least one step")
        # Evenly spaced, always ending at t = 0 and starting at the last step.
        steps = torch.linspace(self.n_steps - 1, 0, n_sample_steps).round().long().tolist()
        return sorted(set(int(s) for s in steps), reverse=True)

    def step(self, x_t: torch.Tensor, x0_hat: torch.Tensor, t: int, t_prev: int, eta: float,
             noise: Callable[[], torch.Tensor] | None = None) -> torch.Tensor:
        """One reverse step from training step t to t_prev (< t; -1 means: return x0).

        With t_prev = t - 1 and eta = 1 this is exactly the ancestral DDPM posterior sample;
        with a larger jump and eta = 0 it is DDIM. `noise` draws the fresh noise (needed when eta > 0).
        """
        if t_prev < 0:
            return x0_hat
        ab_t = float(self.alphas_cumprod[t])
        ab_prev = float(self.alphas_cumprod[t_prev])
        eps = (x_t - math.sqrt(ab_t) * x0_hat) / math.sqrt(1.0 - ab_t)
        sigma = eta * math.sqrt((1 - ab_prev) / (1 - ab_t) * (1 - ab_t / ab_prev))
        direction = math.sqrt(max(1.0 - ab_prev - sigma**2, 0.0)) * eps
        x_prev = math.sqrt(ab_prev) * x0_hat + direction
        if sigma > 0:
            x_prev = x_prev + sigma * (noise() if noise is not None else torch.randn_like(x_t))
        return x_prev
