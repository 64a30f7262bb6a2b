"""`make demo`: the animator's whole flow, headless, on the sample clip the project ships.

1. The model: the shipped default (assets/models/default). Until it is there, the demo says so
   and first trains a small stand-in in out/demo/model (a 40-utterance synthetic corpus, a short
   face and head training: about two minutes on two CPU cores, reused by later runs). The
   stand-in shows the animator's flow, not lip-sync quality.
2. In a fresh Blender with the built extension installed as a user installs it: the demo head,
   assets/audio/demo_speech.wav as a sound strip, Generate (two takes), a jawOpen key set by
   script inside frames 30-60 of the first take, Regenerate Range 30-60, checks that the key is
   met exactly and the frames outside the range are unchanged, and the file saved as
   out/demo/demo.blend.
3. The batch command renders the preview from that file: out/demo/contact_sheet.png and
   out/demo/preview.mp4 (with the audio).

torch runs single-threaded unless OMP_NUM_THREADS says otherwise (on a busy machine its thread
pool only thrashes).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "blender"))
sys.path.insert(0, str(ROOT))
from extension_sandbox import extension_zip, run_blender_snippet  # noqa: E402
from tools.demo_clip import DEMO_CLIP, make_demo_clip  # noqa: E402

OUT = ROOT / "out" / "demo"
DEFAULT_MODEL = ROOT / "assets" / "models" / "default"
STAND_IN = OUT / "model"
STAND_IN_FACE_STEPS, STAND_IN_HEAD_STEPS = 100, 50
EDIT_RANGE = (30, 60)
KEY_FRAME, KEY_VALUE = 45, 0.85

_FLOW = r"""
import numpy as np
from types import SimpleNamespace
bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = 24, 1.0
scene.frame_start, scene.frame_end = 1, 110
bpy.ops.threediface.add_demo_head()
head = bpy.data.objects["3DiFACE_DemoHead"]
settings = scene.threediface
settings.character, settings.model_id, settings.takes, settings.seed = head, MODEL_ID, 2, 0
bpy.ops.threediface.add_sound_strip(filepath=CLIP)
lines = []
started = time.perf_counter()
bpy.ops.threediface.generate()
takes = addon.app.takes
first, second = takes.list_takes(head.data.shape_keys)
span = takes.take_span(first)
lines.append(f"Generate: {first.name} and {second.name}, frames {span[0]}-{span[1]}, "
             f"{time.perf_counter() - started:.1f} s (model {settings.model})")

# The animator's edit, by script: open the jaw wider at one frame of the first take.
key = head.data.shape_keys
key.key_blocks["jawOpen"].value = KEY_VALUE
key.key_blocks["jawOpen"].keyframe_insert("value", frame=KEY_FRAME)
before = {fc.data_path + str(fc.array_index): [tuple(p.co) for p in fc.keyframe_points]
          for fc in addon.bridge.action_compat.assigned_channelbag(key).fcurves}
settings.range_start, settings.range_end = EDIT_RANGE
started = time.perf_counter()
bpy.ops.threediface.regenerate_range()
regenerated = takes.assigned_take(head)
bag = addon.bridge.action_compat.channelbag_for_slot(regenerated, regenerated.slots[0])
after = {fc.data_path + str(fc.array_index): [tuple(p.co) for p in fc.keyframe_points] for fc in bag.fcurves}
jaw = dict(after['key_blocks["jawOpen"].value0'])
outside_same = all(a == b for name, keys in before.items() for a, b in zip(keys, after[name])
                   if not EDIT_RANGE[0] <= a[0] <= EDIT_RANGE[1])
lines.append(f"Regenerate Range {EDIT_RANGE[0]}-{EDIT_RANGE[1]}: {regenerated.name} from {first.name}, "
             f"{time.perf_counter() - started:.1f} s; jawOpen at frame {KEY_FRAME} = {jaw[float(KEY_FRAME)]:.4f} "
             f"(keyed {KEY_VALUE}), frames outside the range unchanged: {outside_same}")
bpy.ops.wm.save_as_mainfile(filepath=BLEND)
lines.append(f"saved {BLEND} with takes: " + ", ".join(t.name for t in takes.list_takes(key)))
started = time.perf_counter()
status = addon.batch_command.main(["preview", "--blend", BLEND, "--out-dir", OUT_DIR, "--frames", "12", "--size", "320", "--video"])
lines.append(f"`blender --command threediface preview` exit {status}, {time.perf_counter() - started:.1f} s")
emit({"lines": lines, "ok": bool(outside_same and jaw[float(KEY_FRAME)] == np.float32(KEY_VALUE) and status == 0)})
"""


def _python(*args: str) -> None:
    print("+ python", " ".join(args), flush=True)
    subprocess.run([sys.executable, *args], cwd=ROOT, check=True)


def _trained_steps(folder: Path, part: str) -> int:
    card = folder / "card.json"
    if not card.is_file():
        return 0
    return json.loads(card.read_text()).get("training", {}).get(part, {}).get("steps_done", 0)


def stand_in_model() -> Path:
    """A small model trained here, for as long as the default model is not shipped."""
    corpus = OUT / "corpus"
    if not (corpus / "manifest.json").is_file():
        _python("-m", "tools.corpus.build", "--out", str(corpus), "--small")
    common = ["--data", str(corpus), "--out", str(STAND_IN), "--threads", "1", "--log-every", "50"]
    if _trained_steps(STAND_IN, "face") < STAND_IN_FACE_STEPS:
        _python("-m", "engine", "train", "--part", "face", "--steps", str(STAND_IN_FACE_STEPS),
                "--save-every", str(STAND_IN_FACE_STEPS), "--face-config", '{"ch": 16, "mults": [1, 2]}', *common)
    if _trained_steps(STAND_IN, "head") < STAND_IN_HEAD_STEPS:
        _python("-m", "engine", "train", "--part", "head", "--steps", str(STAND_IN_HEAD_STEPS),
                "--save-every", str(STAND_IN_HEAD_STEPS), *common)
    return STAND_IN


def main() -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    OUT.mkdir(parents=True, exist_ok=True)
    if not DEMO_CLIP.is_file():
        make_demo_clip()
    if (DEFAULT_MODEL / "card.json").is_file():
        model_id = "default"
        print(f"model: the shipped default model ({DEFAULT_MODEL})")
    else:
        print(f"The demo needs the default model at {DEFAULT_MODEL}, which is not shipped yet:\n"
              f"training a small stand-in in {STAND_IN} first (about two minutes, reused next time).")
        started = time.perf_counter()
        model_id = str(stand_in_model())
        print(f"stand-in model ready after {time.perf_counter() - started:.0f} s")
    started = time.perf_counter()
    zip_path = extension_zip()
    print(f"built {zip_path.name} with Blender's builder in {time.perf_counter() - started:.1f} s; "
          "installing it into a throw-away Blender user folder")
    names = {"MODEL_ID": model_id, "CLIP": str(DEMO_CLIP), "BLEND": str(OUT / "demo.blend"), "OUT_DIR": str(OUT),
             "EDIT_RANGE": EDIT_RANGE, "KEY_FRAME": KEY_FRAME, "KEY_VALUE": KEY_VALUE}
    header = "import time\n" + "".join(f"{name} = {value!r}\n" for name, value in names.items())
    result = run_blender_snippet(header + _FLOW, timeout=900).result
    for line in result["lines"]:
        print(line)
    print(f"preview: {OUT / 'contact_sheet.png'} and {OUT / 'preview.mp4'}")
    print("demo " + ("passed its checks" if result["ok"] else "FAILED its checks"))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
