"""`make demo` for now: the extension's install path, end to end, headless.

The speech-to-animation demo (the demo-head issue) replaces this. Until then it shows the part that
exists: the zip is built by Blender's builder, installed into a throw-away Blender user folder,
enabled; it lists what registered, reports the dependencies and compute device the way the
preferences do, and runs the batch command.
"""
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "blender"))
from extension_sandbox import extension_zip, run_blender_snippet  # noqa: E402

_SNIPPET = r"""
import contextlib, io, sys
lines = [f"Blender {bpy.app.version_string}: installed and enabled {ADDON_MODULE} "
         f"in {install_seconds:.2f} s, torch loaded: {'torch' in sys.modules}"]
for cls in addon.operators.classes:
    lines.append(f"  operator  {cls.bl_idname:36} {cls.bl_label}: {cls.bl_description}")
for cls in addon.panels.classes:
    lines.append(f"  panel     {cls.bl_idname:36} 3D View sidebar, tab '{cls.bl_category}'")
out = io.StringIO()
with contextlib.redirect_stdout(out):
    status = addon.cli.main(["deps"])
lines.append(f"`blender --command {addon.cli.COMMAND_ID} deps` (exit {status}):")
lines += ["  " + line for line in out.getvalue().splitlines()]
try:
    bpy.ops.threediface.check_device()
    device = addon.dependencies.checked_compute_device()
    lines.append(f"compute device: {device.kind} ({device.description})")
except RuntimeError as error:
    lines.append(f"compute device: {error}".strip())
emit(lines)
"""


def main() -> int:
    print("3DiFACE demo (foundation stage): install the extension as a user would and show what it offers.")
    print("The speech-to-animation demo replaces this once the demo head and default model land.\n")
    started = time.perf_counter()
    zip_path = extension_zip()
    print(f"built {zip_path.name} ({zip_path.stat().st_size / 1024:.0f} KiB) "
          f"with Blender's own builder in {time.perf_counter() - started:.1f} s")
    for line in run_blender_snippet(_SNIPPET).result:
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
