"""A model with emotions (the shipped default) on the held-out synthetic split: lip-sync per
emotion, and whether each emotion moves the channels its action units say (docs/emotion.md).

    .venv/bin/python -m tools.emotion_quality [--model assets/models/default] [--shipped out/models/speech]
        [--clips 150] [--split val|test] [--json out/emotion_quality.json] [--write-card] [--speed] [--snapshots]

Every held-out clip (data/corpus, split "test": held-out voice and sentences; "val" to choose
settings on) is generated once
per emotion at intensity 1 with the model card's sampler and the same seed (clip index) for
every emotion, so the emotions differ by the emotion alone; then
- lip-sync: bilabial closure share, open-vowel share and lip DTW (mm, against the clip's speech
  target) on the demo head's inner-lip markers (tools.quality's scoring), per emotion, beside the
  model it was grown from (--shipped: the speech model) on the same clips and seeds and the
  procedural targets with the emotion layers;
- the action units: per emotion, the mean change against neutral of each prototype AU's ARKit
  shapes (engine.core.emotion), of the emotion shapes no prototype AU of it names (the largest
  one), of head pitch (degrees) and of the head's motion (standard deviation about the clip's
  mean pose, as a ratio to neutral).
An emotion "moves as its AUs say" when every one of its AUs' shapes rises by at least AU_RISE.
The targets with the emotion layers get the same table, beside it in brackets: what the model
would show had it learnt the corpus exactly. Anger and surprise are also generated at intensity
0.5: the mean rise of their shapes there against at 1. --speed times a neutral take against an
angry one instead (sampled beside its neutral twins: the lip guard's, the head energy's).
--snapshots scores neutral lip-sync alone, of each snapshot a run kept and of the compared model,
to choose one on the validation split.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
AU_RISE = 0.05  # the least mean rise (ARKit weight) of an AU's shapes that counts as showing it
LIP_SYNC_TOLERANCE = 0.03  # the bound on a share's distance from neutral
HALF_INTENSITY_EMOTIONS = ("angry", "surprised")  # also generated at intensity 0.5


def corpus_face_on(face: np.ndarray, target) -> np.ndarray:
    """(T, len(target)) values of a corpus target `face` (the leading ARKit speech channels, as the
    synthetic corpora store them) by channel name, 0 on the channels it lacks (a model grown for
    emotion has 13 more)."""
    from engine.core.channels import ARKIT_SPEECH_CHANNELS

    out = np.zeros((face.shape[0], len(target)), np.float32)
    index = {c: i for i, c in enumerate(ARKIT_SPEECH_CHANNELS[:face.shape[1]])}
    for j, name in enumerate(target):
        if name in index:
            out[:, j] = face[:, index[name]]
    return out


def emotion_takes(model, clips, emotion: str, intensity: float, steps: int, seed_offset: int = 0):
    """(faces, heads) of one take per clip with a constant emotion (seed = clip index + offset)."""
    from engine.core.emotion import EmotionCurve
    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.settings import SampleSettings

    faces, heads = [], []
    for i, u in enumerate(clips):
        n = u.face.shape[0]
        curve = EmotionCurve.constant(emotion, intensity, n) if model.emotion_dim else None
        take = run(GenerationJob(model, GenerationRequest(u.samples, 30.0, n, SampleSettings(steps=steps, seed=i + seed_offset),
                                                          emotion=curve)))[0]
        faces.append(take.face)
        heads.append(take.head)
    return faces, heads


def scores_on(channels, clips, faces) -> dict:
    """tools.quality.lip_sync_scores with the clips' speech targets on the faces' channels."""
    from tools.quality import DemoHeadAperture, lip_sync_scores

    class Targets:  # the clip as lip_sync_scores reads it, its target on `channels`
        def __init__(self, u):
            self.phones = u.phones
            self.face = corpus_face_on(u.face, channels)

    return lip_sync_scores(DemoHeadAperture(channels), [Targets(u) for u in clips], faces)


def paired_lip_changes(channels, clips, faces_by_emotion: dict) -> dict:
    """Per emotion, its change against neutral on the same clips and seeds, pooled over events
    with a 95 % bootstrap interval over clips: closure and open-vowel shares as the main table
    counts them (each take against its own 95th-percentile gap), and both again held to the
    neutral take's gap (so a jaw that moves less, as sadness's, or more, as anger's, does not move
    the limit)."""
    from tools.quality import DemoHeadAperture

    from engine.core.emotion import EXPRESSED
    from engine.research import metrics

    aperture = DemoHeadAperture(channels)

    def counts(faces, reference_faces=None) -> np.ndarray:
        rows = []
        for i, (u, face) in enumerate(zip(clips, faces)):
            gap = aperture(face)
            ref = None if reference_faces is None else aperture(reference_faces[i])
            shut = metrics.bilabial_closures(gap, u.phones, reference=ref)
            opened = metrics.vowel_openings(gap, u.phones, reference=ref)
            rows.append((sum(h for _, h in shut), len(shut), sum(h for _, h in opened), len(opened)))
        return np.array(rows, np.float64).T

    neutral_faces = faces_by_emotion["neutral"]
    base = counts(neutral_faces)
    out = {}
    for emotion in EXPRESSED:
        own, held = counts(faces_by_emotion[emotion]), counts(faces_by_emotion[emotion], neutral_faces)
        out[emotion] = {
            "closure": metrics.bootstrap_paired_change(base[0], base[1], own[0], own[1]),
            "open": metrics.bootstrap_paired_change(base[2], base[3], own[2], own[3]),
            "closure_at_neutral_gap": metrics.bootstrap_paired_change(base[0], base[1], held[0], held[1]),
            "open_at_neutral_gap": metrics.bootstrap_paired_change(base[2], base[3], held[2], held[3]),
            "bilabials": int(base[1].sum()), "open_vowels": int(base[3].sum()),
        }
    return out


def action_unit_table(channels, faces_by_emotion: dict, heads_by_emotion: dict) -> dict:
    """Per emotion: mean change against neutral of each prototype AU's shapes, the largest change
    among the other emotion shapes, head pitch change (deg) and head motion ratio."""
    from engine.core.channels import ARKIT_EMOTION_CHANNELS
    from engine.core.emotion import AU_SHAPES, EXPRESSED, PROTOTYPES, emotion_shapes

    index = {c: i for i, c in enumerate(channels)}
    mean = {e: np.concatenate(f).mean(axis=0) for e, f in faces_by_emotion.items()}

    def head_stats(heads):
        pitch = float(np.degrees(np.concatenate(heads)[:, 0]).mean())
        motion = float(np.mean([h.std(axis=0).mean() for h in heads]))
        return pitch, motion

    neutral_pitch, neutral_motion = head_stats(heads_by_emotion["neutral"])
    table = {}
    for emotion in EXPRESSED:
        if emotion not in mean:
            continue
        delta = mean[emotion] - mean["neutral"]
        units = {au: float(np.mean([delta[index[s]] for s in AU_SHAPES[au] if s in index]))
                 for au in PROTOTYPES[emotion] if any(s in index for s in AU_SHAPES[au])}
        named = set(emotion_shapes(emotion))
        others = {s: float(delta[index[s]]) for s in ARKIT_EMOTION_CHANNELS if s in index and s not in named}
        largest_other = max(others, key=lambda s: abs(others[s])) if others else None
        pitch, motion = head_stats(heads_by_emotion[emotion])
        table[emotion] = {
            "au_rise": units,
            "moves_as_aus_say": all(v >= AU_RISE for v in units.values()),
            "largest_other_shape": largest_other,
            "largest_other_change": others.get(largest_other, 0.0),
            "head_pitch_change_deg": pitch - neutral_pitch,
            "head_motion_ratio": motion / max(neutral_motion, 1e-9),
        }
    return table


def target_layers(clips) -> tuple[dict, dict]:
    """The procedural targets with each emotion's layers at intensity 1: their lip-sync, and
    their action-unit table (what the model would show had it learnt the corpus exactly)."""
    from engine.core.channels import ARKIT_EXPRESSIVE_CHANNELS, ARKIT_SPEECH_CHANNELS
    from engine.core.emotion import EMOTIONS, EmotionCurve
    from tools.corpus.emotion_layers import apply_emotion

    scores, faces, heads = {}, {}, {}
    for emotion in EMOTIONS:
        faces[emotion], heads[emotion] = [], []
        for i, u in enumerate(clips):
            features = EmotionCurve.constant(emotion, 1.0, u.face.shape[0]).features()
            face, head = apply_emotion(u.face, u.head, u.phones, features, 30.0, ARKIT_SPEECH_CHANNELS,
                                       np.random.default_rng(i))
            faces[emotion].append(face)
            heads[emotion].append(head)
        scores[emotion] = scores_on(ARKIT_EXPRESSIVE_CHANNELS, clips, faces[emotion])
    return scores, action_unit_table(ARKIT_EXPRESSIVE_CHANNELS, faces, heads)


def evaluate(model_dir: Path, shipped_dir: Path, corpus: Path, n_clips: int, steps: int | None,
             split: str = "test") -> dict:
    import torch

    from engine.core.emotion import EMOTIONS, emotion_shapes
    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split

    torch.set_num_threads(1)
    model = load_model(model_dir)
    shipped = load_model(shipped_dir) if (shipped_dir / "card.json").is_file() else None
    steps = steps or card_steps(model)
    clips = load_split(corpus, split, n_clips)
    channels = model.layout.face
    faces, heads, lip_sync = {}, {}, {}
    for emotion in EMOTIONS:
        faces[emotion], heads[emotion] = emotion_takes(model, clips, emotion, 1.0, steps)
        lip_sync[emotion] = scores_on(channels, clips, faces[emotion])
        print(f"{emotion}: {lip_sync[emotion]}", file=sys.stderr, flush=True)
    shipped_faces = emotion_takes(shipped, clips, "neutral", 1.0, steps)[0] if shipped else None
    index = {c: i for i, c in enumerate(channels)}

    def rise(emotion_faces, emotion):  # mean rise of the emotion's shapes over neutral
        delta = np.concatenate(emotion_faces).mean(0) - np.concatenate(faces["neutral"]).mean(0)
        return float(np.mean([delta[index[s]] for s in emotion_shapes(emotion) if s in index]))

    intensity = {}
    for emotion in HALF_INTENSITY_EMOTIONS:
        half, _ = emotion_takes(model, clips, emotion, 0.5, steps)
        intensity[emotion] = {"rise_at_0.5": rise(half, emotion), "rise_at_1": rise(faces[emotion], emotion)}
    neutral = lip_sync["neutral"]
    target_scores, target_units = target_layers(clips)
    return {
        "clips": len(clips), "split": split, "steps": steps,
        "model": str(model_dir), "compared": str(shipped_dir) if shipped else None,
        "lip_sync": lip_sync,
        "compared_neutral": scores_on(shipped.layout.face, clips, shipped_faces) if shipped else None,
        "targets_with_layers": target_scores,
        "target_action_units": target_units,
        "within_tolerance": {e: all(abs(s[k] - neutral[k]) <= LIP_SYNC_TOLERANCE
                                    for k in ("bilabial_closure_share", "open_vowel_share"))
                             for e, s in lip_sync.items()},
        "paired_changes": paired_lip_changes(channels, clips, faces),
        "action_units": action_unit_table(channels, faces, heads),
        "intensity": intensity,
    }


def neutral_lip_sync(folders: list[Path], corpus: Path, n_clips: int, steps: int | None, split: str,
                     seed_sets=(0,)) -> dict:
    """{folder: neutral lip-sync scores per seed set and their mean} on the same clips and seeds, to
    choose among a run's snapshots. On 150 clips one seed set's closure share swings by about 0.01
    (the speech model's on the validation split: 0.961, 0.946, 0.944 for offsets 0, 1000, 2000),
    as much as snapshots differ, so a choice takes the mean of several."""
    import torch

    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split

    torch.set_num_threads(1)
    clips = load_split(corpus, split, n_clips)
    out = {}
    for folder in folders:
        model = load_model(folder)
        sets = {}
        for offset in seed_sets:
            faces, _ = emotion_takes(model, clips, "neutral", 1.0, steps or card_steps(model), offset)
            sets[offset] = scores_on(model.layout.face, clips, faces)
        mean = {k: float(np.mean([s[k] for s in sets.values()])) for k in next(iter(sets.values()))}
        out[str(folder)] = {"seed_sets": {str(k): v for k, v in sets.items()}, "mean": mean}
        per_set = ", ".join(f"{s['bilabial_closure_share']:.3f}/{s['open_vowel_share']:.3f}" for s in sets.values())
        print(f"{folder}: closure {mean['bilabial_closure_share']:.3f}, open {mean['open_vowel_share']:.3f} "
              f"(seed sets {per_set})", flush=True)
    return out


def snapshot_folders(work: Path) -> list[Path]:
    """The run's kept snapshots (tools.train_emotion --keep-every) in step order, then its latest model."""
    kept = sorted((work / "snapshots").glob("step_*"), key=lambda f: int(f.name.split("_")[1]))
    return [*kept, work]


def print_tables(q: dict) -> None:
    print(f"{q['split']} clips: {q['clips']}, sampler steps: {q['steps']}, intensity 1, seed = clip index")
    print(f"{'emotion':<12}{'closure':>9}{'open':>7}{'DTW mm':>8}{'d closure':>11}{'d open':>8}  "
          f"{'target closure':>15}{'target open':>12}")
    neutral = q["lip_sync"]["neutral"]
    for e, s in q["lip_sync"].items():
        t = q["targets_with_layers"][e]
        print(f"{e:<12}{s['bilabial_closure_share']:>9.3f}{s['open_vowel_share']:>7.3f}{s['lip_dtw_mm']:>8.3f}"
              f"{s['bilabial_closure_share'] - neutral['bilabial_closure_share']:>+11.3f}"
              f"{s['open_vowel_share'] - neutral['open_vowel_share']:>+8.3f}  "
              f"{t['bilabial_closure_share']:>15.3f}{t['open_vowel_share']:>12.3f}")
    s = q["compared_neutral"]
    if s:
        print(f"{'compared':<12}{s['bilabial_closure_share']:>9.3f}{s['open_vowel_share']:>7.3f}{s['lip_dtw_mm']:>8.3f}"
              f"  ({q['compared']}, neutral)")
    print()
    print("change against neutral, pooled over events [95 % bootstrap over clips]; 'at neutral's gap': "
          "both held to the neutral take's limit")
    def cell(change):
        return f"{change[0]:+.3f} [{change[1]:+.3f}, {change[2]:+.3f}]"

    for e, c in q["paired_changes"].items():
        print(f"{e:<12} closure {cell(c['closure'])}  open {cell(c['open'])}  at neutral's gap: closure "
              f"{cell(c['closure_at_neutral_gap'])}  open {cell(c['open_at_neutral_gap'])}")
    print()
    print(f"{'emotion':<12}{'AU rises vs neutral (the targets with the layers)':<52}{'moves':>6}"
          f"{'largest other':>26}{'pitch deg (target)':>20}{'head motion':>14}")
    for e, a in q["action_units"].items():
        target = q["target_action_units"][e]["au_rise"]
        units = " ".join(f"AU{au}{v:+.2f}({target[au]:.2f})" for au, v in a["au_rise"].items())
        other = f"{a['largest_other_shape']} {a['largest_other_change']:+.2f}"
        t = q["target_action_units"][e]
        print(f"{e:<12}{units:<52}{'yes' if a['moves_as_aus_say'] else 'NO':>6}{other:>26}"
              f"{a['head_pitch_change_deg']:>+7.2f}({t['head_pitch_change_deg']:+.1f})"
              f"{a['head_motion_ratio']:>7.2f}({t['head_motion_ratio']:.2f})")


def print_intensity(q: dict) -> None:
    print()
    for e, r in q["intensity"].items():
        print(f"{e}: mean rise of its AUs' shapes {r['rise_at_0.5']:+.3f} at intensity 0.5, "
              f"{r['rise_at_1']:+.3f} at 1 (ratio {r['rise_at_0.5'] / r['rise_at_1']:.2f})")


def twin_cost(model_dir: Path, corpus: Path, rounds: int = 5) -> dict:
    """Seconds per take, neutral against angry (sampled beside its neutral twins), alternated on
    one held-out clip so both see the same machine load; their ratio is the twins' cost."""
    import time

    import torch

    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split

    torch.set_num_threads(1)
    model, clip = load_model(model_dir), load_split(corpus, "test", 1)
    seconds = {"neutral": [], "angry": []}
    for _ in range(rounds):
        for emotion in seconds:
            started = time.perf_counter()
            emotion_takes(model, clip, emotion, 1.0, card_steps(model))
            seconds[emotion].append(time.perf_counter() - started)
    median = {e: float(np.median(v)) for e, v in seconds.items()}
    return {"clip_seconds": clip[0].face.shape[0] / 30.0, "seconds_per_take": median,
            "ratio": median["angry"] / median["neutral"]}


def card_steps(model) -> int:
    from engine.generation.settings import card_sampler

    return card_sampler(model.card)["steps"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--shipped", type=Path, default=ROOT / "out" / "models" / "speech",
                   help="the model to compare neutral lip-sync with (tools.train_default's speech model; skipped "
                        "when the folder has no card)")
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--clips", type=int, default=150)
    p.add_argument("--steps", type=int, default=None, help="sampler steps (default: the model card's)")
    p.add_argument("--split", default="test", choices=("val", "test"),
                   help="val to choose settings on, test (held out) to report")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "emotion_quality.json")
    p.add_argument("--write-card", action="store_true", help="record the figures in the model card")
    p.add_argument("--speed", action="store_true", help="only time a neutral against an angry take (the neutral twins' cost)")
    p.add_argument("--snapshots", action="store_true",
                   help="only neutral lip-sync of --model's kept snapshots and --shipped (choose on --split val)")
    p.add_argument("--seed-sets", default="0", help="--snapshots: seed offsets, comma-separated (e.g. 0,1000,2000)")
    args = p.parse_args(argv)
    if args.snapshots:
        seed_sets = tuple(int(x) for x in args.seed_sets.split(","))
        compared = [args.shipped] if (args.shipped / "card.json").is_file() else []
        q = neutral_lip_sync([*snapshot_folders(args.model), *compared], args.corpus, args.clips, args.steps, args.split,
                             seed_sets)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"split": args.split, "clips": args.clips, "neutral": q}, indent=2))
        return 0
    if args.speed:
        cost = twin_cost(args.model, args.corpus)
        print(f"one take of a {cost['clip_seconds']:.1f} s clip: neutral {cost['seconds_per_take']['neutral']:.2f} s, "
              f"angry {cost['seconds_per_take']['angry']:.2f} s, ratio {cost['ratio']:.2f}")
        return 0
    q = evaluate(args.model, args.shipped, args.corpus, args.clips, args.steps, args.split)
    print_tables(q)
    print_intensity(q)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(q, indent=2))
    if args.write_card:
        card_path = args.model / "card.json"
        card = json.loads(card_path.read_text())
        card.setdefault("metrics", {})["held_out_synthetic_emotion"] = json.loads(json.dumps(
            {k: q[k] for k in ("clips", "steps", "lip_sync", "compared_neutral", "within_tolerance", "paired_changes",
                               "action_units", "intensity")}))
        card_path.write_text(json.dumps(card, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
