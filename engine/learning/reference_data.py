"""Reference recordings of one speaker for personalisation: reading them and cutting them by time.

A pairs folder holds takes of one speaker, each an audio file and a motion file with the same
name (other files are ignored):

    NAME.wav (or .flac, .ogg, .mp3)  speech; frame 0 of the motion plays at its first sample
    NAME.npz | NAME.json | NAME.csv  motion in engine/command_line/export.py's formats, i.e. what
                                     `python -m engine generate --out` writes and what a take
                                     exported from Blender looks like:
      .npz   face (T, F) or (K, T, F) (the first take is used), face_channels (F,), fps
      .json  {"fps", "face_channels", "takes": [{"face": [[...], ...]}, ...]} (the first take)
      .csv   header frame,time_s,<face channels>[,<head channels>]; the fps comes from time_s
The face channels are matched by name to the model's (their order may differ, extra columns are
ignored, a missing one is an error); any frame rate is resampled to the model's 30 fps. Head
channels may be present but are not learnt: personalisation adapts the face model only.

Reference clips are cut by time (`split_by_seconds`): the time line of the clips in name order is
cut at exact seconds, a clip that straddles a cut is split there (audio and motion alike).
The paper's protocol (VOCASET/Imitator subjects, sec. 5) is 60 s train, 30 s val, 30 s test.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..core.channels import ChannelLayout
from ..core.errors import UserError
from ..core.safe_npz import load_npz
from ..core.safe_paths import regular_file
from ..core.timing import MODEL_FPS, frames_for_duration, resample_frames
from ..speech.audio import MAX_AUDIO_SECONDS, SAMPLE_RATE, load_audio
from .training import Clip

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")
MOTION_SUFFIXES = (".npz", ".json", ".csv")
PROTOCOLS = {"vocaset": (60.0, 30.0, 30.0)}  # train, val, test seconds
_MAX_TAIL_S = 0.5  # motion may outlast its audio by this much (a trailing frame or two)
# What a motion file may make us read: a take's face is (frames, channels) numbers; 30 minutes at
# 60 fps of FLAME's 15,069 vertex channels as float32 is 6 GiB, of 103 FLAME channels 45 MiB.
MAX_MOTION_FILE_BYTES = 1 << 30
MIN_MOTION_FPS = 1.0
MAX_MOTION_FPS = 1000.0


def _motion_npz(path: Path) -> tuple[float, list[str], np.ndarray]:
    data = load_npz(path, "motion file", MAX_MOTION_FILE_BYTES, MAX_MOTION_FILE_BYTES)
    try:
        face, names, fps = data["face"], [str(c) for c in data["face_channels"]], float(data["fps"])
    except (KeyError, ValueError, TypeError) as error:
        raise UserError(f"{path.name} is not a motion .npz (it needs face, face_channels and fps).") from error
    return fps, names, face[0] if face.ndim == 3 else face


def _motion_json(path: Path) -> tuple[float, list[str], np.ndarray]:
    try:
        doc = json.loads(path.read_text())
        return float(doc["fps"]), [str(c) for c in doc["face_channels"]], np.asarray(doc["takes"][0]["face"], np.float64)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, IndexError, TypeError, ValueError) as error:
        raise UserError(f"{path.name} is not a motion .json (it needs fps, face_channels and takes).") from error


def _motion_csv(path: Path, layout: ChannelLayout) -> tuple[float, list[str], np.ndarray]:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        header, values = rows[0], np.asarray(rows[1:], np.float64)
    except (OSError, UnicodeDecodeError, IndexError, ValueError) as error:
        raise UserError(f"{path.name} is not a motion .csv (a header row, then one row of numbers per frame).") from error
    if "time_s" not in header or values.ndim != 2 or values.shape[0] < 2:
        raise UserError(f"{path.name} needs a time_s column and at least two frames.")
    times = values[:, header.index("time_s")]
    span = times[-1] - times[0]
    if not span > 0:
        raise UserError(f"The time_s column of {path.name} does not increase.")
    names = [h for h in header if h not in ("frame", "time_s") and h not in layout.head]
    face = values[:, [header.index(n) for n in names]]
    return (len(times) - 1) / span, names, face


def read_motion_file(path: Path, layout: ChannelLayout) -> np.ndarray:
    """The face of a motion file as (T, F) in `layout`'s channel order on the 30 fps model grid."""
    suffix = path.suffix.lower()
    regular_file(path, "motion file", MAX_MOTION_FILE_BYTES)
    fps, names, face = (_motion_npz(path) if suffix == ".npz" else _motion_json(path) if suffix == ".json"
                        else _motion_csv(path, layout))
    face = np.asarray(face, np.float64)
    if face.ndim != 2 or face.shape[1] != len(names) or face.shape[0] < 1:
        raise UserError(f"The face values in {path.name} do not match its list of face channels.")
    if not (fps > 0 and np.isfinite(fps)):
        raise UserError(f"{path.name} has no valid frame rate.")
    # The resampled frames are allocated from T / fps seconds: bound both before that.
    if not MIN_MOTION_FPS <= fps <= MAX_MOTION_FPS:
        raise UserError(f"{path.name} has a frame rate of {fps:.4g} fps, outside {MIN_MOTION_FPS:g} to {MAX_MOTION_FPS:g}.")
    if face.shape[0] / fps > MAX_AUDIO_SECONDS:
        raise UserError(f"{path.name} lasts {face.shape[0] / fps / 60:.4g} minutes, longer than the longest audio "
                        f"({MAX_AUDIO_SECONDS / 60:.4g} minutes).")
    missing = [c for c in layout.face if c not in names]
    if missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise UserError(f"The face channels in {path.name} do not match the model's: {shown} missing.")
    face = face[:, [names.index(c) for c in layout.face]]
    if not np.isfinite(face).all():
        raise UserError(f"{path.name} holds values that are not finite numbers.")
    # T frames at fps span T / fps seconds, as frames of the same duration at 30 fps do.
    return resample_frames(face.astype(np.float32), fps, MODEL_FPS, frames_for_duration(face.shape[0] / fps, MODEL_FPS))


def clip_from_arrays(samples: np.ndarray, face: np.ndarray, name: str) -> Clip:
    """A reference clip: audio at 16 kHz, face on the 30 fps grid; the motion must not outlast the audio."""
    audio_s, motion_s = samples.shape[0] / SAMPLE_RATE, (face.shape[0] - 1) / MODEL_FPS
    if motion_s > audio_s + _MAX_TAIL_S:
        raise UserError(f"The motion of {name} lasts {motion_s:.1f} s but its audio only {audio_s:.1f} s.")
    return Clip(np.asarray(samples, np.float32), np.asarray(face, np.float32),
                np.zeros((face.shape[0], 3), np.float32), 0)


def read_pairs(folder: str | Path, layout: ChannelLayout) -> tuple[list[Clip], list[str]]:
    """The (audio, motion) pairs of a folder in name order, and their names."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"The reference folder {folder} does not exist.")
    clips, names = [], []
    for motion in sorted(p for p in folder.iterdir() if p.suffix.lower() in MOTION_SUFFIXES):
        audio = next((motion.with_suffix(s) for s in AUDIO_SUFFIXES if motion.with_suffix(s).is_file()), None)
        if audio is None:
            continue
        clips.append(clip_from_arrays(load_audio(audio), read_motion_file(motion, layout), motion.stem))
        names.append(motion.stem)
    if not clips:
        raise UserError(f"{folder} holds no (audio, motion) pairs: NAME.wav with NAME.npz, NAME.json or NAME.csv.")
    return clips, names


def _cut(clip: Clip, first: int, stop: int) -> Clip:
    a, b = round(first * SAMPLE_RATE / MODEL_FPS), round(stop * SAMPLE_RATE / MODEL_FPS)
    return Clip(clip.samples[a:b], clip.face[first:stop], clip.head[first:stop], clip.style)


def split_by_seconds(clips: list[Clip], seconds: list[float]) -> list[list[Clip]]:
    """Consecutive parts of the clips' time line, part i lasting seconds[i] (the last part may be
    shorter when the clips run out). Frames are cut on the 30 fps grid."""
    bounds = np.cumsum([round(s * MODEL_FPS) for s in seconds])
    parts: list[list[Clip]] = [[] for _ in seconds]
    offset = 0
    for clip in clips:
        for i, stop in enumerate(bounds):
            start = 0 if i == 0 else bounds[i - 1]
            lo, hi = max(start, offset), min(stop, offset + clip.n_frames)
            if hi - lo >= 2:  # a sliver of one frame teaches nothing
                parts[i].append(_cut(clip, lo - offset, hi - offset))
        offset += clip.n_frames
    return parts


DEFAULT_VAL_FRACTION = 0.2  # the last fifth of a reference is held out for early stopping


def split_held_out(clips: list[Clip], val_fraction: float) -> tuple[list[Clip], list[Clip]]:
    """(train, val): the last `val_fraction` of the reference's time is held out for early stopping."""
    if not 0.0 < val_fraction < 1.0:
        raise UserError("The held-out share of the reference must be between 0 and 1.")
    total = sum(c.n_frames for c in clips) / MODEL_FPS
    train, val = split_by_seconds(clips, [total * (1.0 - val_fraction), total])
    return train, val


def protocol_split(clips: list[Clip], protocol: str) -> tuple[list[Clip], list[Clip], list[Clip]]:
    """(train, val, test) of a named protocol; a reference shorter than it needs is an error."""
    if protocol not in PROTOCOLS:
        raise UserError(f"Unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}.")
    seconds = PROTOCOLS[protocol]
    total = sum(c.n_frames for c in clips) / MODEL_FPS
    if total < sum(seconds) - 1.0 / MODEL_FPS:
        raise UserError(f"The {protocol} protocol needs {sum(seconds):.0f} s of reference "
                        f"({' / '.join(f'{s:.0f}' for s in seconds)} s train / val / test); there are {total:.1f} s.")
    train, val, test = split_by_seconds(clips, list(seconds))
    return train, val, test
