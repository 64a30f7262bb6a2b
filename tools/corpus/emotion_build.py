"""Derive the emotion corpus from a built speech corpus, without running TTS again.

    .venv/bin/python -m tools.corpus.emotion_build [--source data/corpus] [--out data/emotion_corpus]

Each utterance keeps its audio, phones, text, voice and split; its targets gain the emotion
layers of tools/corpus/emotion_layers.py on the ARKIT_EXPRESSIVE_CHANNELS and the tongue's
gesture on TH and DH (tools/corpus/tongue.py), and its emotion
curve is stored with it: `emotion_names` (T,) and `emotion_intensity` (T,) per frame, and
`emotion` (T, EMOTION_DIM), the conditioning values a model reads. The curve is drawn from the
utterance's own seed (its meta_json), so the build is deterministic and resumable.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from engine.core.channels import ARKIT_EXPRESSIVE_CHANNELS
from engine.core.emotion import EMOTIONS

from .emotion_layers import emotional_utterance
from .tongue import SPEAKER_GAIN, tongue_out

ROOT = Path(__file__).resolve().parents[2]
EMOTION_SEED_SALT = 25_001  # the curve's generator: [utterance seed, salt]


def derive(source: Path, out: Path) -> dict:
    """Write the emotional version of one utterance; its meta with the emotion's summary."""
    with np.load(source) as d:
        arrays = {k: d[k] for k in d.files}
    meta = json.loads(str(arrays["meta_json"]))
    rng = np.random.default_rng([int(meta["seed"]), EMOTION_SEED_SALT])
    phones = list(zip(arrays["phone_labels"].tolist(), arrays["phone_starts"].astype(float).tolist(),
                      arrays["phone_ends"].astype(float).tolist()))
    fps = float(arrays["fps"])
    face, head, names, intensity, features = emotional_utterance(
        arrays["face"], arrays["head"], phones, fps, arrays["face_channels"].tolist(), rng)
    face[:, ARKIT_EXPRESSIVE_CHANNELS.index("tongueOut")] = tongue_out(phones, face.shape[0], fps,
                                                                     rng.uniform(*SPEAKER_GAIN))
    arrays.update({"face": face, "head": head, "face_channels": np.array(ARKIT_EXPRESSIVE_CHANNELS),
                   "emotion_names": np.array(names), "emotion_intensity": intensity, "emotion": features})
    main = max(set(names), key=lambda n: float(intensity[[i for i, m in enumerate(names) if m == n]].sum()))
    meta = {**meta, "emotion": main, "emotions": sorted(set(names)), "emotion_mean": round(float(intensity.mean()), 3)}
    arrays["meta_json"] = np.array(json.dumps(meta, sort_keys=True))
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, out)
    return meta


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--out", type=Path, default=ROOT / "data" / "emotion_corpus")
    p.add_argument("--limit", type=int, default=None, help="the first N utterances only")
    args = p.parse_args(argv)
    manifest = json.loads((args.source / "manifest.json").read_text())
    files = sorted(f for f in args.source.glob("*.npz") if not f.name.endswith(".tmp.npz"))[:args.limit]
    args.out.mkdir(parents=True, exist_ok=True)
    started, counts = time.time(), {}
    for k, f in enumerate(files):
        target = args.out / f.name
        if target.exists():
            with np.load(target) as d:
                emotion = json.loads(str(d["meta_json"]))["emotion"]
        else:
            emotion = derive(f, target)["emotion"]
        counts[emotion] = counts.get(emotion, 0) + 1
        if (k + 1) % 500 == 0:
            print(f"emotion corpus: {k + 1}/{len(files)} in {time.time() - started:.0f} s", flush=True)
    names = {f.name for f in files}
    manifest.update({
        "face_channels": list(ARKIT_EXPRESSIVE_CHANNELS),
        "emotions": list(EMOTIONS),
        "emotion_counts": dict(sorted(counts.items())),
        "derived_from": str(args.source),
        "splits": {split: [n for n in listed if n in names] for split, listed in manifest["splits"].items()},
        "emotion_layers": "tools/corpus/emotion_layers.py",
    })
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    print(f"emotion corpus: {len(files)} utterances in {args.out} ({time.time() - started:.0f} s), {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
