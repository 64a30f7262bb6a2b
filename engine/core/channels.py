"""Channel layouts: which named values a model reads and writes.

A face layout is a list of named channels (ARKit shape-key weights, FLAME expression
coefficients plus jaw rotation, or vertex displacements); the head is always the neck
rotation as an axis-angle vector in radians.
"""
from __future__ import annotations

from dataclasses import dataclass, field

# The speech-relevant ARKit shape keys the default model drives (names exactly as ARKit spells them).
ARKIT_SPEECH_CHANNELS: tuple[str, ...] = (
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthStretch_L",
    "mouthStretch_R",
    "mouthPress_L",
    "mouthPress_R",
    "mouthRollUpper",
    "mouthRollLower",
    "mouthUpperUp_L",
    "mouthUpperUp_R",
    "mouthLowerDown_L",
    "mouthLowerDown_R",
    "mouthShrugUpper",
    "mouthShrugLower",
    "cheekPuff",
    "browInnerUp",
    "browDown_L",
    "browDown_R",
    "eyeBlink_L",
    "eyeBlink_R",
)

# The ARKit shapes emotion adds to speech (engine.core.emotion.AU_SHAPES maps action units to
# them): the shapes of the emotion prototypes' AUs that ARKIT_SPEECH_CHANNELS lacks. Other ARKit
# shapes stay out: jawForward/Left/Right, mouthLeft/Right and mouthDimple belong to no prototype
# and no speech target, so a corpus would only ever teach them 0; the eye look shapes are
# engine.generation.gaze's.
ARKIT_EMOTION_CHANNELS: tuple[str, ...] = (
    "browOuterUp_L",
    "browOuterUp_R",
    "eyeWide_L",
    "eyeWide_R",
    "eyeSquint_L",
    "eyeSquint_R",
    "cheekSquint_L",
    "cheekSquint_R",
    "noseSneer_L",
    "noseSneer_R",
    "mouthFrown_L",
    "mouthFrown_R",
)
# The tongue's one visible speech gesture, its tip between the teeth on TH and DH (tools/corpus/tongue.py).
ARKIT_TONGUE_CHANNELS: tuple[str, ...] = ("tongueOut",)
# The default model's face: speech, emotion, tongue.
ARKIT_EXPRESSIVE_CHANNELS: tuple[str, ...] = ARKIT_SPEECH_CHANNELS + ARKIT_EMOTION_CHANNELS + ARKIT_TONGUE_CHANNELS

HEAD_CHANNELS: tuple[str, ...] = ("neck_rot_x", "neck_rot_y", "neck_rot_z")

LAYOUT_KINDS = ("arkit", "flame", "vertex")


@dataclass(frozen=True)
class ChannelLayout:
    """Names and kind of a model's face channels; the head channels are fixed."""

    kind: str
    face: tuple[str, ...]
    head: tuple[str, ...] = field(default=HEAD_CHANNELS)

    def __post_init__(self):
        if self.kind not in LAYOUT_KINDS:
            raise ValueError(f"unknown channel layout kind {self.kind!r}")
        if len(set(self.face)) != len(self.face):
            raise ValueError("face channel names must be unique")

    def to_json(self) -> dict:
        return {"kind": self.kind, "face": list(self.face), "head": list(self.head)}

    @classmethod
    def from_json(cls, data: dict) -> "ChannelLayout":
        return cls(kind=data["kind"], face=tuple(data["face"]), head=tuple(data.get("head", HEAD_CHANNELS)))


ARKIT_LAYOUT = ChannelLayout("arkit", ARKIT_SPEECH_CHANNELS)
ARKIT_EXPRESSIVE_LAYOUT = ChannelLayout("arkit", ARKIT_EXPRESSIVE_CHANNELS)
