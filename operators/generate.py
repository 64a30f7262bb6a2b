"""Generate and Regenerate Range: one modal operator code path over a GenerationSession.

The stepping (execute drains, invoke/modal run on a timer) is operators/modal_session.py.
Blender pushes the undo step when the operator finishes, so Ctrl+Z removes the takes; a
cancelled run has written nothing.
"""
import bpy

from ..app import generate, transcript
from .modal_session import FrameRangeMixin, ModalSessionMixin, run_state
from .reporting import reports_user_errors


class _GenerationOperator(FrameRangeMixin, ModalSessionMixin):
    """The shared code path; subclasses set `mode`."""

    bl_options = {'REGISTER', 'UNDO'}
    mode = generate.GENERATE
    _cancelled_message = "Generation cancelled: nothing was changed."

    @reports_user_errors(cancelled=None)
    def _start(self, context):
        return generate.start_session(generate.make_plan(context, self.mode, self._explicit_range()))

    @reports_user_errors
    def _finish(self, context, session) -> set[str]:
        takes = session.finish()
        self.report({'INFO'}, f"Made {len(takes)} take{'s' if len(takes) > 1 else ''}: "
                              + ", ".join(take.name for take in takes))
        for level, text in session.report_lines():  # a vertex-space model's FLAME fit error, drivers added
            self.report({level}, text)
        if session.transcript is not None:  # last, so the status bar shows whether it was used
            for level, text in transcript.report_lines(session.transcript.record()):
                self.report({level}, text)
        return {'FINISHED'}


class THREEDIFACE_OT_generate(_GenerationOperator, bpy.types.Operator):
    bl_idname = "threediface.generate"
    bl_label = "Generate Takes"
    bl_description = ("Animate the character's face and head from the speech audio: makes new takes "
                      "(one action each) for the whole clip, or the preview range when it is on")
    mode = generate.GENERATE


class THREEDIFACE_OT_regenerate_range(_GenerationOperator, bpy.types.Operator):
    bl_idname = "threediface.regenerate_range"
    bl_label = "Regenerate Range"
    bl_description = ("Remake a frame range of the active take as new takes: frames outside the range stay as "
                      "they are and your own keys inside it are kept exactly (preview range, else the range fields)")
    mode = generate.REGENERATE


class THREEDIFACE_OT_cancel_generation(bpy.types.Operator):
    bl_idname = "threediface.cancel_generation"
    bl_label = "Cancel Generation"
    bl_description = "Stop the running generation; the file stays exactly as it was before it started"

    @classmethod
    def poll(cls, context):
        return run_state(context).running

    def execute(self, context):
        run_state(context).cancel_requested = True  # the modal operator stops on its next event
        return {'FINISHED'}


classes = (THREEDIFACE_OT_generate, THREEDIFACE_OT_regenerate_range, THREEDIFACE_OT_cancel_generation)
