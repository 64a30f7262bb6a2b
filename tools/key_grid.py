"""How regenerating around an animator's key behaves: overshoot, range and jerk over a key grid.

    .venv/bin/python -m tools.key_grid [--model assets/models/default] [--clips tests/data/heldout]
        [--half 10] [--json out/key_grid.json]

A clip of held-out utterances with pauses between them gets one take (seed 0). Then, for each of
jawOpen, mouthSmile_L and browInnerUp, each value 0.1 .. 1.0 and each of ten frames in speech and
ten in the pauses (60 keys), the frames key +- `half` are regenerated with that one key, and again
without it (the un-keyed take, the same seed). Printed per channel and place:
- overshoot: the largest value within 5 frames of the key minus max(key, un-keyed take there)
  (goal <= 0.05);
- the lowest and highest value of every channel in every regenerated take;
- the 90th-percentile second difference |x[t+1] - 2 x[t] + x[t-1]| of the keyed channel within
  5 frames of the key and within 2 frames of the range borders, against the whole unedited take.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHANNELS = ("jawOpen", "mouthSmile_L", "browInnerUp")
VALUES = tuple(round(0.1 * i, 1) for i in range(1, 11))
NEAR = 5  # frames on each side of a key where overshoot and jerk are measured
PAUSE_S = 1.5


def speech_with_pauses(clips, n_clips: int, fps: float = 30.0):
    """Utterances joined by pauses: (samples, speech frames mask, pause frames mask)."""
    from engine.speech.audio import SAMPLE_RATE

    gap = np.zeros(int(PAUSE_S * SAMPLE_RATE), np.float32)
    parts, speech, t = [gap], [], PAUSE_S
    for u in clips[:n_clips]:
        speech.append((t, t + u.samples.size / SAMPLE_RATE))
        parts += [u.samples, gap]
        t += u.samples.size / SAMPLE_RATE + PAUSE_S
    samples = np.concatenate(parts)
    n = int(round(samples.size / SAMPLE_RATE * fps))
    times = np.arange(n) / fps
    in_speech, near_speech = np.zeros(n, bool), np.zeros(n, bool)
    for a, b in speech:
        in_speech |= (times > a + 0.25) & (times < b - 0.25)
        near_speech |= (times > a - 0.4) & (times < b + 0.4)
    return samples, in_speech, ~near_speech


def jerk(x: np.ndarray) -> np.ndarray:
    return np.abs(x[2:] - 2 * x[1:-1] + x[:-2])


def regenerate(model, samples, base, frames: tuple[int, int], key=None, seed: int = 1):
    """The take with scene frames a..b regenerated; key = (frame, channel index, value) or None."""
    from engine.core.motion import Constraints
    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.settings import SampleSettings

    n = base.face.shape[0]
    c = Constraints.empty(n, base.face.shape[1])
    c.face_values[:], c.head_values[:] = base.face, base.head
    inside = np.zeros(n, bool)
    inside[frames[0]:frames[1] + 1] = True
    c.face_mask[~inside], c.head_mask[~inside] = True, True
    if key is not None:
        f, ch, v = key
        c.face_values[f, ch], c.face_mask[f, ch] = v, True
    return run(GenerationJob(model, GenerationRequest(samples, 30.0, n, SampleSettings(seed=seed), c)))[0]


def _spread(mask: np.ndarray, margin: int, count: int) -> np.ndarray:
    """`count` frames of a mask, evenly spread, at least `margin` frames from the clip's ends."""
    frames = np.nonzero(mask)[0]
    frames = frames[(frames > margin) & (frames < mask.size - margin)]
    return frames[np.linspace(0, frames.size - 1, count).round().astype(int)]


def key_grid(model, samples, in_speech, in_pause, half: int) -> dict:
    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.settings import SampleSettings

    n = in_speech.size
    base = run(GenerationJob(model, GenerationRequest(samples, 30.0, n, SampleSettings(seed=0))))[0]
    places = {"speech": _spread(in_speech, half + 4, len(VALUES)), "silence": _spread(in_pause, half + 4, len(VALUES))}
    rows, low, high = [], np.inf, -np.inf
    for place, frames in places.items():
        for i, f in enumerate(frames):
            a, b = int(f) - half, int(f) + half
            plain = regenerate(model, samples, base, (a, b))
            for name in CHANNELS:
                ch = model.layout.face.index(name)
                # Each channel sees every value once per place, at rotating frames.
                value = VALUES[(i + CHANNELS.index(name) * 3) % len(VALUES)]
                take = regenerate(model, samples, base, (a, b), (int(f), ch, value))
                low, high = min(low, float(take.face.min())), max(high, float(take.face.max()))
                near = np.r_[f - NEAR:f, f + 1:f + NEAR + 1]
                over = float(np.max(take.face[near, ch] - np.maximum(value, plain.face[near, ch])))
                col = take.face[:, ch]
                rows.append({"channel": name, "place": place, "frame": int(f), "value": value, "overshoot": over,
                             "key_met": bool(take.face[f, ch] == np.float32(value)),
                             "jerk_key": jerk(col[f - NEAR - 1:f + NEAR + 2]).tolist(),
                             "jerk_border": (jerk(col[a - 3:a + 4]).tolist() + jerk(col[b - 3:b + 4]).tolist())})
    unedited = {name: float(np.percentile(jerk(base.face[:, model.layout.face.index(name)]), 90)) for name in CHANNELS}
    return {"rows": rows, "low": low, "high": high, "unedited_jerk_p90": unedited,
            "base_low": float(base.face.min()), "base_high": float(base.face.max())}


def summary(grid: dict) -> list[dict]:
    out = []
    for name in CHANNELS:
        for place in ("speech", "silence"):
            rows = [r for r in grid["rows"] if r["channel"] == name and r["place"] == place]
            out.append({"channel": name, "place": place, "keys": len(rows),
                        "max_overshoot": max(r["overshoot"] for r in rows),
                        "keys_met": sum(r["key_met"] for r in rows),
                        "jerk_key_p90": float(np.percentile(sum((r["jerk_key"] for r in rows), []), 90)),
                        "jerk_border_p90": float(np.percentile(sum((r["jerk_border"] for r in rows), []), 90)),
                        "jerk_unedited_p90": grid["unedited_jerk_p90"][name]})
    return out


def print_grid(grid: dict) -> None:
    print(f"{'channel':<14}{'place':<9}{'keys':>5}{'met':>5}{'overshoot':>11}{'jerk key':>10}{'border':>8}"
          f"{'unedited':>10}")
    for s in summary(grid):
        print(f"{s['channel']:<14}{s['place']:<9}{s['keys']:>5}{s['keys_met']:>5}{s['max_overshoot']:>11.3f}"
              f"{s['jerk_key_p90']:>10.4f}{s['jerk_border_p90']:>8.4f}{s['jerk_unedited_p90']:>10.4f}")
    print(f"keys: {len(grid['rows'])}; largest overshoot {max(r['overshoot'] for r in grid['rows']):.3f} "
          f"(goal <= 0.05); regenerated values {grid['low']:.4f} .. {grid['high']:.4f}; "
          f"unedited take {grid['base_low']:.4f} .. {grid['base_high']:.4f}")


def main(argv=None) -> int:
    import torch

    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--clips", type=Path, default=ROOT / "tests" / "data" / "heldout")
    p.add_argument("--utterances", type=int, default=5)
    p.add_argument("--half", type=int, default=10, help="frames regenerated on each side of a key")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.model)
    samples, in_speech, pauses = speech_with_pauses(load_split(args.clips, "test"), args.utterances)
    grid = key_grid(model, samples, in_speech, pauses, args.half)
    print_grid(grid)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summary(grid), **grid}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
