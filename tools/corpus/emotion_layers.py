"""Emotion layers on top of an utterance's speech targets: brows, lids, cheeks, mouth corners,
jaw energy, head posture and head motion energy, while the lips keep their speech shapes.

Which action units an emotion shows, and which ARKit shapes show each unit, is
engine.core.emotion's (the EMFACS prototypes, cited there). This module holds only how strongly
each unit shows at intensity 1 (an ARKit weight; FACS intensity C-D, a clear expression that
still lets speech through), and the head and jaw terms:

- Head posture and motion (how much it moves: engine.core.emotion.HEAD_ENERGY): sadness lowers
  the head and moves it less, anger and joy move it more, surprise and fear draw it back. These
  directions follow observations of body and head movement in portrayed emotions (Wallbott, H. G. (1998), "Bodily expression of emotion", European
  Journal of Social Psychology 28(6):879-896) and of head motion in emotional speech (Busso, C.,
  Deng, Z., Grimm, M., Neumann, U. & Narayanan, S. (2007), "Rigid head motion in expressive speech
  animation: analysis and synthesis", IEEE Trans. Audio, Speech and Language Processing
  15(3):1075-1086); the magnitudes here are this project's choice.
- Jaw energy scales the speech jaw's excursion (and mouthClose with it, so a sealed closure
  stays sealed): more for the aroused emotions (anger, joy, surprise), less for sadness.

Emotion is linear in its conditioning vector (engine.core.emotion.emotion_features), so a
curve that fades from one emotion into another blends their layers.

The lips keep their speech shapes: on the frames of bilabial closures (P, B, M) and open vowels
(AA AE AH AO AW AY) the emotion's offsets on channels that move the lip gap (jaw drop, lip
tightener, lower lip depressor) fade to nothing, and jaw energy is 1 on closures; corner
shapes (smile, frown, stretch) give way to lip rounding as the speaker's smile does.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from engine.core.channels import ARKIT_EXPRESSIVE_CHANNELS
from engine.core.emotion import (AU_SHAPES, EMOTION_DIM, EXPRESSED, NEUTRAL, PROTOTYPES, emotion_features, emotion_gain,
                                 head_energy)
from engine.research.metrics import phone_frames
from engine.speech.phonemes import BILABIALS, OPEN_VOWELS

# Weight of each prototype AU's shapes at intensity 1 (keys: exactly the prototype's AUs).
AU_WEIGHTS: dict[str, dict[int, float]] = {
    "happy": {6: 0.55, 12: 0.55},
    "sad": {1: 0.55, 4: 0.25, 15: 0.5},
    "angry": {4: 0.7, 5: 0.3, 7: 0.45, 23: 0.35},
    "surprised": {1: 0.6, 2: 0.65, 5: 0.6, 26: 0.12},
    "disgusted": {9: 0.6, 15: 0.35, 16: 0.25},
    "afraid": {1: 0.5, 2: 0.4, 4: 0.25, 5: 0.55, 7: 0.2, 20: 0.45, 26: 0.08},
}
JAW_ENERGY = {"happy": 1.15, "sad": 0.8, "angry": 1.25, "surprised": 1.15, "disgusted": 0.9, "afraid": 0.9}
# Head: degrees added to (pitch: + chin down, yaw, roll).
HEAD_POSTURE_DEG = {"happy": (-1.5, 0.0, 1.0), "sad": (5.0, 0.0, 0.0), "angry": (2.5, 0.0, 0.0),
                    "surprised": (-3.0, 0.0, 0.0), "disgusted": (-1.0, 2.0, 0.0), "afraid": (-2.0, 0.0, 0.0)}

# Shapes that move the inner-lip gap (the demo head's lip markers): their emotion offsets stay
# off closures and open vowels.
LIP_GAP_SHAPES = ("jawOpen", "mouthClose", "mouthPress_L", "mouthPress_R", "mouthLowerDown_L", "mouthLowerDown_R")
CORNER_SHAPES = ("mouthSmile_L", "mouthSmile_R", "mouthStretch_L", "mouthStretch_R", "mouthFrown_L", "mouthFrown_R")


def _check_weights() -> None:
    for emotion in EXPRESSED:
        if set(AU_WEIGHTS[emotion]) != set(PROTOTYPES[emotion]):
            raise AssertionError(f"{emotion}: AU weights {sorted(AU_WEIGHTS[emotion])} "
                                 f"are not its prototype's {sorted(PROTOTYPES[emotion])}")


_check_weights()


def offset_matrix(channels=ARKIT_EXPRESSIVE_CHANNELS) -> np.ndarray:
    """(EMOTION_DIM, F): each emotion's channel offsets at intensity 1 (last row, 'given': 0)."""
    out = np.zeros((EMOTION_DIM, len(channels)), np.float32)
    index = {c: i for i, c in enumerate(channels)}
    for row, emotion in enumerate(EXPRESSED):
        for au, weight in AU_WEIGHTS[emotion].items():
            for shape in AU_SHAPES[au]:
                out[row, index[shape]] += weight
    return out


def phone_mask(phones, labels, n_frames: int, fps: float, sigma_frames: float = 1.0) -> np.ndarray:
    """(T,) 1 on the frames of phones in `labels`, fading over about a frame either side."""
    mask = np.zeros(n_frames, np.float32)
    for label, start, end in phones:
        if label.upper().rstrip("012") in labels:
            mask[phone_frames(start, end, fps, n_frames)] = 1.0
    return np.maximum(mask, np.clip(gaussian_filter1d(mask, sigma_frames) * 2.0, 0.0, 1.0))


def apply_emotion(face: np.ndarray, head: np.ndarray, phones, features: np.ndarray, fps: float,
                  speech_channels, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(face (T, len(ARKIT_EXPRESSIVE_CHANNELS)), head (T, 3)) with the emotion of `features`
    ((T, EMOTION_DIM)) layered on the speech face (channels `speech_channels`) and head."""
    n = face.shape[0]
    channels = ARKIT_EXPRESSIVE_CHANNELS
    index = {c: i for i, c in enumerate(channels)}
    out = np.zeros((n, len(channels)), np.float32)
    for j, name in enumerate(speech_channels):
        out[:, index[name]] = face[:, j]
    closure = phone_mask(phones, BILABIALS, n, fps)
    lips = np.maximum(closure, phone_mask(phones, OPEN_VOWELS, n, fps))
    # Jaw energy: jawOpen and mouthClose scaled together about the rest jaw, closures untouched.
    gain = emotion_gain(JAW_ENERGY, features)
    gain = 1.0 + (gain - 1.0) * (1.0 - closure)
    jaw, close = index["jawOpen"], index["mouthClose"]
    rest = float(np.percentile(out[:, jaw], 5))
    out[:, jaw] = rest + (out[:, jaw] - rest) * gain
    out[:, close] = out[:, close] * gain
    # The expression: the speaker shows each AU a little more or less strongly than another.
    offsets = offset_matrix(channels) * rng.uniform(0.85, 1.15, (1, len(channels))).astype(np.float32)
    layer = features @ offsets
    for name in LIP_GAP_SHAPES:
        layer[:, index[name]] *= 1.0 - lips
    rounding = np.clip(out[:, index["mouthPucker"]] + out[:, index["mouthFunnel"]], 0.0, 1.0)
    for name in CORNER_SHAPES:
        layer[:, index[name]] *= 1.0 - rounding
    out = np.clip(out + layer, 0.0, 1.0)
    # Head: motion about the clip's mean pose scaled, then the posture added.
    energy = head_energy(features)
    posture = features @ np.deg2rad(np.array([HEAD_POSTURE_DEG[e] for e in EXPRESSED] + [(0.0, 0.0, 0.0)],
                                             np.float32))
    mean = head.mean(axis=0, keepdims=True)
    head_out = mean + (head - mean) * energy[:, None] + posture
    return out.astype(np.float32), head_out.astype(np.float32)


def _drift(n: int, fps: float, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """Slow wandering of an intensity: two sinusoids of 0.05-0.25 Hz with random phases."""
    times = np.arange(n) / fps
    freqs, phases = rng.uniform(0.05, 0.25, 2), rng.uniform(0, 2 * np.pi, 2)
    return amplitude * 0.5 * np.sin(2 * np.pi * freqs[:, None] * times + phases[:, None]).sum(0)


NEUTRAL_SHARE = 0.25  # utterances spoken without emotion
SWITCH_SHARE = 0.25  # of the emotional ones: a second emotion takes over part-way


def emotion_curve(n: int, fps: float, rng: np.random.Generator) -> tuple[list[str], np.ndarray]:
    """Per frame an emotion name and intensity for one utterance: neutral, or one emotion at a
    level of 0.35-1 that drifts slowly, sometimes fading into a second emotion part-way."""
    if rng.random() < NEUTRAL_SHARE:
        return [NEUTRAL] * n, np.zeros(n, np.float32)
    first = EXPRESSED[int(rng.integers(len(EXPRESSED)))]
    level = rng.uniform(0.35, 1.0)
    intensity = np.clip(level + _drift(n, fps, 0.15, rng), 0.0, 1.0)
    names = [first] * n
    if n > 3 * fps and rng.random() < SWITCH_SHARE:
        second = EXPRESSED[int(rng.integers(len(EXPRESSED)))]
        switch = int(rng.uniform(0.35, 0.65) * n)
        fade = int(rng.uniform(0.3, 0.8) * fps)
        second_level = np.clip(rng.uniform(0.35, 1.0) + _drift(n, fps, 0.15, rng), 0.0, 1.0)
        frames = np.arange(n)
        # Down to 0 over `fade` frames before the switch, up from 0 after it: the layers cross-fade.
        down = np.clip((switch - frames) / max(fade, 1), 0.0, 1.0)
        up = np.clip((frames - switch) / max(fade, 1), 0.0, 1.0)
        intensity = np.where(frames < switch, intensity * down, second_level * up)
        names = [first if f < switch else second for f in frames]
    return names, intensity.astype(np.float32)


def emotional_utterance(face, head, phones, fps, speech_channels, rng):
    """(face, head, names, intensity, features) of one utterance with a drawn emotion curve."""
    names, intensity = emotion_curve(face.shape[0], fps, rng)
    features = emotion_features(names, intensity)
    face, head = apply_emotion(face, head, phones, features, fps, speech_channels, rng)
    return face, head, names, intensity, features
