"""What a file tree looks like on disk, to prove an operation touched nothing it should not.

`tree_state(root)` records every entry below `root` (links not followed): its kind, size,
modification time and, for files, a hash of the bytes. Two states compare equal only if no file
was created, deleted, moved, rewritten or re-timed.
"""
from __future__ import annotations

import hashlib
import os
import stat


def tree_state(root) -> dict[str, tuple]:
    found = {}
    for folder, folders, files in os.walk(root, followlinks=False):
        for name in folders + files:
            path = os.path.join(folder, name)
            info = os.lstat(path)
            key = os.path.relpath(path, root)
            if stat.S_ISREG(info.st_mode):
                with open(path, "rb") as handle:
                    digest = hashlib.sha1(handle.read()).hexdigest()
                found[key] = ("file", info.st_size, info.st_mtime_ns, digest)
            elif stat.S_ISLNK(info.st_mode):
                found[key] = ("link", os.readlink(path))
            elif stat.S_ISDIR(info.st_mode):
                found[key] = ("folder", info.st_mode & 0o7777)
            else:
                found[key] = ("other", stat.S_IFMT(info.st_mode))
    return found


def tree_changes(before: dict, after: dict) -> list[str]:
    """Readable differences between two states (for assertion messages); empty when equal."""
    return ([f"added {key}" for key in sorted(set(after) - set(before))]
            + [f"removed {key}" for key in sorted(set(before) - set(after))]
            + [f"changed {key}" for key in sorted(set(before) & set(after)) if before[key] != after[key]])
