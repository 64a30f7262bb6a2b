"""Emotions and their intensity: the names, the facial action units each one shows, how much
each moves the head, and the per-frame conditioning vector a model with an emotion input reads.
Torch-free: Blender reads the names at start-up for its Emotion menu.

The action units (AUs) per emotion are the prototypes of the Facial Action Coding System's
emotion interpretation (EMFACS): Ekman, P., Friesen, W. V. & Hager, J. C. (2002), *Facial Action
Coding System: The Manual* (Research Nexus), and Friesen, W. V. & Ekman, P. (1983), *EMFACS-7:
Emotional Facial Action Coding System* (unpublished manual, UCSF): happiness 6+12, sadness 1+4+15, surprise 1+2+5+26, fear 1+2+4+5+7+20+26, anger 4+5+7+23,
disgust 9+15+16. Each AU maps to the ARKit blend shapes that show it (Apple's ARFaceAnchor
documentation describes each shape; the pairs below follow those descriptions).

An emotion curve is, per frame, one emotion name and an intensity in [0, 1]. The model reads it
as EMOTION_DIM values per frame: one column per emotion other than neutral holding its intensity,
and a last column that is 1 where an emotion is given (neutral included) and 0 where it is left
to the model (condition dropout in training: the unconditional prediction, classifier-free).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import UserError

NEUTRAL = "neutral"
EMOTIONS: tuple[str, ...] = (NEUTRAL, "happy", "sad", "angry", "surprised", "disgusted", "afraid")
# The emotions a conditioning vector has a column for (neutral is all of them at 0).
EXPRESSED: tuple[str, ...] = EMOTIONS[1:]
EMOTION_DIM = len(EXPRESSED) + 1
INTENSITY_RANGE = (0.0, 1.0)
DEFAULT_EMOTION = NEUTRAL
DEFAULT_INTENSITY = 1.0

ACTION_UNITS: dict[int, str] = {
    1: "inner brow raiser",
    2: "outer brow raiser",
    4: "brow lowerer",
    5: "upper lid raiser",
    6: "cheek raiser",
    7: "lid tightener",
    9: "nose wrinkler",
    12: "lip corner puller",
    15: "lip corner depressor",
    16: "lower lip depressor",
    20: "lip stretcher",
    23: "lip tightener",
    26: "jaw drop",
}

PROTOTYPES: dict[str, tuple[int, ...]] = {
    NEUTRAL: (),
    "happy": (6, 12),
    "sad": (1, 4, 15),
    "angry": (4, 5, 7, 23),
    "surprised": (1, 2, 5, 26),
    "disgusted": (9, 15, 16),
    "afraid": (1, 2, 4, 5, 7, 20, 26),
}

# The ARKit shapes (left/right named as the engine's channels) that show each AU. AU 23 (lip
# tightener, a narrowing of the red of the lips) has no ARKit shape of its own: mouthPress, which
# presses the lips together, is the nearest. AU 26 is the jaw, which speech also drives.
AU_SHAPES: dict[int, tuple[str, ...]] = {
    1: ("browInnerUp",),
    2: ("browOuterUp_L", "browOuterUp_R"),
    4: ("browDown_L", "browDown_R"),
    5: ("eyeWide_L", "eyeWide_R"),
    6: ("cheekSquint_L", "cheekSquint_R"),
    7: ("eyeSquint_L", "eyeSquint_R"),
    9: ("noseSneer_L", "noseSneer_R"),
    12: ("mouthSmile_L", "mouthSmile_R"),
    15: ("mouthFrown_L", "mouthFrown_R"),
    16: ("mouthLowerDown_L", "mouthLowerDown_R"),
    20: ("mouthStretch_L", "mouthStretch_R"),
    23: ("mouthPress_L", "mouthPress_R"),
    26: ("jawOpen",),
}


# How much the head moves about its mean pose under each emotion at intensity 1, against neutral
# speech: sadness less, anger and joy more (the directions of Wallbott, H. G. (1998), "Bodily
# expression of emotion", European Journal of Social Psychology 28(6):879-896, and of Busso, C.,
# Deng, Z., Grimm, M., Neumann, U. & Narayanan, S. (2007), "Rigid head motion in expressive speech
# animation: analysis and synthesis", IEEE Trans. Audio, Speech and Language Processing
# 15(3):1075-1086; the magnitudes are this project's choice). The emotion corpus scales its head
# motion by it, and the sampler holds a take's head to it (engine.generation.head_energy).
HEAD_ENERGY: dict[str, float] = {"happy": 1.3, "sad": 0.55, "angry": 1.35, "surprised": 1.2, "disgusted": 0.9,
                                 "afraid": 0.85}


def emotion_gain(table: dict[str, float], features: np.ndarray) -> np.ndarray:
    """(T,) a per-emotion gain (`table`: its value at intensity 1) per frame of (T, EMOTION_DIM)
    conditioning values: 1 for neutral, linear in the intensities, as the corpus's layers are."""
    gains = np.array([table[e] - 1.0 for e in EXPRESSED] + [0.0], np.float32)
    return (1.0 + np.asarray(features, np.float32) @ gains).astype(np.float32)


def head_energy(features: np.ndarray) -> np.ndarray:
    """(T,) the head's motion gain per frame (HEAD_ENERGY)."""
    return emotion_gain(HEAD_ENERGY, features)


def emotion_shapes(emotion: str) -> tuple[str, ...]:
    """The ARKit shapes an emotion's prototype AUs raise, in AU order."""
    return tuple(shape for au in PROTOTYPES[emotion] for shape in AU_SHAPES[au])


def check_emotion(emotion: str, intensity: float) -> None:
    """One sentence for an unknown emotion or an intensity outside [0, 1]."""
    if emotion not in EMOTIONS:
        raise UserError(f"Unknown emotion {emotion!r}: choose one of {', '.join(EMOTIONS)}.")
    low, high = INTENSITY_RANGE
    if not (np.isfinite(intensity) and low <= intensity <= high):
        raise UserError(f"The emotion intensity must be between {low:g} and {high:g}.")


@dataclass
class EmotionCurve:
    """Per frame (of whatever grid the caller uses) an emotion name and its intensity."""

    names: tuple[str, ...]
    intensity: np.ndarray  # (T,) float

    @classmethod
    def constant(cls, emotion: str, intensity: float, n_frames: int) -> "EmotionCurve":
        check_emotion(emotion, intensity)
        return cls((emotion,) * n_frames, np.full(n_frames, float(intensity), np.float32))

    def __post_init__(self):
        self.intensity = np.asarray(self.intensity, np.float32).reshape(-1)
        self.names = tuple(self.names)
        if len(self.names) != self.intensity.shape[0]:
            raise UserError("The emotion curve must give a name and an intensity for every frame.")
        for name in set(self.names):
            check_emotion(name, 0.0)
        low, high = INTENSITY_RANGE
        if not (np.isfinite(self.intensity).all() and (self.intensity >= low).all() and (self.intensity <= high).all()):
            raise UserError(f"The emotion intensity must be between {low:g} and {high:g} on every frame.")

    @property
    def n_frames(self) -> int:
        return len(self.names)

    def is_neutral(self) -> bool:
        return all(n == NEUTRAL for n, i in zip(self.names, self.intensity) if i > 0)

    def summary(self) -> str:
        """'happy 0.8' for a constant curve; 'happy 0.5-1, angry 1' for a keyed one."""
        parts = []
        for name in dict.fromkeys(self.names):
            levels = self.intensity[[i for i, n in enumerate(self.names) if n == name]]
            low, high = float(levels.min()), float(levels.max())
            parts.append(f"{name} {low:.2g}" if high - low < 1e-3 else f"{name} {low:.2g}-{high:.2g}")
        return ", ".join(parts)

    def features(self) -> np.ndarray:
        """(T, EMOTION_DIM) conditioning values (see the module's description)."""
        return emotion_features(self.names, self.intensity)


def emotion_features(names, intensity) -> np.ndarray:
    """(T, EMOTION_DIM): each frame's intensity in its emotion's column, 1 in the last column."""
    intensity = np.asarray(intensity, np.float32).reshape(-1)
    out = np.zeros((intensity.shape[0], EMOTION_DIM), np.float32)
    out[:, -1] = 1.0
    for i, name in enumerate(names):
        if name != NEUTRAL:
            out[i, EXPRESSED.index(name)] = intensity[i]
    return out


def unspecified(n_frames: int) -> np.ndarray:
    """(T, EMOTION_DIM) zeros: no emotion given, what condition dropout trains."""
    return np.zeros((n_frames, EMOTION_DIM), np.float32)


def curve_from_keys(keys, n_frames: int) -> EmotionCurve:
    """An emotion curve from keys [(frame, emotion, intensity), ...] on frames 0..n_frames-1, as
    Blender plays keyed Emotion and Intensity settings: the emotion holds from its key to the
    next one, the intensity runs linearly between keys; both hold before the first and after the
    last key."""
    keys = sorted((float(f), str(e), float(i)) for f, e, i in keys)
    if not keys:
        raise UserError("An emotion curve needs at least one key.")
    for _, name, level in keys:
        check_emotion(name, level)
    frames = np.arange(n_frames, dtype=np.float64)
    key_frames = np.array([k[0] for k in keys])
    intensity = np.interp(frames, key_frames, [k[2] for k in keys])
    index = np.clip(np.searchsorted(key_frames, frames, side="right") - 1, 0, len(keys) - 1)
    return EmotionCurve(tuple(keys[i][1] for i in index), intensity)


def read_curve_file(path, n_frames: int) -> EmotionCurve:
    """--emotion-curve: a JSON list of {"frame": F, "emotion": NAME, "intensity": X} keys."""
    import json

    try:
        keys = json.loads(open(path, encoding="utf-8").read())
        triples = [(k["frame"], k["emotion"], k.get("intensity", DEFAULT_INTENSITY)) for k in keys]
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError):
        raise UserError(f"The emotion curve {path} must be a JSON list of "
                        '{"frame": F, "emotion": NAME, "intensity": X} keys.') from None
    return curve_from_keys(triples, n_frames)


# On a command line (`python -m engine generate` and `blender --command threediface generate`).
FLAGS = {"emotion": "--emotion", "emotion_intensity": "--emotion-intensity"}


def add_emotion_arguments(parser, *, defaults: bool) -> None:
    """--emotion and --emotion-intensity on an argparse parser; `defaults` False leaves a flag not
    given out of the parsed namespace (the batch command then keeps the .blend's setting)."""
    import argparse

    low, high = INTENSITY_RANGE
    parser.add_argument("--emotion", choices=EMOTIONS, default=DEFAULT_EMOTION if defaults else argparse.SUPPRESS,
                        help=f"the take's emotion (a model with emotions only; default {DEFAULT_EMOTION})")
    parser.add_argument("--emotion-intensity", type=float, dest="emotion_intensity",
                        default=DEFAULT_INTENSITY if defaults else argparse.SUPPRESS,
                        help=f"how strongly it shows ({low:g} to {high:g}, default {DEFAULT_INTENSITY:g})")
