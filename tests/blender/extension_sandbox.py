"""Test harness: the extension built and installed the way a user does it, in a throw-away Blender.

- extension_zip(): the zip made by Blender's own builder from this repository, once per session.
- run_in_blender(code): a fresh Blender (the bpy module, as a subprocess of the same Python that
  runs the tests, so .venv tests Blender 5.0 and .venv45 tests 4.5) with a sandboxed user folder,
  the zip installed and enabled; runs `code` there and returns the value it passed to emit().
  run_blender_snippet(code) does the same and also returns the child's stdout and stderr.
- make_wheel(folder, name, version, source): a tiny pure-Python wheel, for offline installer tests.

A subprocess per sandbox because Blender reads BLENDER_USER_RESOURCES only when bpy is first
imported and keeps global state afterwards.

Inside the snippet these names are defined:
    bpy, emit(value)   emit a JSON-serialisable value; run_in_blender returns the last one
    ADDON_MODULE       "bl_ext.user_default.threediface"
    addon              the installed extension's module (None when install=False)
    install_seconds    wall time of installing and enabling the zip, or None
    zip_path           the installed zip
and this folder is on sys.path (for layout_probe and other in-Blender helpers).
"""
import atexit
import base64
import dataclasses
import functools
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
ADDON_ID = "threediface"
ADDON_MODULE = f"bl_ext.user_default.{ADDON_ID}"
RESULT_MARKER = "@@THREEDIFACE_RESULT@@ "


def blender_ext_cli() -> Path:
    """Blender's own extension validator and builder, shipped inside the bpy module."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise RuntimeError(f"{sys.executable} has no bpy module: run `make setup`")
    candidates = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not candidates:
        raise RuntimeError(f"blender_ext.py not found under {Path(spec.origin).parent}")
    return candidates[-1]


def run_blender_ext(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(blender_ext_cli()), *args],
                          capture_output=True, text=True, timeout=timeout)


def build_extension_zip(output_dir: Path) -> Path:
    """`<output_dir>/threediface-<version>.zip`, as Blender's builder names it."""
    manifest = tomllib.loads((REPO_ROOT / "blender_manifest.toml").read_text())
    zip_path = Path(output_dir) / f"{ADDON_ID}-{manifest['version']}.zip"
    result = run_blender_ext("build", "--source-dir", str(REPO_ROOT), "--output-filepath", str(zip_path))
    if result.returncode != 0:
        raise AssertionError(f"extension build failed:\n{result.stdout}\n{result.stderr}")
    return zip_path


def _temporary_folder(prefix: str) -> Path:
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, folder, True)
    return folder


@functools.cache
def extension_zip() -> Path:
    return build_extension_zip(_temporary_folder("threediface-zip-"))


_BOOTSTRAP = r"""
import json, sys, time
sys.path.insert(0, HELPERS_FOLDER)
import bpy

def emit(value):
    print(RESULT_MARKER + json.dumps(value), flush=True)

zip_path = sys.argv[1]
addon = install_seconds = None
if sys.argv[2] == "install":
    started = time.perf_counter()
    outcome = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True)
    install_seconds = time.perf_counter() - started
    if outcome != {"FINISHED"}:
        raise SystemExit(f"package_install_files returned {outcome}")
    addon = sys.modules[ADDON_MODULE]

snippet = sys.stdin.read()
exec(compile(snippet, "<blender snippet>", "exec"), {
    "bpy": bpy, "emit": emit, "ADDON_MODULE": ADDON_MODULE, "addon": addon,
    "install_seconds": install_seconds, "zip_path": zip_path,
})
"""


@dataclasses.dataclass(frozen=True)
class BlenderRun:
    result: object  # the last value the snippet passed to emit()
    stdout: str
    stderr: str


def run_blender_snippet(code: str, *, timeout: float = 180, install: bool = True,
                        env: dict[str, str] | None = None) -> BlenderRun:
    """Run `code` in a fresh sandboxed Blender; fail with its output unless it exits 0 after emit()."""
    zip_path = extension_zip()
    bootstrap = (f"RESULT_MARKER = {RESULT_MARKER!r}\nADDON_MODULE = {ADDON_MODULE!r}\n"
                 f"HELPERS_FOLDER = {str(Path(__file__).parent)!r}\n" + _BOOTSTRAP)
    with tempfile.TemporaryDirectory(prefix="threediface-user-") as user_resources:
        child_env = {**os.environ, **(env or {}), "BLENDER_USER_RESOURCES": user_resources}
        completed = subprocess.run(
            [sys.executable, "-c", bootstrap, str(zip_path), "install" if install else "bare"],
            input=code, capture_output=True, text=True, timeout=timeout, env=child_env,
            cwd=user_resources)
    results = [line[len(RESULT_MARKER):] for line in completed.stdout.splitlines()
               if line.startswith(RESULT_MARKER)]
    if completed.returncode != 0 or not results:
        raise AssertionError(
            f"Blender snippet {'failed' if completed.returncode else 'emitted no result'} "
            f"(exit {completed.returncode})\n--- stdout ---\n{completed.stdout[-4000:]}"
            f"\n--- stderr ---\n{completed.stderr[-4000:]}")
    return BlenderRun(json.loads(results[-1]), completed.stdout, completed.stderr)


def run_in_blender(code: str, *, timeout: float = 180, install: bool = True,
                   env: dict[str, str] | None = None):
    """Run `code` in a fresh sandboxed Blender with the extension installed; return its last emit()."""
    return run_blender_snippet(code, timeout=timeout, install=install, env=env).result


def make_wheel(folder: Path, name: str, version: str, source: str) -> Path:
    """Write `name-version-py3-none-any.whl` holding module `name` with `source`, as pip expects."""
    files = {
        f"{name}/__init__.py": source,
        f"{name}-{version}.dist-info/METADATA":
            f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n",
        f"{name}-{version}.dist-info/WHEEL":
            "Wheel-Version: 1.0\nGenerator: extension_sandbox\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
    }
    record_lines = []
    for path, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record_lines.append(f"{path},sha256={digest},{len(text.encode())}")
    record_path = f"{name}-{version}.dist-info/RECORD"
    files[record_path] = "\n".join(record_lines + [f"{record_path},,"]) + "\n"
    wheel_path = Path(folder) / f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel_path, "w") as wheel:
        for path, text in files.items():
            wheel.writestr(path, text)
    return wheel_path
