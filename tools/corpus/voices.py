"""The voices of the corpus and the speaking style each one gets.

A voice is one TTS engine with one voice setting; it is also the speaker identity of its
utterances: its SpeakerStyle (how wide it opens, how much it smiles, how it moves its head) is
drawn once from a seed and the voice id, so every utterance of a voice moves alike.
"""
from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Voice:
    id: str  # "engine/name", also the speaker id
    engine: str  # flite | festival | espeak | piper
    name: str  # the engine's own voice name
    weight: float  # share of the training utterances, relative to the other voices
    heldout: bool = False


VOICES: tuple[Voice, ...] = (
    Voice("flite/slt", "flite", "slt", 1.2),
    Voice("flite/rms", "flite", "rms", 1.2),
    Voice("flite/kal16", "flite", "kal16", 0.9),
    Voice("flite/awb", "flite", "awb", 0.0, heldout=True),
    Voice("festival/slt_hts", "festival", "cmu_us_slt_arctic_hts", 1.5),
    Voice("festival/kal", "festival", "kal_diphone", 0.9),
    Voice("festival/ked", "festival", "ked_diphone", 0.9),
    Voice("espeak/en-us+m1", "espeak", "en-us+m1", 0.45),
    Voice("espeak/en-us+f2", "espeak", "en-us+f2", 0.45),
    Voice("espeak/en+m3", "espeak", "en+m3", 0.45),
    Voice("espeak/en-GB-x-rp+f4", "espeak", "en-GB-x-rp+f4", 0.45),
    Voice("espeak/en-GB-scotland+m2", "espeak", "en-GB-scotland+m2", 0.45),
    Voice("espeak/en-029+m4", "espeak", "en-029+m4", 0.45),
    Voice("espeak/en-us+f5", "espeak", "en-us+f5", 0.45),
    Voice("espeak/en+m7", "espeak", "en+m7", 0.45),
    Voice("piper/joe", "piper", "en_US-joe-medium", 1.0),
)


def voice_by_id(voice_id: str) -> Voice:
    for voice in VOICES:
        if voice.id == voice_id:
            return voice
    raise KeyError(voice_id)


@dataclass(frozen=True)
class SpeakerStyle:
    openness: float  # scales jaw opening
    articulation: float  # scales lip shapes; low values also widen coarticulation
    smile_bias: float  # added to mouthSmile at rest and in speech
    asymmetry: float  # left = value * (1 + a), right = value * (1 - a)
    brow_activity: float  # amplitude of brow raises on accents
    blink_interval_s: float  # mean time between blinks
    nod_deg: float  # nod amplitude on accents
    tilt_deg: float  # head tilt (roll) amplitude on accents
    drift_deg: float  # slow head drift amplitude
    tilt_bias_deg: float  # constant head roll

    def to_json(self) -> dict:
        return {k: round(float(v), 4) for k, v in asdict(self).items()}


def speaker_style(voice_id: str, seed: int) -> SpeakerStyle:
    """The style of a speaker: deterministic in (voice_id, seed)."""
    digest = hashlib.sha256(f"{seed}:{voice_id}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    return SpeakerStyle(
        openness=rng.uniform(0.8, 1.2),
        articulation=rng.uniform(0.8, 1.15),
        smile_bias=rng.uniform(0.0, 0.15),
        asymmetry=rng.uniform(-0.06, 0.06),
        brow_activity=rng.uniform(0.4, 1.0),
        blink_interval_s=rng.uniform(2.5, 4.5),
        nod_deg=rng.uniform(1.0, 3.0),
        tilt_deg=rng.uniform(0.5, 2.0),
        drift_deg=rng.uniform(0.8, 2.5),
        tilt_bias_deg=rng.uniform(-2.0, 2.0),
    )
