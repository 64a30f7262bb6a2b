"""One way for an operator to report a user error: an ERROR report with its one sentence, then cancel."""
import functools

import bpy

from ..app import UserError


def report_error(operator: bpy.types.Operator, error: UserError) -> None:
    operator.report({'ERROR'}, str(error))


def reports_user_errors(method=None, *, cancelled=frozenset({'CANCELLED'})):
    """Decorate an operator method (execute, invoke, a modal session's _start / _finish): a
    UserError it raises is reported and the method returns `cancelled` ({'CANCELLED'}; None for
    _start, which means no session started)."""
    def decorate(function):
        @functools.wraps(function)
        def wrapped(self, *args, **kwargs):
            try:
                return function(self, *args, **kwargs)
            except UserError as error:
                report_error(self, error)
                return None if cancelled is None else set(cancelled)
        return wrapped
    return decorate(method) if method is not None else decorate
