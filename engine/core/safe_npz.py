""".npz archives from user-supplied paths, read without letting them exhaust memory.

`np.load` trusts an archive: a member's .npy header may declare a terabyte shape (numpy allocates
it before reading a byte), and a small zip member may inflate to gigabytes. Here the zip
directory's declared sizes are checked against a byte budget before anything is decompressed,
then each member's .npy header is read and its array size bounded before the array is loaded.
Python objects (pickled arrays) are refused. Every problem is one UserError sentence.
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np

from .errors import UserError
from .safe_paths import regular_file

_MiB = 1 << 20
_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def load_npz(path: str | Path, what: str, max_entry_bytes: int, max_total_bytes: int) -> dict[str, np.ndarray]:
    """The arrays of an .npz file by name; no member may exceed `max_entry_bytes`, nor all of them
    together `max_total_bytes`, whether declared by the zip directory or by an .npy header."""
    path = regular_file(path, what)
    try:
        with zipfile.ZipFile(path) as archive:
            members = [info for info in archive.infolist() if not info.is_dir()]
            _check_declared_sizes(members, path, what, max_entry_bytes, max_total_bytes)
            for info in members:
                _check_npy_header(archive, info, path, what, max_entry_bytes)
            return {_array_name(info.filename): _read_member(archive, info) for info in members}
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError):
        raise UserError(f"The {what} '{path}' is damaged or not an .npz file.") from None


def _array_name(member: str) -> str:
    return member[:-4] if member.endswith(".npy") else member


def _check_declared_sizes(members, path: Path, what: str, max_entry_bytes: int, max_total_bytes: int) -> None:
    # The directory's sizes bound what decompression yields: zipfile stops a member at file_size.
    biggest = max(members, key=lambda info: info.file_size, default=None)
    if biggest is not None and biggest.file_size > max_entry_bytes:
        raise UserError(f"The {what} '{path}' was refused: its entry {_array_name(biggest.filename)} unpacks to "
                        f"{biggest.file_size / _MiB:.0f} MiB, more than the {max_entry_bytes / _MiB:.0f} MiB allowed.")
    total = sum(info.file_size for info in members)
    if total > max_total_bytes:
        raise UserError(f"The {what} '{path}' was refused: it unpacks to {total / _MiB:.0f} MiB, more than the "
                        f"{max_total_bytes / _MiB:.0f} MiB allowed.")


def _check_npy_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path, what: str,
                      max_entry_bytes: int) -> None:
    """The member's declared array must be plain numbers and fit both the budget and the member."""
    with archive.open(info) as handle:
        reader = _HEADER_READERS.get(np.lib.format.read_magic(handle))
        if reader is None:
            raise ValueError("unknown .npy version")
        shape, _, dtype = reader(handle)
    if dtype.hasobject:
        raise UserError(f"The {what} '{path}' was refused: it stores Python objects, which a data file never needs.")
    nbytes = math.prod(shape) * dtype.itemsize
    name = _array_name(info.filename)
    if nbytes > max_entry_bytes:
        raise UserError(f"The {what} '{path}' was refused: its entry {name} declares the shape {shape}, "
                        f"{nbytes / _MiB:.0f} MiB, more than the {max_entry_bytes / _MiB:.0f} MiB allowed.")
    if nbytes > info.file_size:
        raise UserError(f"The {what} '{path}' is damaged: its entry {name} declares more values than it holds.")


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with archive.open(info) as handle:
        return np.lib.format.read_array(handle, allow_pickle=False)
