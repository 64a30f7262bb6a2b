"""The two sampling procedures the bench compares, both at the model card's guidance scale."""
from __future__ import annotations

from engine.generation.settings import SampleSettings, card_sampler


def default_settings(model, seed: int = 0) -> SampleSettings:
    """Ours: what Generate uses with this model."""
    return SampleSettings(seed=seed, **card_sampler(model.card))


def paper_settings(model, seed: int = 0) -> SampleSettings:
    """The authors' procedure: 1000-step ancestral DDPM, guidance passes run separately, on every step."""
    return SampleSettings(steps=None, eta=1.0, guidance=card_sampler(model.card)["guidance"], batched_guidance=False,
                          guidance_limit=1.0, seed=seed)
