"""Dialogue in bulk: the lines of a folder, where each one's output goes, and the loop that makes
them one by one, skipping what is done and reporting a failure per file without stopping.

Both batch commands use it: `python -m engine batch` (files per line) and
`blender --command threediface batch` (takes, or files per line). Pure Python, no bpy, no torch.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import UserError
from .safe_paths import check_folder_name, check_writable_folder, resolve_inside

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")  # what engine.speech.audio decodes
MAX_LINES = 10_000


@dataclass(frozen=True)
class Line:
    """One audio file of the folder, its transcript (.txt beside it) if any, and its output."""

    audio: Path
    transcript: Path | None
    out: Path | None  # None: the line becomes a take, not a file

    @property
    def name(self) -> str:
        return self.audio.stem


@dataclass
class BatchOutcome:
    made: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)  # (line name, one sentence)

    @property
    def exit_status(self) -> int:
        return 1 if self.failed else 0

    def summary(self) -> str:
        return (f"{len(self.made)} made, {len(self.skipped)} skipped (already done), "
                f"{len(self.failed)} failed, of {len(self.made) + len(self.skipped) + len(self.failed)} lines.")


def dialogue_lines(folder: str | Path, out_dir: str | Path | None = None, suffix: str | None = None) -> list[Line]:
    """The audio files of `folder` (not its subfolders), sorted by name, with their outputs
    `out_dir/<stem><suffix>`, each resolved inside out_dir (made when missing)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"The dialogue folder '{folder}' does not exist or is not a folder.")
    try:
        entries = sorted(os.listdir(folder))
    except OSError as error:
        raise UserError(f"The dialogue folder '{folder}' could not be listed ({error.strerror or error}).") from None
    names = [n for n in entries if Path(n).suffix.lower() in AUDIO_SUFFIXES and not (folder / n).is_dir()]
    if not names:
        raise UserError(f"The dialogue folder '{folder}' holds no audio files ({', '.join(AUDIO_SUFFIXES)}).")
    if len(names) > MAX_LINES:
        raise UserError(f"The dialogue folder '{folder}' holds {len(names)} audio files; one batch makes at most {MAX_LINES}.")
    stems = [Path(n).stem for n in names]
    doubles = sorted({s for s in stems if stems.count(s) > 1})
    if doubles and out_dir is not None:
        raise UserError(f"Several audio files are called '{doubles[0]}' (different extensions) and would write the same output.")
    root = None if out_dir is None else check_writable_folder(out_dir, "output folder")
    if root is not None:
        root.mkdir(parents=True, exist_ok=True)
    lines = []
    for name in names:
        audio = folder / name
        text = audio.with_suffix(".txt")
        out = None if root is None else resolve_inside(root, check_folder_name(audio.stem + suffix, "output name"),
                                                       "output file")
        lines.append(Line(audio, text if text.is_file() else None, out))
    return lines


def run_lines(lines: list[Line], make: Callable[[Line], str], *, overwrite: bool = False,
              done: Callable[[Line], bool] | None = None, echo: Callable[[str], None] = print,
              warn: Callable[[str], None] = print) -> BatchOutcome:
    """Make each line with `make(line) -> what it wrote`; a line whose output exists (or `done`
    says so) is skipped unless `overwrite`; a UserError or a failure to decode stops that line only."""
    outcome = BatchOutcome()
    is_done = done or (lambda line: line.out is not None and line.out.exists())
    for number, line in enumerate(lines, start=1):
        prefix = f"[{number}/{len(lines)}] {line.audio.name}"
        if not overwrite and is_done(line):
            outcome.skipped.append(line.name)
            echo(f"{prefix}: skipped, already done")
            continue
        try:
            wrote = make(line)
        except UserError as error:
            outcome.failed.append((line.name, str(error)))
            warn(f"{prefix}: failed: {error}")
            continue
        outcome.made.append(line.name)
        echo(f"{prefix}: {wrote}")
    echo(outcome.summary())
    return outcome
