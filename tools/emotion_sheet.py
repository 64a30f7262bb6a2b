"""Render the demo head speaking one line in each emotion: a contact sheet to look at.

    .venv/bin/python tools/emotion_sheet.py [--model assets/models/default] [--clip 0] [--seed 0]
                                            [--intensity 1] [--size 300] [--out out/emotion]

One take per emotion of a held-out synthetic utterance (tests/data/heldout, clip --clip) with the
same seed, written on a fresh demo head through the bridge as Generate does, and rendered with
Workbench at three moments of the take: the frame where neutral opens its jaw widest (an open
vowel), a bilabial closure (the frame where neutral's lips are shut inside the speech), and the
last frame of speech. Writes <emotion>.png per emotion (the three frames side by side) and
emotions.png (one row per emotion, neutral first).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tools"))
import in_process  # noqa: E402,F401  (the repository root as the package `threediface`)
from render_demo_head import HEAD_TARGET, aim, contact_sheet, label, render, setup_scene  # noqa: E402
from threediface.bridge.binding import bind_character  # noqa: E402
from threediface.bridge.demo_head import build_demo_head  # noqa: E402
from threediface.bridge.takes import commit_takes  # noqa: E402

FPS = 30.0


def emotion_takes(model_dir: Path, clip: int, seed: int, intensity: float):
    """(names, takes, take layout) of one held-out clip, one take per emotion, the same noise."""
    import torch

    from threediface.engine.core.emotion import EMOTIONS, EmotionCurve
    from threediface.engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from threediface.engine.generation.settings import SampleSettings
    from threediface.engine.models.checkpoint import load_model
    from threediface.engine.research.datasets import load_split

    torch.set_num_threads(1)
    model = load_model(model_dir)
    utterance = load_split(ROOT / "tests" / "data" / "heldout", "test")[clip]
    n = utterance.face.shape[0]
    takes, layout = [], None
    for name in EMOTIONS:
        job = GenerationJob(model, GenerationRequest(utterance.samples, FPS, n, SampleSettings(seed=seed),
                                                     emotion=EmotionCurve.constant(name, intensity, n)))
        takes.append(run(job)[0])
        layout = job.layout
    return list(EMOTIONS), takes, layout


def moments(neutral, layout) -> dict[str, int]:
    """Frames to compare: the widest jaw, the tightest lips inside the speech, the last speech frame."""
    jaw = neutral.face[:, layout.face.index("jawOpen")]
    speaking = np.nonzero(jaw > 0.1)[0]
    first, last = int(speaking[0]), int(speaking[-1])
    gap = jaw - neutral.face[:, layout.face.index("mouthClose")]
    inside = np.arange(first, last + 1)
    return {"open": int(np.argmax(jaw)), "closed": int(inside[np.argmin(gap[inside])]), "end": last}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    parser.add_argument("--clip", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--intensity", type=float, default=1.0)
    parser.add_argument("--size", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("out/emotion"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    names, takes, layout = emotion_takes(args.model, args.clip, args.seed, args.intensity)
    frames = moments(takes[0], layout)
    print("frames (model grid, 30 fps):", frames)
    scene, cam = setup_scene(args.size)
    scene.render.fps = int(FPS)
    aim(cam, HEAD_TARGET, 0, 4, 0.62, 85)
    rows = []
    for name, take in zip(names, takes):
        for obj in [o for o in scene.objects if o.type in {"MESH", "ARMATURE", "EMPTY"}]:
            bpy.data.objects.remove(obj)  # the previous emotion's head
        head, _ = build_demo_head(bpy.context)
        binding = bind_character(head, layout)
        commit_takes(binding, [take], 1.0, [name], [{"mode": "generate", "layout_kind": layout.kind}], scene=scene)
        tiles = []
        for moment, frame in frames.items():
            scene.frame_set(frame + 1)  # the take starts on scene frame 1
            label(scene, cam, f"{name} {args.intensity:g}: {moment} (frame {frame + 1})")
            tiles.append(render(scene, args.out / f"{name}_{moment}.png"))
        rows.append(contact_sheet(tiles, args.out / f"{name}.png", len(tiles)))
    sheet = contact_sheet([args.out / f"{name}_{m}.png" for name in names for m in frames], args.out / "emotions.png",
                          len(frames))
    print("wrote", *rows, sheet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
