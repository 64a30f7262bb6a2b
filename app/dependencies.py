"""Optional Python packages the engine needs: what is present, and an installer for end users.

Blender ships numpy but not torch, soundfile, soxr or safetensors. torch is far too large to
bundle as a wheel, so an animator installs these once, from the preferences or
`blender --command threediface deps --install`, with Blender's own Python into the extension's user
folder (never into Blender's install), binary wheels only: no source archive is ever built, so
no code runs at install time. register() puts that folder on sys.path.
Nothing here imports torch at module import time: Blender loads this module at start-up.
"""
import dataclasses
import importlib
import importlib.metadata
import importlib.util
import os
import re
import subprocess
import sys
import urllib.parse
from pathlib import Path

import bpy

from ..engine.core.errors import UserError
from .extension import ADDON_PACKAGE

@dataclasses.dataclass(frozen=True)
class Dependency:
    import_name: str
    requirement: str  # pinned to the version the engine is tested with (requirements/dev.txt)
    purpose: str
    optional: bool = False  # the engine runs without it; only the feature in `purpose` needs it

    @property
    def distribution(self) -> str:
        return re.split(r"[=<>!~;\[ ]", self.requirement, maxsplit=1)[0]


# The one list of what an end user installs.
DEPENDENCIES = (
    Dependency("torch", "torch==2.13.0", "runs the diffusion models"),
    Dependency("soundfile", "soundfile==0.13.1", "reads wav, flac, ogg and mp3"),
    Dependency("soxr", "soxr==0.5.0.post1", "resamples audio"),
    Dependency("safetensors", "safetensors==0.6.2", "loads model weights"),
    Dependency("pocketsphinx", "pocketsphinx==5.1.1", "aligns transcripts (optional)", optional=True),
)


@dataclasses.dataclass(frozen=True)
class DependencyStatus:
    dependency: Dependency
    version: str | None  # None: not importable
    in_extension_folder: bool  # installed by our installer rather than shipped with Blender

    @property
    def present(self) -> bool:
        return self.version is not None


def user_site_packages() -> str:
    """The extension's own site-packages folder; it survives extension upgrades."""
    return bpy.utils.extension_path_user(ADDON_PACKAGE, path="site-packages", create=True)


def add_user_site_packages() -> None:
    # Appended, not prepended: Blender's own packages (numpy above all) must win.
    folder = user_site_packages()
    if folder not in sys.path:
        sys.path.append(folder)


def remove_user_site_packages() -> None:
    folder = user_site_packages()
    while folder in sys.path:
        sys.path.remove(folder)


def _status(dependency: Dependency) -> DependencyStatus:
    # find_spec and metadata only: importing torch here would cost seconds at every redraw.
    spec = importlib.util.find_spec(dependency.import_name)
    if spec is None:
        return DependencyStatus(dependency, None, False)
    try:
        version = importlib.metadata.version(dependency.distribution)
    except importlib.metadata.PackageNotFoundError:
        version = "unknown version"
    origin = os.path.realpath(spec.origin or "")
    inside = origin.startswith(os.path.realpath(user_site_packages()) + os.sep)
    return DependencyStatus(dependency, version, inside)


def dependency_report() -> list[DependencyStatus]:
    return [_status(dependency) for dependency in DEPENDENCIES]


def missing_dependencies() -> list[Dependency]:
    """The required dependencies that are not importable (optional ones never block the engine)."""
    return [status.dependency for status in dependency_report()
            if not status.present and not status.dependency.optional]


@dataclasses.dataclass(frozen=True)
class ComputeDevice:
    kind: str  # "cuda", "mps" or "cpu": the torch device the engine would run on
    description: str


_checked_device: ComputeDevice | None = None


def checked_compute_device() -> ComputeDevice | None:
    """The result of the last check_compute_device(), or None if not checked in this session."""
    return _checked_device


def check_compute_device() -> ComputeDevice:
    """Import torch (seconds, so only on request) and find the best device it can use."""
    global _checked_device
    if importlib.util.find_spec("torch") is None:
        raise UserError("PyTorch is not installed: use Install Dependencies in the 3DiFACE preferences.")
    try:
        import torch
    except (ImportError, OSError) as error:
        raise UserError(f"PyTorch is installed but fails to load ({error}): "
                        "reinstall the dependencies.") from error

    if torch.cuda.is_available():
        device = ComputeDevice("cuda", torch.cuda.get_device_name(0))
    elif torch.backends.mps.is_available():
        device = ComputeDevice("mps", "Apple GPU (Metal)")
    else:
        device = ComputeDevice("cpu", f"CPU, {torch.get_num_threads()} threads")
    _checked_device = device
    return device


# Where pip downloads from when Online Access is on and the Package Index field is empty.
DEFAULT_INDEX_URL = "https://pypi.org/simple"

# pip's own options, the same for every run: Blender's Python in isolated mode (no PYTHON*
# variables, no user site), pip ignoring its environment and user config, never asking, and wheels
# only, so nothing is ever built (a source archive's build backend is code). There is no
# --no-build-isolation: with nothing built there is nothing to isolate. --no-cache-dir keeps pip
# from writing to the user's cache outside the extension's folder.
PIP_FIXED_OPTIONS = ("--isolated", "--no-input", "--disable-pip-version-check", "--only-binary=:all:",
                     "--no-cache-dir", "--upgrade")

# A requirement is a PEP 508 name, optional extras and optional PEP 440 version specifiers; no URLs,
# paths, options or environment markers (none of the dependencies needs one).
_NAME = r"[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?"
_SPECIFIER = r"(?:~=|==|!=|<=|>=|<|>)[A-Za-z0-9][A-Za-z0-9.!+_-]*(?:\.\*)?"
_REQUIREMENT = re.compile(rf"({_NAME})(?:\[{_NAME}(?:,{_NAME})*\])?(?:{_SPECIFIER}(?:,{_SPECIFIER})*)?")
# pip takes a name ending like an archive for a file next to it, so such names are refused.
_ARCHIVE_SUFFIXES = (".whl", ".zip", ".tar", ".gz", ".tgz", ".bz2", ".tbz", ".xz", ".txz", ".tlz", ".lz", ".lzma")


def _shown(text: str, limit: int = 60) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "…")


def validated_requirement(entry: str) -> str:
    """`entry` when it is a plain requirement (torch, soxr==0.5.0.post1, transformers[torch]>=4.40)."""
    match = _REQUIREMENT.fullmatch(entry)
    if match is None or match.group(1).lower().endswith(_ARCHIVE_SUFFIXES):
        raise UserError(f"{_shown(entry)} is not a package requirement: name packages like soxr or "
                        "torch==2.13.0 (no options, paths, links or markers).")
    return entry


def validated_requirements(entries: list[str]) -> list[str]:
    """All of `entries`, each validated; the first bad one is named."""
    if not entries:
        raise UserError("No packages were named to install.")
    return [validated_requirement(entry) for entry in entries]


def validated_index_url(url: str) -> str:
    """`url` when it is a plain https address of a package index."""
    try:
        parts = urllib.parse.urlsplit(url)
        usable = parts.scheme == "https" and bool(parts.hostname) and parts.port != 0
    except ValueError:  # an unparsable host or port
        usable = False
    if not usable or any(char.isspace() or not char.isprintable() for char in url):
        raise UserError(f"The Package Index must be an https:// address such as "
                        f"https://download.pytorch.org/whl/cpu, not {_shown(url)}.")
    return url


def pip_environment(environ: dict[str, str] | None = None) -> dict[str, str]:
    """The environment pip runs in: the caller's, less every variable pip or Python would obey,
    with a PATH of Python's own folder only."""
    environ = os.environ if environ is None else environ
    kept = {name: value for name, value in environ.items()
            if not name.upper().startswith(("PIP_", "PYTHON")) and name.upper() != "PATH"}
    # --isolated still reads the machine-wide pip.conf files; os.devnull here makes pip read none.
    kept["PIP_CONFIG_FILE"] = os.devnull
    # Installing wheels needs no other program, and pip would run any `rustc` on the PATH (for its
    # user agent), which may write to the user's home folder.
    kept["PATH"] = os.path.dirname(sys.executable)
    return kept


def pip_install_command(requirements: list[str], target: str, *, wheel_dir: str = "",
                        index_url: str = "", constraints_file: str = "") -> list[str]:
    """pip run by Blender's own Python, writing only into `target`, from the local wheel folder when
    one is given (nothing fetched) and otherwise from `index_url` (PyPI when empty)."""
    if wheel_dir:
        source = ["--no-index", "--find-links", wheel_dir]
    else:
        source = ["--index-url", validated_index_url(index_url or DEFAULT_INDEX_URL)]
    constraints = ["--constraint", constraints_file] if constraints_file else []
    # "--" ends pip's options: whatever follows is read as a requirement, never as an option.
    return [sys.executable, "-I", "-m", "pip", "install", *PIP_FIXED_OPTIONS, "--target", target,
            *constraints, *source, "--", *validated_requirements(list(requirements))]


def files_pip_skips(wheel_dir: str) -> list[str]:
    """The files in the wheel folder that are not wheels (source archives among them): pip, binary
    only, never installs or builds them, and the user is told which they were."""
    # A name with a line break or other unprintable character is shown quoted, on one line.
    return sorted(entry.name if entry.name.isprintable() else repr(entry.name) for entry in os.scandir(wheel_dir)
                  if entry.is_file() and not entry.name.endswith(".whl"))


def skipped_files_clause(names: list[str], limit: int = 5) -> str:
    """'the Local Wheel Folder's a.tar.gz and b.zip are not wheels, skipped and never built' ('' for none)."""
    if not names:
        return ""
    shown = names[:limit] + ([f"{len(names) - limit} more"] if len(names) > limit else [])
    listed = shown[0] if len(shown) == 1 else ", ".join(shown[:-1]) + " and " + shown[-1]
    verb = "is not a wheel" if len(names) == 1 else "are not wheels"
    return f"the Local Wheel Folder's {listed} {verb}, skipped and never built"


def _write_blender_constraints(folder: str) -> str:
    # pip --target ignores what Blender already has; pinning Blender's numpy keeps the resolver
    # from choosing packages that need another numpy than the one Blender loads.
    import numpy

    path = os.path.join(folder, "blender-constraints.txt")
    Path(path).write_text(f"numpy=={numpy.__version__}\n")
    return path


class PipInstall:
    """One pip run in a child process. poll() never blocks, so a modal operator keeps the UI alive."""

    def __init__(self, command: list[str], log_path: str, skipped: tuple[str, ...] = ()):
        self.command = command
        self.log_path = log_path
        self.skipped = list(skipped)  # files of the wheel folder pip will not touch (not wheels)
        with open(log_path, "w") as log:
            # cwd is the extension's own folder, so nothing relative can point at the user's files.
            self._process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                             stdin=subprocess.DEVNULL, env=pip_environment(),
                                             cwd=os.path.dirname(log_path))

    def poll(self) -> int | None:
        return self._process.poll()

    def wait(self, timeout: float | None = None) -> int:
        return self._process.wait(timeout)

    def terminate(self) -> None:
        self._process.terminate()
        self._process.wait()

    def last_line(self) -> str:
        lines = Path(self.log_path).read_text(errors="replace").strip().splitlines()
        return lines[-1] if lines else ""

    def _clauses(self, *clauses: str) -> str:
        # The sentence's parts after the first, with the skipped files, if any, before the log.
        skipped = skipped_files_clause(self.skipped)
        return "".join(f"; {clause}" for clause in (skipped, *clauses) if clause)

    def failure_message(self) -> str:
        """One sentence for the user about a failed run, pointing at the full log."""
        lines = Path(self.log_path).read_text(errors="replace").strip().splitlines()
        errors = [line for line in lines if line.startswith("ERROR")]
        reason = (errors or lines or ["pip printed nothing"])[-1].removeprefix("ERROR: ").rstrip(".")
        return f"Installing dependencies failed ({reason}){self._clauses(f'the full log is {self.log_path}')}."

    def success_message(self) -> str:
        return f"3DiFACE dependencies installed into {user_site_packages()}{self._clauses()}."

    def unusable_message(self, failures: list[str]) -> str:
        verb = "does" if len(failures) == 1 else "do"
        return (f"The install finished but {', '.join(failures)} {verb} not import, so the "
                f"dependencies are not usable{self._clauses(f'the full log is {self.log_path}')}.")


_running_install: PipInstall | None = None


def running_install() -> PipInstall | None:
    """The install that has started and not yet finished, if any (the UI shows its progress)."""
    return _running_install


def _package_source(wheel_dir: str, index_url: str) -> tuple[str, str]:
    """(wheel folder, index URL) for pip: the local folder whenever one is set, so nothing is
    fetched; the index only with Blender's online access allowed."""
    if wheel_dir:
        if not os.path.isdir(wheel_dir):
            raise UserError(f"The Local Wheel Folder {wheel_dir} is not an existing folder.")
        return os.path.abspath(wheel_dir), ""  # absolute: pip runs in another folder
    if not bpy.app.online_access:
        raise UserError("Online access is off in Blender (Preferences > System > Network): "
                        "allow it, or set a local wheel folder to install from.")
    return "", validated_index_url(index_url or DEFAULT_INDEX_URL)


def start_install(requirements: list[str] | None = None, *, wheel_dir: str = "",
                  index_url: str = "") -> PipInstall:
    """Start installing `requirements` (default: the pinned DEPENDENCIES) into user_site_packages().

    Everything the user typed is checked before pip starts. A local wheel folder works offline;
    anything else needs Blender's online access allowed.
    """
    global _running_install
    if _running_install is not None:
        raise UserError("An installation of dependencies is already running.")
    if requirements is None:
        requirements = [dependency.requirement for dependency in DEPENDENCIES]
    requirements = validated_requirements(requirements)
    wheel_dir, index_url = _package_source(wheel_dir, index_url)
    data_folder = bpy.utils.extension_path_user(ADDON_PACKAGE, create=True)
    command = pip_install_command(
        requirements, user_site_packages(), wheel_dir=wheel_dir, index_url=index_url,
        constraints_file=_write_blender_constraints(data_folder))
    skipped = tuple(files_pip_skips(wheel_dir)) if wheel_dir else ()
    _running_install = PipInstall(command, os.path.join(data_folder, "pip-install.log"), skipped)
    return _running_install


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return text[0].rstrip(".")[:120] if text else type(error).__name__


def import_failures() -> list[str]:
    """'module (reason)' for each required dependency that does not import now."""
    failures = []
    for dependency in DEPENDENCIES:
        if dependency.optional:
            continue
        try:
            importlib.import_module(dependency.import_name)
        except Exception as error:  # a broken wheel fails in any way: missing library, bad code
            failures.append(f"{dependency.import_name} ({_first_line(error)})")
    return failures


def finish_install(run: PipInstall) -> str:
    """Make a successful run's packages importable now and return the sentence for the user; raise
    UserError for a failed run, or one after which a required module does not import."""
    global _running_install
    _running_install = None
    if run.poll() != 0:
        raise UserError(run.failure_message())
    add_user_site_packages()
    importlib.invalidate_caches()
    failures = import_failures()
    if failures:
        raise UserError(run.unusable_message(failures))
    return run.success_message()


def cancel_install(run: PipInstall) -> None:
    """Stop pip; packages it had not finished may be left half-copied, a later install replaces them."""
    global _running_install
    _running_install = None
    run.terminate()


def install(requirements: list[str] | None = None, *, wheel_dir: str = "", index_url: str = "") -> str:
    """Install synchronously (background mode and the batch command); the sentence for the user."""
    run = start_install(requirements, wheel_dir=wheel_dir, index_url=index_url)
    run.wait()
    return finish_install(run)
