"""Optional Python packages the engine needs: what is present, and an installer for end users.

Blender ships numpy but not torch, soundfile, soxr or safetensors. torch is far too large to
bundle as a wheel, so an animator installs these once, from the preferences or
`blender --command threediface deps --install`, with Blender's own Python into the extension's user
folder (never into Blender's install). register() puts that folder on sys.path.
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
from pathlib import Path

import bpy

from .engine.core.errors import UserError

ADDON_PACKAGE = __package__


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


def pip_install_command(requirements: list[str], target: str, *, wheel_dir: str = "",
                        index_url: str = "", constraints_file: str = "") -> list[str]:
    """pip run by Blender's own Python, writing only into `target`."""
    command = [sys.executable, "-m", "pip", "install", "--disable-pip-version-check",
               "--no-input", "--upgrade", "--target", target]
    if wheel_dir:
        command += ["--no-index", "--find-links", wheel_dir]
    elif index_url:
        command += ["--index-url", index_url]
    if constraints_file:
        command += ["--constraint", constraints_file]
    return command + list(requirements)


def _write_blender_constraints(folder: str) -> str:
    # pip --target ignores what Blender already has; pinning Blender's numpy keeps the resolver
    # from choosing packages that need another numpy than the one Blender loads.
    import numpy

    path = os.path.join(folder, "blender-constraints.txt")
    Path(path).write_text(f"numpy=={numpy.__version__}\n")
    return path


class PipInstall:
    """One pip run in a child process. poll() never blocks, so a modal operator keeps the UI alive."""

    def __init__(self, command: list[str], log_path: str):
        self.command = command
        self.log_path = log_path
        with open(log_path, "w") as log:
            self._process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                             stdin=subprocess.DEVNULL)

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

    def failure_message(self) -> str:
        """One sentence for the user about a failed run, pointing at the full log."""
        lines = Path(self.log_path).read_text(errors="replace").strip().splitlines()
        errors = [line for line in lines if line.startswith("ERROR")]
        reason = (errors or lines or ["pip printed nothing"])[-1].rstrip(".")
        return f"Installing dependencies failed ({reason}); the full log is {self.log_path}."


_running_install: PipInstall | None = None


def running_install() -> PipInstall | None:
    """The install that has started and not yet finished, if any (the UI shows its progress)."""
    return _running_install


def start_install(requirements: list[str] | None = None, *, wheel_dir: str = "",
                  index_url: str = "") -> PipInstall:
    """Start installing `requirements` (default: the pinned DEPENDENCIES) into user_site_packages().

    A local wheel folder works offline; anything else needs Blender's online access allowed.
    """
    global _running_install
    if _running_install is not None:
        raise UserError("An installation of dependencies is already running.")
    if not wheel_dir and not bpy.app.online_access:
        raise UserError("Online access is off in Blender (Preferences > System > Network): "
                        "allow it, or set a local wheel folder to install from.")
    if wheel_dir and not os.path.isdir(wheel_dir):
        raise UserError(f"The wheel folder {wheel_dir} does not exist.")
    if requirements is None:
        requirements = [dependency.requirement for dependency in DEPENDENCIES]
    if not requirements:
        raise UserError("No packages were named to install.")
    data_folder = bpy.utils.extension_path_user(ADDON_PACKAGE, create=True)
    command = pip_install_command(
        requirements, user_site_packages(), wheel_dir=wheel_dir, index_url=index_url,
        constraints_file=_write_blender_constraints(data_folder))
    _running_install = PipInstall(command, os.path.join(data_folder, "pip-install.log"))
    return _running_install


def finish_install(run: PipInstall) -> None:
    """Make a successful run's packages importable now; raise UserError for a failed one."""
    global _running_install
    _running_install = None
    if run.poll() != 0:
        raise UserError(run.failure_message())
    add_user_site_packages()
    importlib.invalidate_caches()


def cancel_install(run: PipInstall) -> None:
    """Stop pip; packages it had not finished may be left half-copied, a later install replaces them."""
    global _running_install
    _running_install = None
    run.terminate()


def install(requirements: list[str] | None = None, *, wheel_dir: str = "", index_url: str = "") -> None:
    """Install synchronously (background mode and the batch command)."""
    run = start_install(requirements, wheel_dir=wheel_dir, index_url=index_url)
    run.wait()
    finish_install(run)


def run_cli(args: list[str]) -> int:
    """`blender --command threediface deps [--install [--wheels DIR] [--index-url URL] [PACKAGE ...]]`.

    Exit status: 0 when every required dependency is present, 2 when some are missing, 1 when
    installing failed.
    """
    import argparse

    parser = argparse.ArgumentParser(prog="blender --command threediface deps",
                                     description="Show or install the optional Python packages 3DiFACE needs.")
    parser.add_argument("--install", action="store_true", help="install the pinned packages (or the PACKAGEs named)")
    parser.add_argument("--wheels", default="", metavar="DIR", help="install offline from a folder of wheels")
    parser.add_argument("--index-url", default="", metavar="URL", help="package index instead of pip's default")
    parser.add_argument("packages", nargs="*", help="requirements instead of the pinned set")
    options = parser.parse_args(args)
    if options.install:
        try:
            install(options.packages or None, wheel_dir=options.wheels, index_url=options.index_url)
        except UserError as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
    for status in dependency_report():
        where = " (extension folder)" if status.in_extension_folder else ""
        absent = "missing (optional)" if status.dependency.optional else "missing"
        print(f"{status.dependency.import_name:12} {status.version or absent}{where}")
    print(f"site-packages: {user_site_packages()}")
    return 2 if missing_dependencies() else 0
