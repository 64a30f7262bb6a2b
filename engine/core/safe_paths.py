"""The one place that turns a user-given name or path into a file-system path we may touch.

Every operator, CLI and loader that reads, writes, renames or deletes on a user's behalf goes
through these functions, so a name from an operator argument, a saved .blend, a model card or a
command line can never reach outside the folder it is meant for (models folder, user folder,
output folder), and a path that is not a plain file (a FIFO, a device, a link loop) is refused
with one sentence before anything opens it.
"""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from .errors import UserError

# Longer names are refused before they reach the file system (most allow 255 bytes per name).
MAX_NAME_CHARS = 120


def check_no_control_characters(text: str, what: str = "name") -> str:
    """`text` unless it holds a control character (a newline, a NUL, an escape...)."""
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in text):
        raise UserError(f"The {what} may not contain control characters.")
    return text


def check_folder_name(name: str, what: str = "name") -> str:
    """`name` as one plain folder or file name: no separators, no '..', no control characters."""
    if not isinstance(name, str) or not name.strip():
        raise UserError(f"The {what} is empty.")
    if len(name) > MAX_NAME_CHARS:
        raise UserError(f"The {what} is {len(name)} characters long; use at most {MAX_NAME_CHARS}.")
    check_no_control_characters(name, what)  # before the message below quotes the name
    if name in (".", "..") or any(sep in name for sep in ("/", "\\")) or ":" in name:
        raise UserError(f"The {what} '{name}' may not contain '/', '\\', ':' or be '.' or '..'.")
    return name


def _path_text(path: str | Path, what: str) -> str:
    text = os.fspath(path)
    if not isinstance(text, str) or not text.strip():
        raise UserError(f"The {what} is empty.")
    if "\x00" in text:  # the OS would raise ValueError on it
        raise UserError(f"The {what} contains a NUL character.")
    return text


def resolve_inside(root: str | Path, name: str | Path, what: str = "path") -> Path:
    """The real path of `name` taken relative to `root`, refused unless it stays inside `root`.

    `name` may be relative ('model_a', 'takes/line_01.wav') or absolute; either way the result,
    with every link resolved, must lie inside the real `root` (and not be `root` itself). The
    message never says whether the refused path exists, so it cannot be used to probe the disk.
    """
    text = _path_text(name, what)
    real_root = Path(os.path.realpath(root))
    try:
        resolved = Path(os.path.realpath(real_root / text))
    except (OSError, RuntimeError, ValueError):  # a link loop on some platforms
        raise UserError(f"The {what} '{text}' is outside {real_root}.") from None
    if resolved == real_root or real_root not in resolved.parents:
        raise UserError(f"The {what} '{text}' is outside {real_root}.")
    return resolved


def check_writable_folder(path: str | Path, what: str) -> Path:
    """The absolute `path` of a folder to write into, existing or still to be made, refused when it
    cannot be: empty, a NUL, or its nearest existing part is a file or not writable."""
    text = _path_text(path, what)
    folder = os.path.abspath(text)
    existing = folder
    while not os.path.lexists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing) or not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"The {what} '{text}' cannot be written: '{existing}' is not a writable folder.")
    return Path(folder)


def regular_file(path: str | Path, what: str, max_bytes: int | None = None) -> Path:
    """`path` if it names an existing regular file (links followed) of at most `max_bytes`.

    A FIFO, a device such as /dev/zero, a socket, a folder or a link loop each get their own
    sentence, so the user learns what is wrong instead of 'does not exist' or 'is empty'.
    """
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        if path.is_symlink():
            raise UserError(f"The {what} '{path}' is a link to something that does not exist.") from None
        raise UserError(f"The {what} '{path}' does not exist.") from None
    except (OSError, RuntimeError) as error:  # ELOOP, EACCES, ENAMETOOLONG
        if isinstance(error, RuntimeError) or error.errno == errno.ELOOP:
            raise UserError(f"The {what} '{path}' is a link that points back to itself.") from None
        raise UserError(f"The {what} '{path}' could not be read ({getattr(error, 'strerror', None) or error}).") from None
    mode = info.st_mode
    if stat.S_ISDIR(mode):
        raise UserError(f"The {what} '{path}' is a folder, not a file.")
    if not stat.S_ISREG(mode):
        kind = ("a named pipe (FIFO)" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
                else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
        raise UserError(f"The {what} '{path}' is {kind}, not a regular file.")
    if info.st_size == 0:
        raise UserError(f"The {what} '{path}' is empty (0 bytes).")
    if max_bytes is not None and info.st_size > max_bytes:
        raise UserError(f"The {what} '{path}' is {info.st_size / 2**20:.0f} MiB; the most this reads is "
                        f"{max_bytes / 2**20:.0f} MiB.")
    return path
