"""HDTF head poses (and FLAME expressions) for training and evaluating the head model.

Two per-sequence variants, each beside a .wav of the same name (anywhere below the folder):
- 3DiFACE's: <name>.pkl holding 'vertice' (tracked FLAME vertices, unused here) and
  'global_pose' (T x 3 axis-angle head rotation, 30 fps). Read with the restricted unpickler.
- DiffPoseTalk's: <name>.npz holding 'shape', 'exp' (T x K FLAME expression) and 'pose' (T x 6:
  global rotation, then jaw rotation) at 25 fps, resampled to 30 fps by time. Its expressions
  and jaw make the face channels of a FLAME-space face model (engine.flame.layout).

Head poses are smoothed with a Gaussian of sigma 2 frames, as 3DiFACE does before training, and
the head model standardises them with the paper's fixed statistics (`paper_pose_normaliser`).

Split: the paper uses 300/20/32 train/val/test sequences but did not publish which. A
splits.json ({"train": [names], "val": [...], "test": [...]}) in the folder is used when present;
otherwise sequences are ranked by a hash of their name and cut in the paper's proportions, which
is deterministic and stable when sequences are added.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import UserError
from ..core.safe_pickle import load_pickle
from ..core.timing import MODEL_FPS, frames_for_duration, resample_frames
from ..flame.layout import MAX_EXPRESSIONS, flame_layout
from ..speech.audio import load_audio
from .metrics import gaussian_smooth

POSE_MEAN = np.array([-0.05855, -0.00283, -0.01964], np.float32)
POSE_STD = np.array([0.11085, 0.10225, 0.08779], np.float32)
SMOOTH_SIGMA = 2.0
DIFFPOSETALK_FPS = 25.0
PAPER_SPLIT = {"train": 300, "val": 20, "test": 32}


@dataclass
class HdtfSequence:
    name: str
    samples: np.ndarray  # float32 mono at 16 kHz
    pose: np.ndarray  # (T, 3) head rotation, axis-angle radians, 30 fps, smoothed
    face: np.ndarray | None  # (T, K + 3) FLAME expression + jaw (DiffPoseTalk variant), else None


def smooth_pose(pose: np.ndarray, sigma: float = SMOOTH_SIGMA) -> np.ndarray:
    """Gaussian smoothing over time of each rotation component (sigma in frames)."""
    pose = np.asarray(pose, np.float64)
    return np.stack([gaussian_smooth(pose[:, c], sigma) for c in range(pose.shape[1])], axis=1).astype(np.float32)


def standardise_pose(pose: np.ndarray) -> np.ndarray:
    """(pose - POSE_MEAN) / POSE_STD, the paper's head-pose standardisation for HDTF."""
    return (np.asarray(pose, np.float32) - POSE_MEAN) / POSE_STD


def paper_pose_normaliser():
    """The head model's Normaliser with the paper's fixed HDTF statistics."""
    from ..models.model import Normaliser

    return Normaliser(POSE_MEAN.copy(), POSE_STD.copy())


@dataclass
class _Entry:
    name: str
    motion: Path
    wav: Path


def find_sequences(folder: str | Path) -> list[_Entry]:
    """Every sequence below `folder`, sorted by name; a sequence without its .wav is an error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"The HDTF folder {folder} does not exist.")
    motions = sorted(folder.rglob("*.pkl")) or sorted(folder.rglob("*.npz"))
    if not motions:
        raise UserError(f"The HDTF folder {folder} holds no sequences (3DiFACE's .pkl files with 'global_pose' "
                        "or DiffPoseTalk's .npz files, each beside a .wav of the same name).")
    wavs = {p.stem: p for p in folder.rglob("*.wav")}
    entries = []
    for motion in motions:
        if motion.stem not in wavs:
            raise UserError(f"The HDTF folder {folder} has no audio for {motion.name} ({motion.stem}.wav is missing).")
        entries.append(_Entry(motion.stem, motion, wavs[motion.stem]))
    if len({e.name for e in entries}) != len(entries):
        raise UserError(f"The HDTF folder {folder} holds two sequences of the same name.")
    return sorted(entries, key=lambda e: e.name)


def split_names(folder: str | Path, names: list[str]) -> dict[str, str]:
    """name -> 'train' | 'val' | 'test' (splits.json, else the hashed paper-proportion split)."""
    split_file = Path(folder) / "splits.json"
    if split_file.is_file():
        try:
            data = json.loads(split_file.read_text())
            return {str(n): split for split in ("train", "val", "test") for n in data.get(split, [])}
        except (UnicodeDecodeError, json.JSONDecodeError, AttributeError, TypeError):
            raise UserError(f"{split_file} is not a JSON object of train/val/test name lists.") from None
    ranked = sorted(names, key=lambda n: hashlib.sha1(n.encode()).hexdigest())
    total = sum(PAPER_SPLIT.values())
    n = len(ranked)
    n_val = max(1, round(n * PAPER_SPLIT["val"] / total)) if n >= 3 else 0
    n_test = max(1, round(n * PAPER_SPLIT["test"] / total)) if n >= 3 else 0
    n_train = n - n_val - n_test
    return {name: "train" if i < n_train else "val" if i < n_train + n_val else "test"
            for i, name in enumerate(ranked)}


def load_sequences(folder: str | Path, split: str, limit: int | None = None,
                   smooth_sigma: float = SMOOTH_SIGMA, with_face: bool = True) -> list[HdtfSequence]:
    """Sequences of one split, sorted by name; `with_face` False skips the expression channels."""
    entries = find_sequences(folder)
    splits = split_names(folder, [e.name for e in entries])
    chosen = [e for e in entries if splits.get(e.name) == split]
    out = []
    for entry in chosen[:limit] if limit else chosen:
        samples = load_audio(entry.wav)
        pose, face = _read_motion(entry.motion, with_face)
        out.append(HdtfSequence(entry.name, samples, smooth_pose(pose, smooth_sigma) if smooth_sigma else pose, face))
    return out


def _read_motion(path: Path, with_face: bool) -> tuple[np.ndarray, np.ndarray | None]:
    if path.suffix == ".pkl":
        data = load_pickle(path, "HDTF sequence file")
        if not isinstance(data, dict) or "global_pose" not in data:
            raise UserError(f"{path} has no 'global_pose' (3DiFACE's HDTF pickles hold 'vertice' and 'global_pose').")
        return _rotations(data["global_pose"], path, "global_pose"), None
    try:
        with np.load(path, allow_pickle=False) as data:
            if "pose" not in data or (with_face and "exp" not in data):
                raise UserError(f"{path} lacks 'pose' or 'exp' (DiffPoseTalk's files hold shape, exp and pose).")
            pose6 = np.asarray(data["pose"], np.float32)
            exp = np.asarray(data["exp"], np.float32) if with_face else None
    except (OSError, ValueError) as error:
        raise UserError(f"{path} cannot be read as an npz file ({error}).") from None
    if pose6.ndim != 2 or pose6.shape[1] != 6 or pose6.shape[0] == 0:
        raise UserError(f"'pose' in {path} is {pose6.shape}, not frames x 6 (head rotation and jaw).")
    if with_face and (exp.ndim != 2 or exp.shape[0] != pose6.shape[0] or not 1 <= exp.shape[1] <= MAX_EXPRESSIONS):
        raise UserError(f"'exp' in {path} is {exp.shape}, not one row of 1 to {MAX_EXPRESSIONS} coefficients per pose frame.")
    n = frames_for_duration(pose6.shape[0] / DIFFPOSETALK_FPS, MODEL_FPS)
    pose6 = resample_frames(pose6, DIFFPOSETALK_FPS, MODEL_FPS, n)
    face = None
    if with_face:
        face = np.concatenate([resample_frames(exp, DIFFPOSETALK_FPS, MODEL_FPS, n), pose6[:, 3:]], axis=1)
    return pose6[:, :3], face


def _rotations(values, path: Path, key: str) -> np.ndarray:
    values = np.asarray(values, np.float32)
    if values.size == 0 or values.size % 3 or values.shape[0] * 3 != values.size:
        raise UserError(f"'{key}' in {path} is {values.shape}, not frames x 3 axis-angle.")
    return values.reshape(-1, 3)


def training_clips(folder: str | Path, part: str, max_clips: int | None = None, smooth_sigma: float = SMOOTH_SIGMA,
                   styles: list[str] | None = None):
    """(training Clips, validation Clips, styles, face layout or None) for the face or head part.

    The head part needs only poses: its clips carry no face channels. The face part needs the
    DiffPoseTalk variant (FLAME expression + jaw) and trains one style ('hdtf', or the first of
    `styles` when a model is continued).
    """
    from ..learning.training import Clip

    with_face = part == "face"
    train = load_sequences(folder, "train", max_clips, smooth_sigma, with_face)
    if not train:
        raise UserError(f"The HDTF folder {folder} holds no training sequences.")
    val = load_sequences(folder, "val", max_clips and max(1, max_clips // 10), smooth_sigma, with_face)
    if with_face and train[0].face is None:
        raise UserError(f"The HDTF pickles in {folder} hold no FLAME expressions: train the face model on "
                        "VOCASET or DiffPoseTalk's .npz files.")

    def clip(q: HdtfSequence) -> Clip:
        face = q.face if with_face else np.zeros((q.pose.shape[0], 0), np.float32)
        return Clip(q.samples, face, q.pose, 0)

    layout = flame_layout(train[0].face.shape[1] - 3) if with_face else None
    return [clip(q) for q in train], [clip(q) for q in val], list(styles or ["hdtf"]), layout
