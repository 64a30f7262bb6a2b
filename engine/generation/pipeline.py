"""From audio samples and scene-grid constraints to finished takes at the scene frame rate.

This is the engine's one entry point for generation and regeneration:
  prepared audio + scene fps + frame count + constraints (scene grid) + settings
  -> K Motions on the scene grid, with every known value reproduced bit-exactly.

Takes come out in take_layout(model.layout) (engine.generation.gaze): a whole-face ARKit
model's own channels, then the eye-look, brow and eyeWide channels the procedural upper face adds
(gaze, emphasis, blinks coupled to the gaze's saccades); other layouts as they are. Constraints and ranges may be given in that
layout or in the model's own (the added channels then have no known entries).

Work is local: only the frames that are not fully known, plus each network's context on each
side (the face network's receptive field, the head network's HEAD_CONTEXT_FRAMES), are encoded
and denoised, so regenerating two seconds costs about the same in a ten-second clip as in a
one-minute one. What still grows with the clip is the audio encoder's clip-wide loudness
reference and the copy of the wave (about 0.15 ms per second of audio on one core).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..core.emotion import EmotionCurve
from ..core.errors import UserError
from ..core.motion import NO_FLOOR, Constraints, Motion
from ..core.timing import MODEL_FPS, constraints_to_grid, impose, resample_frames
from ..models.model import TalkingHeadModel
from ..speech.audio import SAMPLE_RATE
from .blinks import set_blink_rate
from .dials import Dials, articulation_gain
from .gaze import emphasis, frame_loudness_db, gaze, take_layout
from .key_easing import PredictionShaper, normalised_bounds, normalised_floor
from .head_energy import HeadEnergy
from .lip_guard import LipGuard, needs_guard
from .reference_style import MomentShaper, ReferenceStyle, check_matches
from .sampling import NON_FINITE_MOTION, Inpainting, Noise, Progress, sample_motion
from .seams import blend_seams
from .settings import SampleSettings, validate_settings

# Known head frames the head network sees on each side of a regenerated range (model frames, 3 s).
# Its receptive field is wider (202 frames for the default model), which made the work grow with
# the clip up to 14 s; context beyond 90 frames moved the range by at most 4.9e-4 rad (0.03 deg)
# against the whole field with the same noise (12 ranges x seeds; 60 frames: 1.2e-3, 120: 8e-5).
# tools/bench measures it for any model (regeneration.head_context_error);
# tests/engine/test_head_context.py holds the shipped model to 1e-3 rad.
HEAD_CONTEXT_FRAMES = 90


@dataclass
class GenerationRequest:
    samples: np.ndarray  # mono float32 at SAMPLE_RATE (engine.speech.audio.prepare_samples)
    fps: float  # the scene frame rate
    n_frames: int  # scene frames, frame 0 at audio time 0
    settings: SampleSettings = field(default_factory=SampleSettings)
    constraints: Constraints | None = None  # on the scene grid
    dials: Dials = field(default_factory=Dials)
    # Each channel's (low, high) in channel units, kept on every sampling step: a mapped
    # character's slider range, a bone's limits. None: [0, 1] for ARKit face channels (shape-key
    # weights), unbounded otherwise and for the head.
    face_range: np.ndarray | None = None  # (F, 2)
    head_range: np.ndarray | None = None  # (3, 2)
    # Style from Reference (engine/generation/reference_style.py): every step's prediction moved to
    # the reference's moments; None: the model's own style.
    reference: ReferenceStyle | None = None
    # The emotion on the scene grid, one name and intensity per frame (a constant take setting or
    # the animator's keyed curve). None: neutral.
    emotion: EmotionCurve | None = None


def face_range(model: TalkingHeadModel, request: GenerationRequest) -> np.ndarray | None:
    """The model's face channels' range the sampler keeps: the request's, else the layout's natural one."""
    if request.face_range is not None:
        return np.asarray(request.face_range, np.float64)[:len(model.layout.face)]
    return np.tile([0.0, 1.0], (len(model.layout.face), 1)) if model.layout.kind == "arkit" else None


def widen(c: Constraints, n_face: int) -> Constraints:
    """Constraints on the first columns of a wider layout: the columns added are unknown."""
    extra = n_face - c.face_mask.shape[1]
    if extra <= 0:
        return c
    pad = ((0, 0), (0, extra))
    return Constraints(np.pad(c.face_values, pad), np.pad(c.face_mask, pad), c.head_values, c.head_mask,
                       None if c.face_seams is None else np.pad(c.face_seams, pad),
                       None if c.face_floor is None else np.pad(c.face_floor, pad, constant_values=NO_FLOOR))


def _model_part(c: Constraints, n_face: int) -> Constraints:
    """The model's own columns of take-layout constraints."""
    return Constraints(c.face_values[:, :n_face], c.face_mask[:, :n_face], c.head_values, c.head_mask,
                       None if c.face_seams is None else c.face_seams[:, :n_face],
                       None if c.face_floor is None else c.face_floor[:, :n_face])


def model_frame_count(n_scene: int, scene_fps: float) -> int:
    """Model frames whose span covers every scene frame (the last one included)."""
    return int(np.ceil((n_scene - 1) * MODEL_FPS / scene_fps - 1e-9)) + 1


def validate(model: TalkingHeadModel, request: GenerationRequest) -> None:
    """Turn impossible settings into one sentence before any work starts."""
    if not (request.fps > 0 and np.isfinite(request.fps)):
        raise UserError("The scene frame rate must be a positive number.")
    if request.n_frames < 1:
        raise UserError("There is nothing to generate: the frame range is empty.")
    settings = request.settings
    validate_settings(settings)
    if settings.style is not None and settings.style not in model.styles:
        raise UserError(f"The model has no style named {settings.style!r}.")
    request.dials.check()
    if request.reference is not None:
        check_matches(request.reference, model.layout.face)
    widths = (len(model.layout.face), len(take_layout(model.layout).face))
    for given, ns, part in ((request.face_range, widths, "face"), (request.head_range, (3,), "head")):
        if given is not None and (np.shape(given) not in [(n, 2) for n in ns]
                                  or np.any(np.asarray(given)[:, 0] > np.asarray(given)[:, 1])):
            raise UserError(f"The {part} channel ranges must give a low and a high value (low <= high) "
                            f"for each of the {ns[-1]} channels.")
    emotion = request.emotion
    if emotion is not None:
        if emotion.n_frames != request.n_frames:
            raise UserError("The emotion curve does not match the clip length.")
        if not model.emotion_dim and not emotion.is_neutral():
            raise UserError("This model has no emotion input: set Emotion to Neutral, or choose a model "
                            "with emotions (its card lists them).")
    c = request.constraints
    if c is not None:
        if c.n_frames != request.n_frames or c.face_mask.shape[1] not in widths:
            raise UserError("The constraints do not match the clip length or the model's channels.")
        known = np.concatenate([c.face_values[c.face_mask], c.head_values[c.head_mask].ravel()])
        if not np.isfinite(known).all():
            raise UserError("Some keyed values are not finite numbers.")
        if c.face_floor is not None and (c.face_floor.shape != c.face_mask.shape or np.isnan(c.face_floor).any()
                                         or np.isposinf(c.face_floor).any()):
            raise UserError("The minimum values of the constraints must be numbers, one per frame and face channel.")


class GenerationJob:
    """Iterate it for Progress; afterwards `result` holds K Motions on the scene grid.

    `head_context`: the known frames the head network sees on each side of what it generates;
    by default HEAD_CONTEXT_FRAMES, or its receptive field when that is smaller. `noise` replaces
    the settings' seeded noise. Both serve measurements that compare windows with the same noise.
    """

    def __init__(self, model: TalkingHeadModel, request: GenerationRequest,
                 head_context: int | None = None, noise: Noise | None = None):
        validate(model, request)
        self.model = model
        self.request = request
        self.head_context = head_context
        self.noise = noise
        self.layout = take_layout(model.layout)  # the takes' channels (module docstring)
        self.result: list[Motion] | None = None

    def __iter__(self):
        # Inference mode is thread-wide state: it is on only while a step computes, never across
        # a yield, so jobs advanced in turn (and training in between) each see their own mode.
        steps = self._run()
        try:
            while True:
                with torch.inference_mode():
                    try:
                        progress = next(steps)
                    except StopIteration as finished:
                        self.result = finished.value
                        return
                yield progress
        finally:
            steps.close()

    def _run(self):
        model, req = self.model, self.request
        n_face, n_take = len(model.layout.face), len(self.layout.face)
        scene_c = widen(req.constraints or Constraints.empty(req.n_frames, n_face), n_take)
        n_model = model_frame_count(req.n_frames, req.fps)
        full = constraints_to_grid(scene_c, req.fps, MODEL_FPS, n_model)
        c = _model_part(full, n_face)
        k = req.settings.takes
        face = np.zeros((k, n_model, n_face), np.float32)
        head = np.zeros((k, n_model, 3), np.float32)
        rf_face, rf_head = model.receptive_fields()
        head_context = min(rf_head, HEAD_CONTEXT_FRAMES) if self.head_context is None else self.head_context
        face_win = context_window(~c.face_mask.all(axis=1), rf_face, model.face.factor)
        head_win = context_window(~c.head_mask, head_context, model.head.factor) if model.head is not None else None
        wins = [w for w in (face_win, head_win) if w is not None]
        if wins:
            lo, hi = min(w[0] for w in wins), max(w[1] for w in wins)
            feats = encode_window(model, req.samples, n_model, lo, hi, req.dials.offset_frames / req.fps)
            emotion = emotion_on_model_grid(model, req, n_model)
            face_part, head_part = self._face_part(feats, lo, face_win, c), self._head_part(feats, lo, head_win, c)
            for part, win in ((face_part, face_win), (head_part, head_win)):
                if part is not None and emotion is not None:
                    part.emotion = emotion[win[0]:win[1]]
            if emotion is not None and needs_guard(req.emotion):  # sampled beside neutral twins
                if face_part is not None:
                    face_part.twin = LipGuard.build(face_part.emotion, model.layout.face, model.face_norm)
                if head_part is not None:
                    head_part.twin = HeadEnergy.build(head_part.emotion)
            x, y = yield from sample_motion(model, face_part, head_part, req.settings, noise=self.noise)
            if x is not None:
                face[:, face_win[0]:face_win[1]] = model.face_norm.decode(x).numpy()
            if y is not None:
                head[:, head_win[0]:head_win[1]] = model.head_norm.decode(y).numpy()
        else:
            yield Progress(1, 1)
        if not (np.isfinite(face).all() and np.isfinite(head).all()):
            raise UserError(NON_FINITE_MOTION)
        loudness = frame_loudness_db(model_grid_wave(req.samples, n_model, req.dials.offset_frames / req.fps), n_model)
        takes = []
        for i in range(k):
            m = impose(Motion(MODEL_FPS, self._upper_face(face[i], full, req.settings.seed + i, loudness), head[i]), full)
            if req.settings.seam_blend:  # after impose: the blend reads the known side's values
                m.head = blend_seams(m.head, c.head_mask[:, None], req.settings.seam_blend)
            scene_face = resample_frames(m.face, MODEL_FPS, req.fps, req.n_frames)
            scene = Motion(req.fps, self._floored(scene_face, scene_c.face_floor),
                           resample_frames(m.head, MODEL_FPS, req.fps, req.n_frames))
            takes.append(impose(scene, scene_c))
        return takes

    def _face_part(self, feats, feats_lo, win, c: Constraints) -> Inpainting | None:
        """The face window, its prediction shaped by Articulation, the range (and the floors) and key easing."""
        part = _part(feats, feats_lo, win, c.face_values, c.face_mask, self.model.face_norm)
        if part is None:
            return None
        norm, lo, hi = self.model.face_norm, win[0], win[1]
        seams = (c.face_mask if c.face_seams is None else c.face_seams)[lo:hi]
        low, high = normalised_bounds(face_range(self.model, self.request), norm, len(norm.mean))
        if c.face_floor is not None:  # per frame: the higher of the range's low end and the floor
            low = np.maximum(low, normalised_floor(c.face_floor[lo:hi], norm))
        part.shaper = PredictionShaper.build(
            part.known, seams, self.request.settings.seam_blend,
            articulation_gain(self.model.layout.face, self.request.dials.articulation), -norm.mean / norm.std,
            low, high)
        if self.request.reference is not None:
            part.restyle = MomentShaper.for_face(self.request.reference, norm)
        return part

    def _head_part(self, feats, feats_lo, win, c: Constraints) -> Inpainting | None:
        """The head window, its prediction scaled by Head Motion and kept in the head's range."""
        part = _part(feats, feats_lo, win, c.head_values, c.head_mask[:, None], self.model.head_norm)
        if part is None:
            return None
        low, high = normalised_bounds(self.request.head_range, self.model.head_norm, 3)
        part.shaper = PredictionShaper.build(part.known, np.zeros(part.known.shape, bool), 0,
                                            np.full(3, self.request.dials.head_motion), np.zeros(3), low, high)
        if self.request.reference is not None:
            part.restyle = MomentShaper.for_head(self.request.reference, self.model.head_norm)
        return part

    def _floored(self, face: np.ndarray, floor: np.ndarray | None) -> np.ndarray:
        """`face` on the scene grid raised to the floors (within each channel's range): the sampler
        met them on the model grid, and resampling or easing towards a key may have dipped below.
        Floors are on the model's channels only (the ones added by the gaze have none)."""
        if floor is None:
            return face
        n = len(self.model.layout.face)
        bounds = face_range(self.model, self.request)
        high = np.inf if bounds is None else bounds[:, 1]
        out = face.copy()
        out[:, :n] = np.maximum(face[:, :n], np.minimum(floor[:, :n], high))
        return out.astype(np.float32)

    def _upper_face(self, face: np.ndarray, c: Constraints, seed: int, loudness: np.ndarray) -> np.ndarray:
        """The model's face (T, F) widened to the take layout: gaze, blinks that go with its
        saccades, brows on emphasis, then the character's range; known entries are left to impose."""
        channels, dials = self.layout.face, self.request.dials
        wide = np.zeros((face.shape[0], len(channels)), np.float32)
        wide[:, :face.shape[1]] = face
        looked = gaze(wide, c.face_mask, c.face_values, channels, MODEL_FPS, seed, dials.gaze)
        out = looked.face
        if dials.blink_rate is not None:
            out = set_blink_rate(out, c.face_mask, channels, dials.blink_rate, MODEL_FPS, seed, looked.shifts)
        out = emphasis(out, c.face_mask, channels, MODEL_FPS, loudness, seed, dials.gaze,
                       appended=channels[face.shape[1]:])
        if self.request.face_range is not None:  # the character's ranges (the model's or the take layout's width)
            bounds = np.asarray(self.request.face_range, np.float32)
            out[:, :bounds.shape[0]] = np.clip(out[:, :bounds.shape[0]], bounds[:, 0], bounds[:, 1])
        return out


def emotion_on_model_grid(model: TalkingHeadModel, request: GenerationRequest, n_model: int) -> torch.Tensor | None:
    """(n_model, EMOTION_DIM) emotion values for a model that reads them (neutral when the request
    gives none), resampled by time from the scene grid; None for a model without the input."""
    if not model.emotion_dim:
        return None
    curve = request.emotion or EmotionCurve.constant("neutral", 0.0, request.n_frames)
    return torch.from_numpy(resample_frames(curve.features(), request.fps, MODEL_FPS, n_model))


def context_window(unknown: np.ndarray, context: int, grid: int) -> tuple[int, int] | None:
    """The frames to denoise: every unknown frame plus `context` frames around them.

    The start is rounded down to a multiple of the network's down-sampling factor `grid`, so the
    window's frames fall on the same down-sampled positions as in a pass over the whole clip:
    the result then does not depend on where the window happens to start.
    """
    idx = np.nonzero(unknown)[0]
    if idx.size == 0:
        return None
    lo = max(0, int(idx[0]) - context)
    return lo - lo % grid, min(unknown.shape[0], int(idx[-1]) + 1 + context)


def _part(feats: torch.Tensor, feats_lo: int, win, values: np.ndarray, mask: np.ndarray, norm) -> Inpainting | None:
    if win is None:
        return None
    lo, hi = win
    return Inpainting(feats[lo - feats_lo:hi - feats_lo], norm.encode(torch.from_numpy(values[lo:hi])),
                      torch.from_numpy(mask[lo:hi]))


def model_grid_wave(samples: np.ndarray, n_model: int, delay_s: float = 0.0) -> np.ndarray:
    """The audio cut to exactly `n_model` frame shares, each centred on its frame's time.

    Encoders place output frame j at the centre of its share of the wave; our grids put frame j
    at time j / fps. Starting the wave half a frame early (silence) and padding or cutting its
    end makes the two agree for every frame. `delay_s` (the Offset dial) starts the speech that
    much later (earlier when negative), and the motion that follows it with it.
    """
    start = round(0.5 * SAMPLE_RATE / MODEL_FPS) + round(delay_s * SAMPLE_RATE)
    total = round(n_model * SAMPLE_RATE / MODEL_FPS)
    wave = np.zeros(total, np.float32)
    skip = max(0, -start)
    n = max(0, min(samples.shape[0] - skip, total - max(start, 0)))
    wave[max(start, 0):max(start, 0) + n] = samples[skip:skip + n]
    return wave


def encode_window(model: TalkingHeadModel, samples: np.ndarray, n_model: int, lo: int, hi: int,
                  delay_s: float = 0.0) -> torch.Tensor:
    """Audio features for model frames [lo, hi) of a clip of `n_model` frames (`delay_s`: see
    model_grid_wave).

    The encoder computes only the range plus its own receptive field, and the result equals the
    same frames of a full-clip encoding.
    """
    wave = torch.from_numpy(model_grid_wave(samples, n_model, delay_s))[None]
    return model.encoder.encode_range(wave, n_model, lo, hi)[0]


def run(job: GenerationJob) -> list[Motion]:
    """Drain a job synchronously (background mode, scripts, the CLI)."""
    for _ in job:
        pass
    return job.result
