"""Learn Style: personalise the chosen model to a character's own animation.

Learn Style reads the character's face animation (keys, mocap, an edited take: whatever its
shape keys play) over the preview range, else the scene's frame range, where the audio plays,
at least planning.MIN_SECONDS long, with the scene's speech audio (the Audio panel's strip or
file). It fine-tunes the chosen model on the CPU (engine/learning/personalise.py; the last
DEFAULT_VAL_FRACTION of the range is held out for early stopping) and saves the result as a new model in
the extension's user folder (app/user_models.py), which then appears in the Model list.
"""
from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..bridge.read import face_curves, read_motion
from ..bridge.scene import read_scene
from ..engine.core.errors import UserError
from ..engine.core.frame_range import FrameRange
from ..engine.learning.limits import DEFAULT_STEPS
from . import models_folder
from .planning import MIN_SECONDS, audio_frames, clip_samples, learn_window
from .scene import audio_placement, character_binding, chosen_model
from .stepped_session import SteppedSession
from .user_models import new_model_folder, new_model_id
from .user_preferences import max_audio_seconds

# 'DEFAULT', then engine.learning.limits.PARAM_GROUPS in order (tests/app/test_planning.py checks
# the two agree; the labels are the UI's own).
PARAM_ITEMS = (
    ('DEFAULT', "Measured Default", "The setting that measured best (engine/learning/personalise.py PersonaliseConfig)"),
    ('style_out', "Style + Output", "Only the new style and the output layer, as the paper's authors do"),
    ('decoder', "Style + Decoder", "The new style, the output layer and the face network's decoder"),
    ('all', "Whole Face Network", "Every parameter of the face network (the audio encoder always stays as it is)"),
)


@dataclass
class LearnPlan:
    model: models_folder.InstalledModel
    character: str
    style_name: str
    frames: tuple[int, int]
    seconds: float
    samples: np.ndarray  # mono 16 kHz from the time of the first frame
    face: np.ndarray  # (T, F) on the model's 30 fps grid
    params: str  # a PARAM_ITEMS identifier
    steps: int
    missing: list[str]  # model face channels the character has no shape key for (learnt as still)


def _check_channels(binding, frames: tuple[int, int]) -> list[str]:
    layout = binding.layout
    missing = [name for name in binding.missing if name in layout.face]
    if len(missing) > len(layout.face) // 2:
        raise UserError(f"The channels of '{binding.mesh_obj.name}' do not match the model: only "
                        f"{len(layout.face) - len(missing)} of its {len(layout.face)} face channels have a shape key.")
    if binding.has_jaw or any(fcurve is not None for _, fcurve in face_curves(binding)):
        return missing
    raise UserError(f"The face of '{binding.mesh_obj.name}' is not animated: key, record or generate its shape "
                    f"keys over frames {frames[0]}-{frames[1]} first.")


def make_plan(context: bpy.types.Context, style_name: str = "", params: str = "DEFAULT", steps: int = DEFAULT_STEPS,
              frame_range: FrameRange | None = None) -> LearnPlan:
    """Everything a run needs, read from the scene now; UserError for too little data, channels
    that do not match, or no audio."""
    from ..engine.core.timing import MODEL_FPS, frames_for_duration, resample_frames
    from ..engine.speech.audio import SAMPLE_RATE, load_audio

    scene = context.scene
    model = chosen_model(scene)
    binding = character_binding(scene, model.layout, context.view_layer)
    snapshot = read_scene(scene)
    fps = snapshot.fps
    placement = audio_placement(scene)
    samples = load_audio(placement.path, max_seconds=max_audio_seconds())
    window = learn_window(snapshot, frame_range)
    first, last = audio_frames(placement, samples.shape[0], SAMPLE_RATE, fps).intersect(window, "frame range")
    seconds = (last - first + 1) / fps
    if seconds < MIN_SECONDS:
        raise UserError(f"Learn Style needs at least {MIN_SECONDS:.0f} s of animation with audio; frames "
                        f"{first}-{last} hold {seconds:.1f} s (set the scene's frame range or preview range).")
    missing = _check_channels(binding, (first, last))
    motion = read_motion(binding, first, last, scene=scene)
    face = resample_frames(motion.face, fps, MODEL_FPS, frames_for_duration(seconds, MODEL_FPS))
    name = style_name.strip() or f"{binding.mesh_obj.name} style"
    new_model_id(name)  # refused now, not after the training
    return LearnPlan(model, binding.mesh_obj.name, name, (first, last), seconds,
                     clip_samples(samples, SAMPLE_RATE, placement, first, fps), face, params, steps, missing)


_running: LearnSession | None = None


def start_session(plan: LearnPlan) -> LearnSession:
    global _running
    if _running is not None:
        raise UserError("Learn Style is already running: wait for it to finish or cancel it first.")
    _running = LearnSession(plan)
    return _running


class LearnSession(SteppedSession):
    """advance() runs fine-tuning steps, finish() saves the model, close() frees the slot."""

    def __init__(self, plan: LearnPlan):
        self.plan = plan
        self.fraction = 0.0
        self.status = "Loading the model"
        self._base = self._result = None
        self._steps = self._run()

    def _run(self):
        from ..engine.learning.personalise import PersonaliseConfig, PersonaliseJob  # torch, on the first step only
        from ..engine.learning.reference_data import DEFAULT_VAL_FRACTION, clip_from_arrays, split_held_out

        plan = self.plan
        self._base = models_folder.load(plan.model)
        train, val = split_held_out([clip_from_arrays(plan.samples, plan.face, plan.character)],
                                    DEFAULT_VAL_FRACTION)
        chosen = {} if plan.params == 'DEFAULT' else {"params": plan.params}
        job = PersonaliseJob(self._base, train, val,
                             PersonaliseConfig(style_name=plan.style_name, steps=plan.steps, **chosen))
        self.status = "Listening to the audio"
        yield
        for progress in job:
            self.fraction = progress.fraction
            if progress.phase == "training":
                self.status = f"Learning: step {progress.step} of {progress.total}"
            yield
        self._result = job.result

    @property
    def done(self) -> bool:
        return self._result is not None

    def finish(self) -> tuple[str, dict]:
        """Save the personalised model as a new user model; returns (model id, report)."""
        from ..engine.learning.personalise import save_personalised

        if not self.done:
            raise RuntimeError("finish() before fine-tuning is done")
        plan = self.plan
        folder = new_model_folder(plan.style_name)
        report = self._result.report | {"character": plan.character, "frames": list(plan.frames),
                                        "missing_channels": plan.missing}
        self._result.report = report
        save_personalised(self._result, folder, plan.model.folder, self._base, name=plan.style_name)
        return folder.name, report

    def close(self) -> None:
        global _running
        self._steps.close()
        if _running is self:
            _running = None
