"""Blender-side timings, each in a fresh Blender with the extension installed from its zip:
enabling the extension, writing a 60 s take of every channel, reading constraints back, and
the first Generate including the lazy torch import."""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "blender"))

from extension_sandbox import run_in_blender  # noqa: E402

TAKE_IO = r"""
import sys, time, numpy as np
from importlib import import_module
bpy.ops.preferences.addon_disable(module=ADDON_MODULE)
t = time.perf_counter()
bpy.ops.preferences.addon_enable(module=ADDON_MODULE)
enable_s = time.perf_counter() - t
torch_after_enable = "torch" in sys.modules
binding_mod = import_module(ADDON_MODULE + ".bridge.binding")
takes_mod = import_module(ADDON_MODULE + ".bridge.takes")
read_mod = import_module(ADDON_MODULE + ".bridge.read")
channels = import_module(ADDON_MODULE + ".engine.core.channels")
motion_mod = import_module(ADDON_MODULE + ".engine.core.motion")
demo = import_module(ADDON_MODULE + ".bridge.demo_head")
scene = bpy.context.scene
scene.render.fps = 30
mesh, rig = demo.build_demo_head(bpy.context)
b = binding_mod.bind_character(mesh, channels.ARKIT_LAYOUT)
n = 60 * 30
rng = np.random.default_rng(0)
m = motion_mod.Motion(30.0, rng.random((n, 24)).astype(np.float32), (rng.standard_normal((n, 3)) * 0.05).astype(np.float32))
t = time.perf_counter()
act = takes_mod.write_take(b, m, 1, "bench", {"seed": 0})
write_s = time.perf_counter() - t
t = time.perf_counter()
c = read_mod.read_constraints(b, 1, n, 800, 860)
read_s = time.perf_counter() - t
# First Generate in this Blender: includes the lazy torch import and loading the default model.
scene.threediface.character = mesh
bpy.ops.threediface.add_sound_strip(filepath=DEMO_AUDIO, frame_start=1)
scene.threediface.takes = 1
t = time.perf_counter()
result = bpy.ops.threediface.generate()
first_generate_s = time.perf_counter() - t
t = time.perf_counter()
bpy.ops.threediface.generate()
second_generate_s = time.perf_counter() - t
emit({"enable_s": enable_s, "first_generate_incl_torch_import_s": first_generate_s,
      "second_generate_s": second_generate_s,
      "generate_result": sorted(result), "torch_loaded_after_enable": torch_after_enable, "write_take_60s_s": write_s, "read_constraints_60s_s": read_s})
"""


def measure(model_dir: Path) -> dict:
    """Timings in a fresh Blender; the default model ships in the zip (`model_dir` is for the record)."""
    audio = ROOT / "assets" / "audio" / "demo_speech.wav"
    return run_in_blender(f"DEMO_AUDIO = {str(audio)!r}\n" + TAKE_IO, timeout=300, env={"OMP_NUM_THREADS": "1"})
