"""The sampler's settings with their defaults and ranges: one owner for the engine, its command
line, the extension's Scene properties and the tools. Torch-free: Blender reads it at start-up."""
from __future__ import annotations

from dataclasses import dataclass

from ..core.errors import UserError

# Measured on the held-out split: 10 respaced steps match 20 and 50 (docs/default-model.md).
DEFAULT_STEPS = 10
MAX_STEPS = 1000
STEPS_SOFT_MAX = 200  # the UI slider's end
MAX_TAKES = 16
GUIDANCE_RANGE = (0.0, 10.0)  # face and head guidance
GUIDANCE_SOFT_MAX = 2.0  # the UI slider's end
MAX_SEED = 2**31 - 1  # take k uses seed + k, and a .blend stores 32-bit integers


@dataclass
class SampleSettings:
    takes: int = 1
    seed: int = 0
    guidance: float = 1.0  # face guidance scale s: 1 follows the audio best; the paper's 0.5 varies more
    head_guidance: float = 1.0  # the authors run the head model without guidance
    steps: int | None = DEFAULT_STEPS  # None: the paper's full 1000-step ancestral DDPM
    eta: float | None = None  # None: 1.0 for the full DDPM, 0.5 for respaced sampling
    style: str | None = None
    batched_guidance: bool = True  # False: separate conditional and unconditional passes (the paper's code)
    # s acts on the steps with t < guidance_limit * T; the noisier ones take the conditional
    # prediction alone. There the unconditional prediction no longer follows x_t (measured: it
    # leaves bilabials 2-3.6 mm open from t = 850 up, where the conditional one shuts them), so
    # mixing it in shrinks the articulation more than it varies it (docs/default-model.md, "Guidance s and its limit").
    # 1.0: every step, as the paper.
    guidance_limit: float = 0.8
    # Frames over which generated face motion eases into known entries (keys, range borders)
    # at every step (engine.generation.key_easing), and head motion is blended at range borders; 0: off.
    seam_blend: int = 8


def validate_settings(settings: SampleSettings) -> None:
    """Out-of-range settings as one sentence, before any work starts."""
    if settings.steps is not None and not (1 <= settings.steps <= MAX_STEPS):
        raise UserError(f"Sampling steps must be between 1 and {MAX_STEPS}.")
    low, high = GUIDANCE_RANGE
    if not (low <= settings.guidance <= high) or not (low <= settings.head_guidance <= high):
        raise UserError("The guidance scale s must be between 0 and 10.")
    if not (0.0 < settings.guidance_limit <= 1.0):
        raise UserError("The guidance limit must be above 0 and at most 1 (1: guidance on every step).")
    if not (1 <= settings.takes <= MAX_TAKES):
        raise UserError(f"The number of takes must be between 1 and {MAX_TAKES}.")
    if not (0 <= settings.seed and settings.seed + settings.takes - 1 <= MAX_SEED):
        highest = ("" if settings.takes == 1 else
                   f" (with {settings.takes} takes at most {MAX_SEED + 1 - settings.takes}: take k uses seed + k)")
        raise UserError(f"The seed must be between 0 and {MAX_SEED}{highest}.")


def card_sampler(card: dict) -> dict:
    """The model card's sampler block (steps, eta, guidance and its limit), the engine's defaults
    where the card is silent."""
    engine = SampleSettings()
    given = card.get("sampler", {})
    return {name: given.get(name, getattr(engine, name)) for name in ("steps", "eta", "guidance", "guidance_limit")}
