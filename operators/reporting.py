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
    def guarded(operator, function, args):
        try:
            return function(operator, *args)
        except UserError as error:
            report_error(operator, error)
            return None if cancelled is None else set(cancelled)

    def decorate(function):
        # Blender checks the argument count of execute / invoke, so the wrapper spells them out.
        if function.__code__.co_argcount == 2:
            def wrapped(self, context):
                return guarded(self, function, (context,))
        else:
            def wrapped(self, context, other):
                return guarded(self, function, (context, other))
        return functools.wraps(function)(wrapped)
    return decorate(method) if method is not None else decorate
