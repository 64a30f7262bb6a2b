"""A vertex-space model (the paper's own representation) driving a FLAME head through the fit.

Such a model (VOCASET-trained, say) generates per-vertex displacements of the FLAME mesh; a
FLAME head in Blender moves by Exp shape keys and the jaw bone. Generate and Regenerate Range
keep working in the model's vertex space and cross over to FLAME at both ends:

- in: what the animator fixed on the FLAME head (FLAME-layout constraints as the bridge reads
  them, values holding the current animation on every frame) becomes vertex constraints for
  in-painting. A vertex frame cannot be part known, so every frame with any known FLAME channel
  becomes a fully known vertex frame: its keyed channels completed by the current animation's
  other channels (the face the animator saw when keying), decoded through the head's basis.
- out: every take's displacements become FLAME parameters. Frames pinned on the way in take
  those FLAME values themselves (keys, frames outside the range: exact, no fit); every other
  frame is fitted (flame_fit), and the fit error is reported. The neck passes through.

The basis (flame_fit.JawExpressionBasis) comes from the head itself, so the fitted parameters
reproduce the displacements on that head as Blender deforms it. Displacements apply to the
head's neutral (its own identity), not to the subject the model was trained on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.channels import ChannelLayout
from ..core.errors import UserError
from ..core.motion import Constraints, Motion
from .fit import FlameFit, JawExpressionBasis, fit_frames
from .layout import expression_columns, join_face, split_face

_CHUNK = 256  # frames decoded at once: bounds the float64 vertices of a long clip


@dataclass(frozen=True)
class FlameDrive:
    """A FLAME head's basis and the FLAME layout it is bound with (Exp1..ExpK + jaw)."""

    basis: JawExpressionBasis
    layout: ChannelLayout

    def __post_init__(self):
        if len(expression_columns(self.layout)) != self.basis.n_expression:
            raise ValueError("the layout's expression channels do not match the basis")

    def check_model(self, vertex_layout: ChannelLayout, head_name: str) -> None:
        """One sentence when the model's vertices are not this head's."""
        if vertex_layout.kind != "vertex":
            raise ValueError(f"not a vertex layout: {vertex_layout.kind}")
        if len(vertex_layout.face) != 3 * self.basis.n_vertices:
            raise UserError(f"The model moves {len(vertex_layout.face) // 3} vertices but '{head_name}' has "
                            f"{self.basis.n_vertices}: a vertex-space model needs a head of its own mesh.")

    def displacements(self, face: np.ndarray) -> np.ndarray:
        """(T, F) FLAME face values -> (T, 3V) float32 displacements from the head's neutral."""
        expression, jaw = split_face(self.layout, face)
        out = np.empty((len(face), 3 * self.basis.n_vertices), np.float32)
        for start in range(0, len(face), _CHUNK):  # float64 vertices of a few frames at a time
            part = slice(start, start + _CHUNK)
            out[part] = (self.basis.vertices(expression[part], jaw[part]) - self.basis.neutral).reshape(len(out[part]), -1)
        return out

    def vertex_constraints(self, constraints: Constraints) -> Constraints:
        """FLAME-layout constraints of the head as the vertex model's (see the module docstring)."""
        pinned = constraints.face_mask.any(axis=1)
        out = Constraints.empty(constraints.n_frames, 3 * self.basis.n_vertices)
        out.head_values[:], out.head_mask[:] = constraints.head_values, constraints.head_mask
        if pinned.any():
            out.face_values[pinned] = self.displacements(constraints.face_values[pinned])
            out.face_mask[pinned] = True
        return out

    def flame_motion(self, motion: Motion, constraints: Constraints | None = None):
        """A vertex-space take as a take in the FLAME layout: a generator that yields after every
        fitted frame (progress) and returns (Motion, FlameFit of the fitted frames)."""
        pinned = constraints.face_mask.any(axis=1) if constraints is not None else np.zeros(motion.n_frames, bool)
        fit: FlameFit = yield from fit_frames(self.basis, motion.face[~pinned])
        face = np.zeros((motion.n_frames, len(self.layout.face)), np.float32)
        face[~pinned] = join_face(self.layout, fit.expression, fit.jaw)
        if constraints is not None:
            face[pinned] = constraints.face_values[pinned]
        return Motion(motion.fps, face, motion.head.copy()), fit


def drive_all(drive: FlameDrive, motions: list[Motion], constraints: Constraints | None = None):
    """flame_motion for every take; yields (take, fitted frame, frames to fit per take), returns
    ([Motion], [FlameFit])."""
    to_fit = motions[0].n_frames - (int(constraints.face_mask.any(axis=1).sum()) if constraints is not None else 0)
    converted, fits = [], []
    for k, motion in enumerate(motions):
        frames = drive.flame_motion(motion, constraints)
        while True:
            try:
                t = next(frames)
            except StopIteration as finished:
                flame, fit = finished.value
                break
            yield k, t, to_fit
        converted.append(flame)
        fits.append(fit)
    return converted, fits
