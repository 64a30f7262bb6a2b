"""Learn Style: personalise the chosen model to a character's own animation, and manage user models.

Learn Style reads the character's face animation (keys, mocap, an edited take: whatever its
shape keys play) over the preview range, else the scene's frame range, where the audio plays,
at least MIN_SECONDS long, with the scene's speech audio (the Audio panel's strip or file). It
fine-tunes the chosen model on the CPU (engine/personalise.py; the last VAL_FRACTION of the
range is held out for early stopping) and saves the result as a new model in the extension's
user folder (models_registry), which then appears in the Model list and is selected.

Like Generate, one code path: execute() (background mode, scripts) drains the session at once,
invoke() runs it as a modal operator on a window timer with progress in the sidebar until it
finishes or ESC / the Cancel button stops it. A cancelled run saves nothing.
Rename Model and Delete Model act on models in the user folder only (never the shipped default).
"""
from __future__ import annotations

import json
import os
import re
import uuid
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from .. import models_registry, preferences, workflow
from ..bridge.read import face_curves, read_motion, scene_fps
from ..engine.errors import UserError
from ..engine.safe_paths import check_folder_name, check_no_control_characters
from ..stepped_session import SteppedSession
from .modal_session import FrameRangeMixin, ModalSessionMixin

MIN_SECONDS = 30.0  # issue 8 / paper Table 3: about 30 s is the least that gives a good style
VAL_FRACTION = 0.2
PARAM_ITEMS = (
    ('DEFAULT', "Measured Default", "The setting that measured best (engine/personalise.py PersonaliseConfig)"),
    ('style_out', "Style + Output", "Only the new style and the output layer, as the paper's authors do"),
    ('decoder', "Style + Decoder", "The new style, the output layer and the face network's decoder"),
    ('all', "Whole Face Network", "Every parameter of the face network (the audio encoder always stays as it is)"),
)


@dataclass
class LearnPlan:
    model: models_registry.InstalledModel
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


def make_plan(context: bpy.types.Context, style_name: str = "", params: str = "DEFAULT", steps: int = 600,
              frame_range: tuple[int, int] | None = None) -> LearnPlan:
    """Everything a run needs, read from the scene now; UserError for too little data, channels
    that do not match, or no audio."""
    from ..engine.audio import SAMPLE_RATE, load_audio
    from ..engine.timing import MODEL_FPS, frames_for_duration, resample_frames

    scene = context.scene
    model = workflow.chosen_model(scene)
    binding = workflow.character_binding(scene, model.layout, context.view_layer)
    fps = scene_fps(scene)
    placement = workflow.audio_placement(scene)
    samples = load_audio(placement.path, max_seconds=preferences.max_audio_seconds())
    window = frame_range or workflow.preview_range(scene) or (scene.frame_start, scene.frame_end)
    first, last = workflow.intersect(workflow.audio_frames(placement, samples.shape[0], SAMPLE_RATE, fps),
                                     window, "frame range")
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
                     workflow.clip_samples(samples, SAMPLE_RATE, placement, first, fps), face, params, steps, missing)


# --- the user's model folders -----------------------------------------------------------------------

def _folder_id(name: str) -> str:
    """A folder name for a model name: letters, digits, '-', '_' and spaces kept, the rest '_'."""
    cleaned = re.sub(r"[^\w\- ]", "_", name).strip(" .")
    return cleaned or "style"


def new_model_folder(name: str) -> Path:
    """A folder in the user models folder that does not exist yet, named after `name`."""
    root = models_registry.user_models_folder()
    base = _folder_id(name)
    candidate, n = root / base, 2
    while candidate.exists():
        candidate, n = root / f"{base} {n}", n + 1
    return candidate


def new_model_id(name: str) -> str:
    """The folder name a model named `name` gets, refused when it could not be a folder's name."""
    check_no_control_characters(name, "model name")
    return check_folder_name(_folder_id(name), "model name")


def user_model_folder(model_id: str) -> Path:
    """The folder of an installed user model that Rename and Delete may act on: a plain folder
    (not a link) directly in the user models folder; the default model and other folders are refused."""
    if not model_id or model_id == models_registry.DEFAULT_MODEL_ID or os.path.isabs(model_id):
        raise UserError("Only models in the extension's user folder can be renamed or deleted, not the default model.")
    check_folder_name(model_id, "model id")  # no '../', no sub-folders: one entry of the models folder
    if (models_registry.user_models_folder() / model_id).is_symlink():
        raise UserError(f"The model '{model_id}' is a link to another folder, so it is not renamed or deleted here; "
                        "remove the link in your file manager.")
    folder = models_registry.user_model_path(model_id)
    if not os.path.lexists(folder / models_registry.CARD_NAME):  # a damaged card may still be deleted
        raise UserError(f"There is no installed model '{model_id}'.")
    return folder


def _retarget_scenes(old_id: str, new_id: str) -> None:
    for scene in bpy.data.scenes:
        if workflow.settings_of(scene).model_id == old_id:
            workflow.settings_of(scene).model_id = new_id


def _renamed_card(folder: Path, new_name: str) -> str:
    """The model card of `folder` with its name set to `new_name`, as JSON text."""
    card = models_registry.read_card(folder)
    if not isinstance(card, dict):
        raise UserError(f"The model card in {folder} is not a JSON object, so the model cannot be renamed.")
    return json.dumps(card | {"name": new_name}, indent=2)


def _failure(error: OSError) -> str:
    return error.strerror or type(error).__name__


def rename_user_model(model_id: str, new_name: str) -> str:
    """Rename an installed model (its folder and its card's name); returns the new model id.
    The new card is written beside the old one first, so a failure leaves the model as it was."""
    name = new_name.strip()
    if not name:
        raise UserError("A model needs a name that is not empty.")
    folder = user_model_folder(model_id)
    target = folder.parent / new_model_id(name)
    if target != folder and os.path.lexists(target):
        raise UserError(f"There is already a model named '{target.name}'.")
    text = _renamed_card(folder, name)
    pending = folder / f".{models_registry.CARD_NAME}.new"
    try:
        pending.unlink(missing_ok=True)  # a stale one, or a planted link, is never written through
        with open(pending, "x") as handle:
            handle.write(text)
        if target != folder:
            folder.rename(target)
    except OSError as error:
        pending.unlink(missing_ok=True)
        raise UserError(f"The model '{model_id}' could not be renamed ({_failure(error)}); it is unchanged.") from None
    try:
        os.replace(target / pending.name, target / models_registry.CARD_NAME)
    except OSError as error:
        raise UserError(f"The model '{model_id}' is now '{target.name}' but its card keeps the old name "
                        f"({_failure(error)}).") from None
    finally:  # the folder has its new name either way
        models_registry.forget_loaded_models()
        _retarget_scenes(model_id, target.name)
    return target.name


def delete_user_model(model_id: str) -> bool:
    """Delete an installed model; True when every file went. The folder first becomes a hidden
    trash folder in one rename, so the model is either still whole or gone from every list (and
    from every scene); trash that cannot be removed now is removed on a later listing."""
    folder = user_model_folder(model_id)
    trash = folder.parent / f"{models_registry.TRASH_PREFIX}{uuid.uuid4().hex}"
    try:
        folder.rename(trash)
    except OSError as error:
        raise UserError(f"The model '{model_id}' could not be deleted ({_failure(error)}); it is unchanged.") from None
    models_registry.forget_loaded_models()
    _retarget_scenes(model_id, models_registry.DEFAULT_MODEL_ID)
    return models_registry.remove_trash(trash)


# --- the session --------------------------------------------------------------------------------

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
        from ..engine.personalise import PersonaliseConfig, PersonaliseJob  # torch, on the first step only
        from ..engine.reference_data import clip_from_arrays, split_held_out

        plan = self.plan
        self._base = models_registry.load(plan.model)
        train, val = split_held_out([clip_from_arrays(plan.samples, plan.face, plan.character)], VAL_FRACTION)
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
        from ..engine.personalise import save_personalised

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


# --- operators -----------------------------------------------------------------------------------

class THREEDIFACE_OT_learn_style(FrameRangeMixin, ModalSessionMixin, bpy.types.Operator):
    bl_idname = "threediface.learn_style"
    bl_label = "Learn Style"
    bl_description = ("Teach the chosen model the character's own speaking style from its face animation and the "
                      f"speech audio (preview range, else the scene's frame range; at least {MIN_SECONDS:.0f} s): "
                      "saves a new model in your models")
    bl_options = {'REGISTER'}

    style_name: bpy.props.StringProperty(name="Style Name", description="Name of the new model and its style; "
                                         "empty: the character's name + ' style'", options={'SKIP_SAVE'})
    params: bpy.props.EnumProperty(name="Adapt", description="Which part of the model learns", items=PARAM_ITEMS,
                                   default='DEFAULT')
    steps: bpy.props.IntProperty(name="Steps", description="Most fine-tuning steps (it stops sooner when the held-out "
                                 "part stops improving)", default=600, min=1, max=20000)
    _cancelled_message = "Learn Style cancelled: no model was saved."

    def _start(self, context) -> LearnSession | None:
        try:
            return start_session(make_plan(context, self.style_name, self.params, self.steps,
                                           self._explicit_range()))
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return None

    def _finish(self, context, session: LearnSession) -> set[str]:
        try:
            model_id, report = session.finish()
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        workflow.settings_of(context.scene).model_id = model_id
        loss = report["val_loss"]
        self.report({'INFO'}, f"Learned '{report['style']}' from {sum(report['reference_s'].values()):.0f} s in "
                              f"{report['seconds']:.0f} s (held-out loss {loss['before']:.3f} -> {loss['best']:.3f}); "
                              f"model '{model_id}' is now chosen")
        return {'FINISHED'}


_MODEL_ID_DESCRIPTION = "Installed model id (its folder name); empty: the scene's chosen model"


def _named_or_chosen(context, model_id: str) -> str:
    return model_id or workflow.settings_of(context.scene).model_id


class THREEDIFACE_OT_rename_model(bpy.types.Operator):
    bl_idname = "threediface.rename_model"
    bl_label = "Rename Model"
    bl_description = "Give one of your models (e.g. a learnt style) a new name"
    bl_options = {'REGISTER'}

    model_id: bpy.props.StringProperty(name="Model", description=_MODEL_ID_DESCRIPTION, options={'SKIP_SAVE'})
    new_name: bpy.props.StringProperty(name="New Name", description="The model's new name")

    def invoke(self, context, event):
        self.model_id = _named_or_chosen(context, self.model_id)
        try:
            folder = user_model_folder(self.model_id)
            self.new_name = self.new_name or models_registry.find_model(folder.name).name
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        try:
            new_id = rename_user_model(_named_or_chosen(context, self.model_id), self.new_name)
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Renamed the model to '{new_id}'")
        return {'FINISHED'}


class THREEDIFACE_OT_delete_model(bpy.types.Operator):
    bl_idname = "threediface.delete_model"
    bl_label = "Delete Model"
    bl_description = "Delete one of your models from disk (scenes that used it go back to the default model)"
    bl_options = {'REGISTER'}

    model_id: bpy.props.StringProperty(name="Model", description=_MODEL_ID_DESCRIPTION, options={'SKIP_SAVE'})

    def invoke(self, context, event):
        return context.window_manager.invoke_confirm(self, event)

    def execute(self, context):
        model_id = _named_or_chosen(context, self.model_id)
        try:
            all_gone = delete_user_model(model_id)
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        if all_gone:
            self.report({'INFO'}, f"Deleted the model '{model_id}'")
        else:
            self.report({'WARNING'}, f"Deleted the model '{model_id}'; some of its files could not be removed yet "
                                     "and stay in a hidden folder of your models until a later listing removes them.")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_learn_style, THREEDIFACE_OT_rename_model, THREEDIFACE_OT_delete_model)
