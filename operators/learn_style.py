"""Learn Style, Rename Model and Delete Model (app/learn_style.py and app/user_models.py do the work).

Like Generate, one code path: execute() (background mode, scripts) drains the session at once,
invoke() runs it as a modal operator on a window timer with progress in the sidebar until it
finishes or ESC / the Cancel button stops it. A cancelled run saves nothing.
Rename Model and Delete Model act on models in the user folder only (never the shipped default).
"""
import bpy

from ..app import models_folder
from ..app.learn_style import DEFAULT_STEPS, PARAM_ITEMS, LearnSession, make_plan, start_session
from ..app.planning import MIN_SECONDS
from ..app.scene import settings_of
from ..app.user_models import delete_user_model, rename_user_model, user_model_folder
from .modal_session import FrameRangeMixin, ModalSessionMixin
from .reporting import reports_user_errors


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
                                 "part stops improving)", default=DEFAULT_STEPS, min=1, max=20000)
    _cancelled_message = "Learn Style cancelled: no model was saved."

    @reports_user_errors(cancelled=None)
    def _start(self, context) -> LearnSession | None:
        return start_session(make_plan(context, self.style_name, self.params, self.steps,
                                       self._explicit_range()))

    @reports_user_errors
    def _finish(self, context, session: LearnSession) -> set[str]:
        model_id, report = session.finish()
        settings_of(context.scene).model_id = model_id
        loss = report["val_loss"]
        self.report({'INFO'}, f"Learned '{report['style']}' from {sum(report['reference_s'].values()):.0f} s in "
                              f"{report['seconds']:.0f} s (held-out loss {loss['before']:.3f} -> {loss['best']:.3f}); "
                              f"model '{model_id}' is now chosen")
        return {'FINISHED'}


_MODEL_ID_DESCRIPTION = "Installed model id (its folder name); empty: the scene's chosen model"


def _named_or_chosen(context, model_id: str) -> str:
    return model_id or settings_of(context.scene).model_id


class THREEDIFACE_OT_rename_model(bpy.types.Operator):
    bl_idname = "threediface.rename_model"
    bl_label = "Rename Model"
    bl_description = "Give one of your models (e.g. a learnt style) a new name"
    bl_options = {'REGISTER'}

    model_id: bpy.props.StringProperty(name="Model", description=_MODEL_ID_DESCRIPTION, options={'SKIP_SAVE'})
    new_name: bpy.props.StringProperty(name="New Name", description="The model's new name")

    @reports_user_errors
    def invoke(self, context, event):
        self.model_id = _named_or_chosen(context, self.model_id)
        folder = user_model_folder(self.model_id)
        self.new_name = self.new_name or models_folder.find_model(folder.name).name
        return context.window_manager.invoke_props_dialog(self)

    @reports_user_errors
    def execute(self, context):
        new_id = rename_user_model(_named_or_chosen(context, self.model_id), self.new_name)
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

    @reports_user_errors
    def execute(self, context):
        model_id = _named_or_chosen(context, self.model_id)
        all_gone = delete_user_model(model_id)
        if all_gone:
            self.report({'INFO'}, f"Deleted the model '{model_id}'")
        else:
            self.report({'WARNING'}, f"Deleted the model '{model_id}'; some of its files could not be removed yet "
                                     "and stay in a hidden folder of your models until a later listing removes them.")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_learn_style, THREEDIFACE_OT_rename_model, THREEDIFACE_OT_delete_model)
