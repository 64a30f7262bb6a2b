"""Plain-array types that cross the boundary between Blender and the engine.

Blender scene --read--> EditRequest --engine--> Motion --write--> Blender scene
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Motion:
    """Generated or read animation at `fps` frames per second.

    face: (T, F) float32, one column per face channel of the layout.
    head: (T, 3) float32 neck rotation, axis-angle in radians.
    """

    fps: float
    face: np.ndarray
    head: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.face.shape[0])


@dataclass
class Constraints:
    """Known values for in-painting, on the same frame grid as the motion they constrain.

    Face constraints are per frame and per channel; head constraints are per frame (SGDiff flag).
    Values where the mask is False are ignored.
    """

    face_values: np.ndarray  # (T, F) float32
    face_mask: np.ndarray  # (T, F) bool
    head_values: np.ndarray  # (T, 3) float32
    head_mask: np.ndarray  # (T,) bool
    # The known face entries that generated motion eases into (engine.generation.key_easing); None: all of
    # them. Transcript pins are left out: a closure is a brief event, not a pose to ease into.
    face_seams: np.ndarray | None = None  # (T, F) bool, within face_mask

    @classmethod
    def empty(cls, n_frames: int, n_face: int) -> "Constraints":
        return cls(
            face_values=np.zeros((n_frames, n_face), np.float32),
            face_mask=np.zeros((n_frames, n_face), bool),
            head_values=np.zeros((n_frames, 3), np.float32),
            head_mask=np.zeros((n_frames,), bool),
        )

    @property
    def n_frames(self) -> int:
        return int(self.face_mask.shape[0])
