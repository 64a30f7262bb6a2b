"""The extension's Python package, whichever module asks, and its one message for a missing package."""
from __future__ import annotations

from contextlib import contextmanager

from ..engine.core.errors import UserError

# This module is <add-on>.app.extension: the add-on is the package above app/, e.g.
# "bl_ext.user_default.threediface" when installed, "threediface" in the in-process tests.
ADDON_PACKAGE = __package__.rpartition(".")[0]


@contextmanager
def engine_imports():
    """Turn a missing optional package (torch, soundfile, ...) into one sentence for the user."""
    try:
        yield
    except ModuleNotFoundError as error:
        raise UserError(f"The Python package '{error.name}' is missing: install the dependencies in the "
                        "3DiFACE preferences (Edit > Preferences > Add-ons > 3DiFACE).") from None
