"""What the modal operators that step a long job (Generate, Regenerate Range, Learn Style) share.

A session offers `advance(seconds) -> done`, `fraction`, `status` and `close()`; the operator
defines `_start(context) -> session | None` and `_finish(context, session) -> set`. execute()
(background mode, scripts, the batch command) drains the session at once; invoke() starts the
same session and modal() advances it on a window timer, drawing progress in the sidebar, until
it finishes or ESC / the Cancel button stops it. Both end in the same _finish().
"""
import bpy

from ..app import FrameRange, UserError
from .reporting import report_error

_TIMER_SECONDS = 0.05
_STEP_BUDGET_SECONDS = 0.1  # engine work per timer tick: the UI stays responsive between ticks
_UNDO_KEYS = {'Z', 'Y'}


def run_state(context: bpy.types.Context):
    return context.window_manager.threediface_run


def redraw_sidebars(context: bpy.types.Context) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()


class FrameRangeMixin:
    """Optional range_start/range_end properties for scripts; unset, the scene's ranges apply."""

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

    def _explicit_range(self) -> FrameRange | None:
        given = [self.properties.is_property_set(name) for name in ("range_start", "range_end")]
        if any(given) and not all(given):
            raise UserError("Give both range_start and range_end, or neither.")
        if not any(given):
            return None
        return FrameRange(self.range_start, self.range_end)


class ModalSessionMixin:
    """execute / invoke / modal / cancel over a session; subclasses set `_cancelled_message`."""

    _cancelled_message = "Cancelled: nothing was changed."

    def execute(self, context):
        session = self._start(context)
        if session is None:
            return {'CANCELLED'}
        try:
            session.advance()
            return self._finish(context, session)
        except UserError as error:
            report_error(self, error)
            return {'CANCELLED'}
        finally:
            session.close()

    def invoke(self, context, event):
        if run_state(context).running:
            self.report({'ERROR'}, "3DiFACE is busy: wait for the running job to finish or cancel it first.")
            return {'CANCELLED'}
        self._session = self._start(context)
        if self._session is None:
            return {'CANCELLED'}
        state = run_state(context)
        state.running, state.cancel_requested, state.progress = True, False, 0.0
        state.status = self._session.status
        self._timer = context.window_manager.event_timer_add(_TIMER_SECONDS, window=context.window)
        context.window_manager.modal_handler_add(self)
        redraw_sidebars(context)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        try:
            if event.type == 'ESC' or run_state(context).cancel_requested:
                self._end(context)
                self.report({'WARNING'}, self._cancelled_message)
                return {'CANCELLED'}
            if event.type == 'TIMER' and event.timer == self._timer:
                return self._tick(context)
            if event.type in _UNDO_KEYS and (event.ctrl or event.oskey):
                return {'RUNNING_MODAL'}  # undo now would pull the scene out from under the run
            return {'PASS_THROUGH'}
        except Exception:
            self._end(context)
            raise

    def _tick(self, context) -> set[str]:
        try:
            done = self._session.advance(_STEP_BUDGET_SECONDS)
        except UserError as error:
            self._end(context)
            report_error(self, error)
            return {'CANCELLED'}
        state = run_state(context)
        state.progress, state.status = self._session.fraction, self._session.status
        redraw_sidebars(context)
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
        redraw_sidebars(context)

