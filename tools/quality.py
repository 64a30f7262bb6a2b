"""Lip-sync quality of a model on the held-out synthetic split (the README's quality table).

    .venv/bin/python -m tools.quality [--model assets/models/default] [--clips 150] [--json out/quality.json]
        [--real-speech data/real_speech/manifest.tsv] [--real-takes 5]

Generated with the default sampler at s = 0.5 and s = 1.0 (and at s = 0.5 with guidance on every
step, as the paper), and compared with a loudness baseline (jaw opening follows the speech
envelope). Lip aperture is measured in mm on the demo head: shape keys are linear, so the
inner-lip marker distance is computed exactly from the channel values without Blender. When the
real-speech list exists (`make real-speech`), a second table scores real recordings
(tools.transcript_quality.real_speech_quality; keys real_speech.*). When the real-speech
development set is there (../shared/real_speech_dev beside the repository, or REAL_SPEECH_DEV=DIR),
a third table scores it per phone and per source with bootstrap intervals, with and without the
recogniser's pins (tools.real_speech_dev; keys real_speech_dev.*); without it, one line says so.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# (row name, s, guidance limit; None: the sampler's default): the default sampler at both scales,
# then s = 0.5 with the paper's guidance on every step beside it.
SAMPLERS = (("s0.5", 0.5, None), ("s1.0", 1.0, None), ("s0.5_every_step", 0.5, 1.0))


class DemoHeadAperture:
    """Inner-lip aperture (mm) of the demo head for (T, F) channel values."""

    def __init__(self, channels):
        from character.demo_head_geometry import build_geometry

        g = build_geometry()
        up, lo = g.lip_upper_inner, g.lip_lower_inner
        self.rest = (g.vertices[up] - g.vertices[lo]).astype(np.float64)
        self.deltas = np.stack([(g.shape_keys[c][up] - g.shape_keys[c][lo]) if c in g.shape_keys else np.zeros(3)
                                for c in channels]).astype(np.float64)

    def __call__(self, face: np.ndarray) -> np.ndarray:
        # A take may carry the gaze's channels after the model's (engine.generation.gaze.take_layout);
        # a corpus target only the leading speech channels of a model grown for emotion (the
        # channels it lacks are 0 there, as in its own corpus).
        n = min(face.shape[1], self.deltas.shape[0])
        gap = self.rest[None] + np.asarray(face, np.float64)[:, :n] @ self.deltas[:n]
        return (np.linalg.norm(gap, axis=1) * 1000.0).astype(np.float32)


def loudness_baseline(samples: np.ndarray, n_frames: int, rest: np.ndarray, jaw_index: int, jaw_p95: float):
    """Jaw opening follows the RMS envelope, scaled so its 95th percentile matches training data."""
    hop = 16000 / 30.0
    env = np.array([np.sqrt(np.mean(samples[int(i * hop):int((i + 1) * hop)] ** 2) + 1e-12)
                    if int(i * hop) < samples.size else 0.0 for i in range(n_frames)])
    env = env / (np.percentile(env, 95) + 1e-9)
    face = np.repeat(rest[None], n_frames, axis=0)
    face[:, jaw_index] = np.clip(env, 0, 1.2) * jaw_p95
    return face.astype(np.float32)


def lip_sync_scores(aperture: DemoHeadAperture, clips, faces) -> dict:
    """Closure share, open-vowel share and lip DTW of predicted faces against their clips."""
    from engine.research import metrics

    closure, opened, dtw = [], [], []
    for u, face in zip(clips, faces):
        ap_pred = aperture(face)
        closure.append(metrics.bilabial_closure_share(ap_pred, u.phones))
        opened.append(metrics.open_vowel_share(ap_pred, u.phones))
        dtw.append(metrics.lip_sync_dtw(aperture(u.face), ap_pred))
    return {"bilabial_closure_share": float(np.nanmean(closure)), "open_vowel_share": float(np.nanmean(opened)),
            "lip_dtw_mm": float(np.mean(dtw))}


def generate_faces(model, clips, settings_for):
    """One take per clip; settings_for(i) gives the SampleSettings of clip i. Returns (faces, heads)."""
    from engine.generation.pipeline import GenerationJob, GenerationRequest, run

    takes = [run(GenerationJob(model, GenerationRequest(u.samples, 30.0, u.face.shape[0], settings_for(i))))[0]
             for i, u in enumerate(clips)]
    return [t.face for t in takes], [t.head for t in takes]


def evaluate(model_dir: Path, corpus: Path, n_clips: int, n_div_clips: int, steps: int) -> dict:
    import torch

    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.settings import SampleSettings
    from engine.models.checkpoint import load_model
    from engine.research import metrics
    from engine.research.datasets import load_split

    torch.set_num_threads(1)
    model = load_model(model_dir)
    clips = load_split(corpus, "test", n_clips)
    aperture = DemoHeadAperture(model.layout.face)
    jaw = model.layout.face.index("jawOpen")
    rest = model.face_norm.mean.copy()
    rest[jaw] = 0.0
    jaw_p95 = float(np.percentile(np.concatenate([u.face[:, jaw] for u in clips]), 95))
    started = time.perf_counter()
    results = {
        "target": lip_sync_scores(aperture, clips, [u.face for u in clips]),
        "loudness_baseline": lip_sync_scores(aperture, clips, [
            loudness_baseline(u.samples, u.face.shape[0], rest, jaw, jaw_p95) for u in clips]),
    }

    def settings(s: float, limit: float | None, **more) -> SampleSettings:
        limited = {} if limit is None else {"guidance_limit": limit}
        return SampleSettings(steps=steps, guidance=s, **more, **limited)

    ba = []
    for name, s, limit in SAMPLERS:
        faces, heads = generate_faces(model, clips, lambda i: settings(s, limit, seed=i))
        results[f"model_{name}"] = lip_sync_scores(aperture, clips, faces)
        if name == "s0.5":
            ba = [metrics.beat_alignment(h, metrics.speech_onsets(u.samples, 16000, 30.0)) for u, h in zip(clips, heads)]
    gen_seconds = time.perf_counter() - started
    div = {}
    for name, s, limit in SAMPLERS:
        dl, dh = [], []
        for i, u in enumerate(clips[:n_div_clips]):
            takes = run(GenerationJob(model, GenerationRequest(u.samples, 30.0, u.face.shape[0],
                                                               settings(s, limit, takes=10, seed=1000 + i))))
            dl.append(metrics.diversity(np.stack([aperture(t.face) for t in takes])[:, :, None]))
            dh.append(metrics.diversity(np.stack([t.head for t in takes])))
        div[name] = {"div_l_mm": float(np.mean(dl)), "div_h_rad": float(np.mean(dh))}
    return {"clips": len(clips), "steps": steps, "results": results, "diversity": div,
            "beat_alignment": float(np.nanmean(ba)), "seconds": round(gen_seconds, 1),
            "split": "test (held-out sentences; held-out voice flite/awb included)"}


def print_table(q: dict) -> None:
    print(f"held-out clips: {q['clips']}, sampler steps: {q['steps']}")
    print(f"{'predictor':<24}{'closure share':>15}{'open share':>12}{'lip DTW mm':>12}")
    for name, r in q["results"].items():
        print(f"{name:<24}{r['bilabial_closure_share']:>15.3f}{r['open_vowel_share']:>12.3f}{r['lip_dtw_mm']:>12.3f}")
    for s, d in q["diversity"].items():
        print(f"diversity {s}: Div^L {d['div_l_mm']:.3f} mm, Div^H {d['div_h_rad']:.4f} rad")
    print(f"head beat alignment (s=0.5): {q['beat_alignment']:.3f}")


def flat(q: dict) -> dict:
    """The figures under stable keys, e.g. bilabial_closure_share.model_s0.5."""
    out = {}
    for metric in ("bilabial_closure_share", "open_vowel_share", "lip_dtw_mm"):
        out[metric] = {name: r[metric] for name, r in q["results"].items()}
    out["div_l"] = {s: d["div_l_mm"] for s, d in q["diversity"].items()}
    out["div_h"] = {s: d["div_h_rad"] for s, d in q["diversity"].items()}
    out["beat_alignment"] = q["beat_alignment"]
    out["details"] = q
    return out


def real_speech_table(model_dir: Path, manifest: Path, takes: int, steps: int) -> dict | None:
    """The real-speech figures (printed), when `make real-speech` has fetched the recordings."""
    from engine.speech.alignment import pocketsphinx_available

    if not manifest.is_file():
        return None
    if not pocketsphinx_available():
        print("real speech: skipped, its reference timings need pocketsphinx (requirements/dev.txt)")
        return None
    from tools.transcript_quality import print_real_speech_table, real_speech_quality

    real = real_speech_quality(model_dir, manifest, takes, steps)
    print_real_speech_table(real)
    return real


def real_speech_dev_table(model_dir: Path, conditions: str | None) -> dict | None:
    """The development set's figures (printed), when the set is there."""
    from tools.real_speech_dev import DEFAULT_CONDITIONS, SKIPPED, dev_set_folder, print_table, run_dev_set

    folder = dev_set_folder()
    if folder is None:
        print(SKIPPED)
        return None
    r = run_dev_set(model_dir, folder, conditions.split(",") if conditions else DEFAULT_CONDITIONS)
    print_table(r)
    return r


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--clips", type=int, default=150)
    p.add_argument("--div-clips", type=int, default=5)
    p.add_argument("--steps", type=int, default=None, help="sampler steps (default: the model card's)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "quality.json")
    p.add_argument("--write-card", action="store_true", help="record the figures in the model card")
    p.add_argument("--real-speech", type=Path, default=ROOT / "data" / "real_speech" / "manifest.tsv",
                   help="real recordings with known text (make real-speech); skipped when missing")
    p.add_argument("--real-takes", type=int, default=5, help="takes per real recording and predictor")
    p.add_argument("--real-speech-dev-conditions", default=None,
                   help="conditions of the development-set table (default: tools.real_speech_dev's)")
    args = p.parse_args(argv)
    from engine.generation.settings import card_sampler

    card_path = args.model / "card.json"
    steps = args.steps or card_sampler(json.loads(card_path.read_text()))["steps"]
    q = evaluate(args.model, args.corpus, args.clips, args.div_clips, steps)
    print_table(q)
    figures = flat(q)
    real = real_speech_table(args.model, args.real_speech, args.real_takes, steps)
    if real:
        figures["real_speech"] = {**real["results"], "details": real}
    dev = real_speech_dev_table(args.model, args.real_speech_dev_conditions)
    if dev:
        from tools.real_speech_dev import flat as dev_figures

        figures["real_speech_dev"] = dev_figures(dev)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(figures, indent=2))
    if args.write_card:
        card = json.loads(card_path.read_text())
        card["metrics"] = {**card.get("metrics", {}), "held_out_synthetic": flat(q)}  # other tools' figures stay
        if "real_speech" in figures:
            card["metrics"]["real_speech"] = {name: r for name, r in figures["real_speech"].items() if name != "details"}
        if "real_speech_dev" in figures:
            card["metrics"]["real_speech_dev"] = {k: v for k, v in figures["real_speech_dev"].items() if k != "details"}
        card_path.write_text(json.dumps(card, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
