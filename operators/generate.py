"""Generate and Regenerate Range: one modal operator code path over a GenerationSession.

execute() (background mode, scripts, the batch command) drains the session at once; invoke()
starts the same session and modal() advances it on a window timer, drawing progress in the
sidebar, until it finishes or ESC / the Cancel button stops it. Both end in the same
_finish(). Blender pushes the undo step when the operator finishes, so Ctrl+Z removes the
takes; a cancelled run has written nothing.
"""
import bpy

from .. import generation, transcript_workflow
from ..engine.errors import UserError

_TIMER_SECONDS = 0.05
_STEP_BUDGET_SECONDS = 0.1  # engine work per timer tick: the UI stays responsive between ticks
_UNDO_KEYS = {'Z', 'Y'}


def run_state(context: bpy.types.Context):
    return context.window_manager.threediface_run


def _redraw_sidebars(context: bpy.types.Context) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()


class ModalSessionMixin:
    """Timer ticks, finishing and clean-up shared by the modal operators that step a session
    (`advance(seconds) -> done`, `fraction`, `status`, `close()`) and define `_finish`."""

    def _tick(self, context) -> set[str]:
        try:
            done = self._session.advance(_STEP_BUDGET_SECONDS)
        except UserError as error:
            self._end(context)
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        state = run_state(context)
        state.progress, state.status = self._session.fraction, self._session.status
        _redraw_sidebars(context)
        if not done:
            return {'RUNNING_MODAL'}
        result = self._finish(context, self._session)
        self._end(context)
        return result

    def cancel(self, context):
        """Blender calls this when it drops the modal handler (a file is loaded, the window closes)."""
        self._end(context)

    def _end(self, context) -> None:
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if getattr(self, "_session", None) is not None:
            self._session.close()
            self._session = None
        state = run_state(context)
        state.running, state.cancel_requested, state.progress, state.status = False, False, 0.0, ""
        _redraw_sidebars(context)


class _GenerationOperator(ModalSessionMixin):
    """The shared code path; subclasses set `mode`."""

    bl_options = {'REGISTER', 'UNDO'}
    mode = generation.GENERATE

    range_start: bpy.props.IntProperty(
        name="Range Start",
        description="First frame of the range (only when set, e.g. from a script; otherwise the scene's ranges apply)",
        options={'SKIP_SAVE'},
    )
    range_end: bpy.props.IntProperty(
        name="Range End",
        description="Last frame of the range (only when set, e.g. from a script; otherwise the scene's ranges apply)",
        options={'SKIP_SAVE'},
    )

    def _explicit_range(self) -> tuple[int, int] | None:
        given = [self.properties.is_property_set(name) for name in ("range_start", "range_end")]
        if any(given) and not all(given):
            raise UserError("Give both range_start and range_end, or neither.")
        if not any(given):
            return None
        if self.range_end < self.range_start:
            raise UserError(f"The range {self.range_start}-{self.range_end} ends before it starts.")
        return self.range_start, self.range_end

    def _start(self, context):
        try:
            return generation.start_session(generation.make_plan(context, self.mode, self._explicit_range()))
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return None

    def _finish(self, context, session) -> set[str]:
        try:
            takes = session.finish()
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Made {len(takes)} take{'s' if len(takes) > 1 else ''}: "
                              + ", ".join(take.name for take in takes))
        if session.transcript is not None:  # last, so the status bar shows whether it was used
            for level, text in transcript_workflow.report_lines(session.transcript.metadata()):
                self.report({level}, text)
        return {'FINISHED'}

    def execute(self, context):
        session = self._start(context)
        if session is None:
            return {'CANCELLED'}
        try:
            session.advance()
            return self._finish(context, session)
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        finally:
            session.close()

    def invoke(self, context, event):
        self._session = self._start(context)
        if self._session is None:
            return {'CANCELLED'}
        state = run_state(context)
        state.running, state.cancel_requested, state.progress = True, False, 0.0
        state.status = self._session.status
        self._timer = context.window_manager.event_timer_add(_TIMER_SECONDS, window=context.window)
        context.window_manager.modal_handler_add(self)
        _redraw_sidebars(context)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        try:
            if event.type == 'ESC' or run_state(context).cancel_requested:
                self._end(context)
                self.report({'WARNING'}, "Generation cancelled: nothing was changed.")
                return {'CANCELLED'}
            if event.type == 'TIMER' and event.timer == self._timer:
                return self._tick(context)
            if event.type in _UNDO_KEYS and (event.ctrl or event.oskey):
                return {'RUNNING_MODAL'}  # undo now would pull the scene out from under the run
            return {'PASS_THROUGH'}
        except Exception:
            self._end(context)
            raise


class THREEDIFACE_OT_generate(_GenerationOperator, bpy.types.Operator):
    bl_idname = "threediface.generate"
    bl_label = "Generate Takes"
    bl_description = ("Animate the character's face and head from the speech audio: makes new takes "
                      "(one action each) for the whole clip, or the preview range when it is on")
    mode = generation.GENERATE


class THREEDIFACE_OT_regenerate_range(_GenerationOperator, bpy.types.Operator):
    bl_idname = "threediface.regenerate_range"
    bl_label = "Regenerate Range"
    bl_description = ("Remake a frame range of the active take as new takes: frames outside the range stay as "
                      "they are and your own keys inside it are kept exactly (preview range, else the range fields)")
    mode = generation.REGENERATE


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
