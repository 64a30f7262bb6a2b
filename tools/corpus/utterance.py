"""One corpus utterance: from synthesised audio and phones to the arrays stored in its .npz."""
from __future__ import annotations

import json

import numpy as np

from engine.core.channels import ARKIT_SPEECH_CHANNELS, HEAD_CHANNELS
from engine.speech.phonemes import SILENCE

from . import natural_motion, prosody
from .synthesis import Synthesis
from .targets import speech_face
from .voices import SpeakerStyle

FPS = 30.0
FORMAT_VERSION = 1


def animate(synthesis: Synthesis, text: str, style: SpeakerStyle, rng: np.random.Generator):
    """(face (T, 24), head (T, 3)) for a synthesised utterance at FPS."""
    audio, sr = synthesis.audio, synthesis.sample_rate
    n_frames = prosody.frame_count(len(audio), sr, FPS)
    level = prosody.loudness_db(audio, sr, FPS, n_frames)
    f0 = prosody.pitch_hz(audio, sr, FPS, n_frames)
    accent_frames, accent_strength = prosody.accents(level, f0, synthesis.phones, FPS)
    releases = prosody.plosive_releases(synthesis.phones, audio, sr)
    speech = speech_face(synthesis.phones, n_frames, FPS, prosody.relative_loudness(level), style, releases)
    extras = natural_motion.face_extras(n_frames, FPS, accent_frames, accent_strength,
                                        text.rstrip().endswith("?"), style, rng)
    # speech_face leaves brows and blinks at 0 and face_extras fills only those
    face = np.clip(speech + extras, 0.0, 1.0).astype(np.float32)
    pauses = [(p.start, p.end) for p in synthesis.phones[1:-1] if p.label == SILENCE and p.end - p.start > 0.15]
    head = natural_motion.head_motion(n_frames, FPS, accent_frames, accent_strength, pauses, style, rng)
    return face, head


def record_arrays(synthesis: Synthesis, face: np.ndarray, head: np.ndarray, text: str,
                  voice_id: str, split: str, style: SpeakerStyle, meta: dict) -> dict[str, np.ndarray]:
    """Everything one .npz holds (see tools/corpus/README.md for the schema)."""
    audio = np.clip(np.round(synthesis.audio * 32767.0), -32768, 32767).astype(np.int16)
    phones = synthesis.phones
    return {
        "format_version": np.int32(FORMAT_VERSION),
        "audio": audio,
        "sample_rate": np.int32(synthesis.sample_rate),
        "fps": np.float32(FPS),
        "face": face.astype(np.float32),
        "head": head.astype(np.float32),
        "face_channels": np.array(ARKIT_SPEECH_CHANNELS),
        "head_channels": np.array(HEAD_CHANNELS),
        "phone_labels": np.array([p.label for p in phones]),
        "phone_starts": np.array([p.start for p in phones], np.float32),
        "phone_ends": np.array([p.end for p in phones], np.float32),
        "text": np.array(text),
        "voice": np.array(voice_id),
        "split": np.array(split),
        "style_json": np.array(json.dumps(style.to_json(), sort_keys=True)),
        "meta_json": np.array(json.dumps(meta, sort_keys=True)),
    }
