"""Lip sync on the real-speech development set (../shared/real_speech_dev), audio only and with
the recogniser's pins; a development tool, never shipped, and the set is never trained on.

    REAL_SPEECH_DEV=DIR .venv/bin/python -m tools.real_speech_dev [--clips N] [--part all|validation|test]
        [--conditions loudness,s1.0,s0.5,...] [--emotion NAME] [--json out/real_speech_dev.json]

The set's phone timings are pocketsphinx forced alignments of the true transcripts (its README):
they are the reference. Each clip gets one take (seed = its manifest row) per condition, with the default
sampler; lips are the demo head's inner-lip gap (tools.quality.DemoHeadAperture), closed below 15 %
and open above 40 % of the clip's 95th-percentile gap (engine.research.metrics). Figures are pooled over
events (every bilabial counts once) with a 95 % bootstrap interval over clips. Conditions:
  loudness      the loudness baseline of tools.quality
  s1.0, s0.5    the model from the audio alone
  s1.0_recognised, s0.5_recognised   with the confident bilabials of engine.speech.recognition pinned
  s1.0_transcript                    with the true transcript aligned and pinned (issue 20, item 3)
The recogniser's output is cached per audio content hash in out/recognition_cache.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RECOGNITION_CACHE = ROOT / "out" / "recognition_cache"
# Sources by name prefix, most specific first ("cathy_arctic_" before "arctic_").
SOURCES = (("cathy_arctic_", "cathy_arctic"), ("vctk_", "vctk"), ("arctic_", "arctic"), ("mfa_", "mfa"),
           ("librispeech_", "librispeech"))
# Settings are chosen on the validation part: half the speakers (7 of 13, each source's first ones;
# by name prefix), so that both parts mix clean studio prompts with harder recordings. The
# cathy+arctic sources alone were too easy to choose by (every recognised bilabial there is real).
VALIDATION_SPEAKERS = ("cathy_arctic_", "vctk_p225_", "vctk_p227_", "vctk_p240_", "arctic_aew_", "arctic_slt_",
                       "librispeech_61-")
PHONE_TYPES = ("P", "B", "M")
OPEN_VOWEL_TYPES = ("AA", "AE", "AH", "AO", "AW", "AY")


def dev_set_folder() -> Path | None:
    """REAL_SPEECH_DEV when set, else ../shared/real_speech_dev beside the repository; None if absent."""
    given = os.environ.get("REAL_SPEECH_DEV")
    folder = Path(given) if given else ROOT.parent / "shared" / "real_speech_dev"
    return folder if (folder / "manifest.tsv").is_file() else None


# What a tool that needs the development set says without it.
NO_DEV_SET = "error: no real-speech development set (REAL_SPEECH_DEV or ../shared/real_speech_dev)"


def source_of(name: str) -> str:
    for prefix, source in SOURCES:
        if name.startswith(prefix):
            return source
    return "other"


def part_of(name: str) -> str:
    return "validation" if name.startswith(VALIDATION_SPEAKERS) else "test"


@dataclass
class DevClip:
    name: str
    source: str
    text: str
    samples: np.ndarray  # 16 kHz mono float32
    phones: list  # (label, start s, end s), the set's reference
    n_frames: int  # at the model's 30 fps
    index: int  # its row in the manifest: the seed of its takes, whichever part is loaded


def load_dev_set(folder: Path, limit: int | None = None, part: str = "all", names=None) -> list[DevClip]:
    """The set's clips in manifest order: of one part, or only those `names` when given."""
    from engine.speech.audio import SAMPLE_RATE, load_audio
    from engine.core.timing import frames_for_duration

    clips = []
    lines = (folder / "manifest.tsv").read_text(encoding="utf-8").splitlines()[1:]
    for index, line in enumerate(lines):
        name, audio_file = line.split("\t")[:2]
        if (part != "all" and part_of(name) != part) or (names is not None and name not in names):
            continue
        samples = load_audio(folder / audio_file)
        phones = [(p["phone"], float(p["start"]), float(p["end"]))
                  for p in json.loads((folder / f"{name}.phones.json").read_text(encoding="utf-8"))]
        text = (folder / f"{name}.txt").read_text(encoding="utf-8").strip()
        clips.append(DevClip(name, source_of(name), text, samples, phones,
                             frames_for_duration(samples.shape[0] / SAMPLE_RATE, 30.0), index))
        if limit and len(clips) >= limit:
            break
    return clips


def held_out_clips(corpus: Path, limit: int | None) -> list[DevClip]:
    """The held-out synthetic split (tools.quality's clips, seeds as there) as DevClips: exact
    phone timings, the voice as the source."""
    from engine.research.datasets import load_split

    return [DevClip(u.path.stem, u.voice, u.text, u.samples, list(u.phones), u.face.shape[0], i)
            for i, u in enumerate(load_split(corpus, "test", limit))]


# --- scoring ----------------------------------------------------------------------------------

def clip_counts(aperture: np.ndarray, phones) -> dict[str, tuple[int, int]]:
    """(hits, events) per figure of one clip: closure per bilabial type and overall, open vowels
    with and without AH, and false-closure frames."""
    from engine.research import metrics

    closures = metrics.bilabial_closures(aperture, phones)
    openings = metrics.vowel_openings(aperture, phones)
    counts = {"closure": (sum(c for _, c in closures), len(closures))}
    for t in PHONE_TYPES:
        counts[f"closure_{t}"] = (sum(c for label, c in closures if label == t),
                                  sum(label == t for label, _ in closures))
    counts["open"] = (sum(o for _, o in openings), len(openings))
    counts["open_without_AH"] = (sum(o for label, o in openings if label != "AH"),
                                 sum(label != "AH" for label, _ in openings))
    for v in OPEN_VOWEL_TYPES:
        counts[f"open_{v}"] = (sum(o for label, o in openings if label == v), sum(label == v for label, _ in openings))
    counts["false_closure"] = metrics.false_closure_frames(aperture, phones)
    return counts


def summarise(per_clip: list[dict], groups: list[str], n_resamples: int = 2000) -> dict:
    """Pooled figures with bootstrap intervals, overall and per group (a source or a part):
    {group: {figure: {"value", "low", "high", "events", "clips"}}}."""
    from engine.research.metrics import bootstrap_ratio

    out = {}
    for group in ["all", *sorted(set(groups))]:
        rows = [c for c, g in zip(per_clip, groups) if group in ("all", g)]
        figures = {}
        for figure in rows[0]:
            num = [r[figure][0] for r in rows]
            den = [r[figure][1] for r in rows]
            value, low, high = bootstrap_ratio(num, den, n_resamples)
            figures[figure] = {"value": value, "low": low, "high": high, "events": int(sum(den)),
                               "clips": sum(d > 0 for d in den)}
        out[group] = figures
    return out


# --- predictions ------------------------------------------------------------------------------

def loudness_faces(model, clips: list[DevClip]) -> list[np.ndarray]:
    """tools.quality's loudness baseline, its jaw scaled by the default model's training statistics
    (there is no target motion for real speech)."""
    from tools.quality import loudness_baseline

    jaw = model.layout.face.index("jawOpen")
    rest = model.face_norm.mean.copy()
    rest[jaw] = 0.0
    jaw_p95 = float(model.face_norm.mean[jaw] + 1.645 * model.face_norm.std[jaw])
    return [loudness_baseline(c.samples, c.n_frames, rest, jaw, jaw_p95) for c in clips]


def recognitions(clips: list[DevClip], cache_folder: Path = RECOGNITION_CACHE, log=print) -> list:
    from engine.speech.recognition import RecognitionCache, recognise

    cache = RecognitionCache(cache_folder)
    out, started = [], time.perf_counter()
    for i, c in enumerate(clips):
        out.append(recognise(c.samples, cache))
        if (i + 1) % 10 == 0:
            log(f"  recognised {i + 1}/{len(clips)} clips, {time.perf_counter() - started:.0f} s")
    return out


def constraints_for(condition: str, model, clips: list[DevClip], recognition_settings=None) -> list:
    """Per clip: None, the recogniser's pins, or the aligned true transcript's pins (with the
    aligner's message when it refused)."""
    if condition.endswith("_recognised"):
        from engine.speech.recognition import RecognitionSettings, recognised_constraints

        settings = recognition_settings or RecognitionSettings()
        return [recognised_constraints(r, model.layout.face, 30.0, c.n_frames, settings=settings)
                for c, r in zip(clips, recognitions(clips))]
    if condition.endswith("_transcript"):
        from engine.speech.alignment import shared_aligner
        from engine.speech.transcript_constraints import transcript_constraints

        return [transcript_constraints(c.samples, c.text, model.layout.face, 30.0, c.n_frames,
                                       aligner=shared_aligner()) for c in clips]
    return [None] * len(clips)


def model_faces(model, clips: list[DevClip], guidance: float, constraints: list,
                emotion: str | None = None) -> list[np.ndarray]:
    """One take per clip with the default sampler (the model card's), seed = the clip's manifest
    row; `emotion`: spoken in it at intensity 1 (a model with emotions)."""
    from engine.core.emotion import EmotionCurve
    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.sampling import SampleSettings

    sampler = model.card.get("sampler", {})
    faces = []
    for c, pins in zip(clips, constraints):
        settings = SampleSettings(seed=c.index, guidance=guidance, steps=sampler.get("steps"), eta=sampler.get("eta"))
        curve = None if emotion is None else EmotionCurve.constant(emotion, 1.0, c.n_frames)
        faces.append(run(GenerationJob(model, GenerationRequest(c.samples, 30.0, c.n_frames, settings, pins,
                                                                emotion=curve)))[0].face)
    return faces


def guidance_of(condition: str) -> float:
    return float(condition.split("_")[0].removeprefix("s"))


def grouped(per_clip: dict[str, dict], sources: dict[str, str] | None = None) -> dict:
    """The pooled figures of one condition from its per-clip counts: overall, per source (by name
    unless `sources` names them, e.g. the held-out split's voices), per part."""
    names = list(per_clip)
    rows = [per_clip[n] for n in names]
    return {"all": summarise(rows, ["all"] * len(rows))["all"],
            "source": summarise(rows, [(sources or {}).get(n) or source_of(n) for n in names]),
            "part": summarise(rows, [part_of(n) for n in names])}


def merged(results: list[dict]) -> dict:
    """Saved runs (their JSON) as one table, regrouped with the current parts; later runs'
    conditions replace earlier ones of the same name."""
    out = {key: results[0][key] for key in ("clips", "audio_seconds")}
    out["conditions"] = {}
    for r in results:
        for name, c in r["conditions"].items():
            out["conditions"][name] = {**c, **grouped({k: {f: tuple(v) for f, v in counts.items()}
                                                       for k, counts in c["per_clip"].items()})}
    return out


def evaluate(model, clips: list[DevClip], conditions, recognition_settings=None, log=print,
             emotion: str | None = None) -> dict:
    from tools.quality import DemoHeadAperture

    aperture = DemoHeadAperture(model.layout.face)
    out = {"clips": len(clips), "audio_seconds": round(sum(c.samples.shape[0] for c in clips) / 16000, 1),
           "conditions": {}}
    for condition in conditions:
        started = time.perf_counter()
        extra = {}
        if condition == "loudness":
            faces = loudness_faces(model, clips)
        else:
            pins = constraints_for(condition, model, clips, recognition_settings)
            if condition.endswith("_transcript"):
                extra = transcript_report(clips, pins)
                pins = [p.constraints for p in pins]
            extra["pinned_frames"] = int(sum(p.face_mask.any(axis=1).sum() for p in pins if p is not None))
            faces = model_faces(model, clips, guidance_of(condition), pins, emotion)
        per_clip = {c.name: clip_counts(aperture(f), c.phones) for c, f in zip(clips, faces)}
        out["conditions"][condition] = {**grouped(per_clip, {c.name: c.source for c in clips}), "per_clip": per_clip,
                                        **extra}
        log(f"  {condition}: {time.perf_counter() - started:.0f} s")
    return out


def transcript_report(clips: list[DevClip], results) -> dict:
    refused = [{"clip": c.name, "message": r.message} for c, r in zip(clips, results) if r.alignment is None]
    return {"aligned": len(clips) - len(refused), "refused": refused}


# --- printing ---------------------------------------------------------------------------------

FIGURES = (("closure", "closure"), ("closure_P", "P"), ("closure_B", "B"), ("closure_M", "M"),
           ("open", "open"), ("open_without_AH", "open w/o AH"), ("open_AH", "AH"), ("false_closure", "false closure"))


def _cell(f: dict) -> str:
    return f"{f['value']:.3f} [{f['low']:.2f}, {f['high']:.2f}]"


def print_table(r: dict, label: str = "real_speech_dev") -> None:
    first = next(iter(r["conditions"].values()))["all"]
    print(f"{label}: {r['clips']} clips ({r['audio_seconds']} s), {first['closure']['events']} bilabials "
          f"(P {first['closure_P']['events']}, B {first['closure_B']['events']}, M {first['closure_M']['events']}), "
          f"{first['open']['events']} open vowels ({first['open_without_AH']['events']} without AH), "
          f"{first['false_closure']['events']} frames in other phones; one take each, pooled over events, "
          "[95 % bootstrap interval over clips]")
    print(f"{'condition':<20}" + "".join(f"{name:>21}" for _, name in FIGURES))
    for condition, c in r["conditions"].items():
        print(f"{condition:<20}" + "".join(f"{_cell(c['all'][key]):>21}" for key, _ in FIGURES))
    for kind in ("source", "part"):
        for condition, c in r["conditions"].items():
            for group, figures in c[kind].items():
                if group == "all":
                    continue
                print(f"  {kind} {group:<13}{condition:<20} n={figures['closure']['clips']:>2} clips, "
                      f"{figures['closure']['events']:>3} bilabials: closure {_cell(figures['closure'])}, "
                      f"M {_cell(figures['closure_M'])}, open w/o AH {_cell(figures['open_without_AH'])}, "
                      f"false closure {_cell(figures['false_closure'])}")
    print_changes(r)
    print_goals(r)
    for condition, c in r["conditions"].items():
        if "aligned" in c:
            print(f"  {condition}: {c['aligned']}/{r['clips']} true transcripts aligned")
            for item in c["refused"]:
                print(f"    refused {item['clip']}: {item['message']}")


def paired_changes(r: dict, figures=("closure", "closure_M", "open_without_AH", "open_AH", "open", "false_closure")
                   ) -> dict:
    """For every condition X_recognised beside X: the change per figure on the same clips, with a
    paired bootstrap interval, overall and per part. {"X_recognised": {group: {figure: (d, lo, hi)}}}."""
    out = {}
    for name, lever in r["conditions"].items():
        base = r["conditions"].get(name.removesuffix("_recognised"))
        if name.endswith("_recognised") and base is not None:
            out[name] = _paired(base["per_clip"], lever["per_clip"], figures, ("all", "validation", "test"))
    return out


def _paired(base: dict, lever: dict, figures, groups, sources: dict | None = None) -> dict:
    """{group: {figure: (change, low, high)}} of `lever` against `base` (per-clip counts) on the
    clips both have; a group is "all", a part or a source."""
    from engine.research.metrics import bootstrap_paired_change

    out = {}
    for group in groups:
        clips = [n for n in lever if n in base
                 and group in ("all", part_of(n), (sources or {}).get(n) or source_of(n))]
        if clips:
            out[group] = {f: bootstrap_paired_change(*([c[n][f][i] for n in clips] for c, i in
                                                       ((base, 0), (base, 1), (lever, 0), (lever, 1))))
                          for f in figures}
    return out


COMPARED = ("closure", "closure_P", "closure_B", "closure_M", "open_without_AH", *(f"open_{v}" for v in OPEN_VOWEL_TYPES),
            "open", "false_closure")


def compare_runs(base: dict, lever: dict, figures=COMPARED) -> dict:
    """Two saved runs of this tool: for each condition both have, the lever's change per figure,
    paired over the same clips, overall, per part and per source."""
    out = {}
    for name in lever["conditions"]:
        if name in base["conditions"]:
            b, l = base["conditions"][name]["per_clip"], lever["conditions"][name]["per_clip"]
            sources = sorted({source_of(n) for n in l})
            both = [f for f in figures if all(f in c for c in (*b.values(), *l.values()))]
            out[name] = _paired(b, l, both, ("all", "validation", "test", *sources))
    return out


def print_changes(r: dict) -> None:
    for name, groups in paired_changes(r).items():
        for group, figures in groups.items():
            print(f"  change {name} - {name.removesuffix('_recognised')} ({group}, paired over clips): " + ", ".join(
                f"{f} {d:+.3f} [{lo:+.3f}, {hi:+.3f}]" for f, (d, lo, hi) in figures.items()))


def print_comparison(changes: dict) -> None:
    for name, groups in changes.items():
        for group, figures in groups.items():
            print(f"  {name} ({group}): " + ", ".join(f"{f} {d:+.3f} [{lo:+.3f}, {hi:+.3f}]"
                                                      for f, (d, lo, hi) in figures.items()))


# Issue 20's goals for the audio-only path (the recogniser's pins and floors, the default sampler):
# (name, condition, figure, at least).
GOALS_AT_LEAST = (("closure_s1.0", "s1.0_recognised", "closure", 0.90),
                  ("closure_s0.5", "s0.5_recognised", "closure", 0.88),
                  ("M_s1.0", "s1.0_recognised", "closure_M", 0.85), ("M_s0.5", "s0.5_recognised", "closure_M", 0.85),
                  ("open_without_AH_s1.0", "s1.0_recognised", "open_without_AH", 0.95),
                  ("open_without_AH_s0.5", "s0.5_recognised", "open_without_AH", 0.95),
                  ("closure_with_transcript", "s1.0_transcript", "closure", 0.97))
TRANSCRIPTS_ALIGNED = 0.98  # share of the true transcripts that must align


def goals(r: dict) -> dict:
    """Each goal of issue 20 the run has the conditions for: {name: {"value", "goal", "met", ...}}.
    Against the shipped model (AH not below it, false closure not above it), a goal is met when
    the paired change is on the right side of 0 or its 95 % interval includes 0 (level)."""
    conditions, out = r["conditions"], {}
    for name, condition, figure, least in GOALS_AT_LEAST:
        if condition in conditions:
            f = conditions[condition]["all"][figure]
            out[name] = {"value": f["value"], "low": f["low"], "high": f["high"], "goal": f">= {least}",
                         "met": bool(f["value"] >= least)}
    for lever, changes in paired_changes(r).items():
        s = lever.removesuffix("_recognised")
        for figure, sign, words in (("open_AH", 1, "not below"), ("false_closure", -1, "not above")):
            d, lo, hi = changes["all"][figure]
            out[f"{figure}_{s}"] = {"value": conditions[lever]["all"][figure]["value"],
                                    "shipped": conditions[s]["all"][figure]["value"], "change": [d, lo, hi],
                                    "goal": f"{words} the shipped model's", "met": bool(sign * d >= 0 or lo <= 0 <= hi)}
    for condition, c in conditions.items():
        if "aligned" in c:
            share = c["aligned"] / r["clips"]
            out["transcripts_aligned"] = {"value": share, "goal": f">= {TRANSCRIPTS_ALIGNED}",
                                          "met": bool(share >= TRANSCRIPTS_ALIGNED)}
    return out


def print_goals(r: dict) -> None:
    for name, g in goals(r).items():
        extra = f" (shipped {g['shipped']:.3f}, change {g['change'][0]:+.3f} [{g['change'][1]:+.3f}, " \
                f"{g['change'][2]:+.3f}])" if "shipped" in g else ""
        print(f"  goal {name}: {g['value']:.3f}{extra}, {g['goal']}: {'met' if g['met'] else 'NOT met'}")


def flat(r: dict) -> dict:
    """{condition: {figure: value}}, the goals and the details, for out/quality.json."""
    return {**{cond: {k: v["value"] for k, v in c["all"].items()} for cond, c in r["conditions"].items()},
            "goals": goals(r), "details": r}


SKIPPED = "real_speech_dev: skipped, no ../shared/real_speech_dev beside the repository (or REAL_SPEECH_DEV=DIR)"
DEFAULT_CONDITIONS = ("loudness", "s1.0", "s0.5", "s1.0_recognised", "s0.5_recognised", "s1.0_transcript")


HELD_OUT_CONDITIONS = ("s1.0", "s0.5", "s1.0_recognised", "s0.5_recognised")


def run_dev_set(model_dir: Path, folder: Path, conditions=DEFAULT_CONDITIONS, limit: int | None = None,
                part: str = "all", recognition_settings=None, log=print, emotion: str | None = None) -> dict:
    clips = load_dev_set(folder, limit, part)
    result = evaluate(_model(model_dir), clips, conditions, recognition_settings, log, emotion)
    result["emotion"] = emotion or "none"
    result["folder"] = str(folder)
    result["reference"] = "the set's phones.json (pocketsphinx forced alignment of the true transcripts)"
    return result


def run_held_out(model_dir: Path, corpus: Path, limit: int | None, conditions=HELD_OUT_CONDITIONS,
                 recognition_settings=None, log=print) -> dict:
    result = evaluate(_model(model_dir), held_out_clips(corpus, limit), conditions, recognition_settings, log)
    result["reference"] = "the corpus's exact phone timings (held-out split)"
    return result


def sweep(model_dir: Path, folder: Path, part: str, guidance: float, choices, log=print) -> dict:
    """The recognised condition at `guidance` on one part for each RecognitionSettings in `choices`
    (the validation part picks the gate): {repr(settings): figures of the part}."""
    model, clips = _model(model_dir), load_dev_set(folder, None, part)
    out = {}
    for settings in choices:
        r = evaluate(model, clips, [f"s{guidance}_recognised"], settings, log)
        out[repr(settings)] = {"settings": settings.__dict__, **next(iter(r["conditions"].values()))}
        c = out[repr(settings)]["all"]
        log(f"  s = {guidance}, {settings}: closure {_cell(c['closure'])}, M {_cell(c['closure_M'])}, "
            f"open w/o AH {_cell(c['open_without_AH'])}, AH {_cell(c['open_AH'])}, false closure {_cell(c['false_closure'])}")
    return out


def _model(model_dir: Path):
    import torch

    from engine.models.checkpoint import load_model

    torch.set_num_threads(1)
    return load_model(model_dir)


def main(argv=None) -> int:
    from engine.core.emotion import EMOTIONS
    from engine.speech.recognition import RecognitionSettings

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--clips", type=int, default=None, help="the first N clips only")
    p.add_argument("--part", choices=("all", "validation", "test"), default="all")
    p.add_argument("--emotion", choices=EMOTIONS, default=None,
                   help="every take in this emotion at intensity 1 (a model with emotions; the dev set only)")
    p.add_argument("--conditions", default=None, help="comma-separated (default: " + ",".join(DEFAULT_CONDITIONS) + ")")
    p.add_argument("--min-posterior", type=float, default=RecognitionSettings.min_posterior)
    p.add_argument("--no-agreement", action="store_true", help="gate on the word posterior alone")
    p.add_argument("--no-open-vowels", action="store_true", help="pin no jaw opening beside recognised bilabials")
    p.add_argument("--vowel-floor", type=float, default=RecognitionSettings.vowel_floor,
                   help="share of the viseme's jaw opening held at least at recognised AA AE AO AW AY (0: none)")
    p.add_argument("--vowel-floor-sweep", default=None, metavar="F1,F2,...",
                   help="instead: the recognised condition at s = 1 and 0.5 on --part for each vowel floor share")
    p.add_argument("--same-word-vowels", action="store_true",
                   help="open only the vowels beside a pinned bilabial in its own word")
    p.add_argument("--sweep", default=None, metavar="P1,P2,...",
                   help="instead: the recognised condition at s = 1 on --part for each word-posterior gate, "
                        "with the allphone agreement (0.5) or without it (0.5p)")
    p.add_argument("--tables", default=None, metavar="A.json,B.json",
                   help="instead: print saved runs of this tool as one table (no generation)")
    p.add_argument("--held-out", type=int, default=0, metavar="N",
                   help="score the first N clips of the held-out synthetic split instead (default conditions: "
                        + ",".join(HELD_OUT_CONDITIONS) + ")")
    p.add_argument("--compare", default=None, metavar="BASE.json,LEVER.json",
                   help="instead: the paired change of each condition both saved runs have (no generation)")
    p.add_argument("--label", default="real_speech_dev", help="with --tables: the table's name")
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "real_speech_dev.json")
    args = p.parse_args(argv)
    settings = RecognitionSettings(min_posterior=args.min_posterior, allphone_agreement=not args.no_agreement,
                                   open_vowels=not args.no_open_vowels, same_word_vowels=args.same_word_vowels,
                                   vowel_floor=args.vowel_floor)
    if args.compare:
        base, lever = (json.loads(Path(f).read_text()) for f in args.compare.split(","))
        print(f"paired changes, second run minus first ({args.compare}), 95 % bootstrap over clips:")
        print_comparison(compare_runs(base, lever))
        return 0
    if args.tables:
        print_table(merged([json.loads(Path(f).read_text()) for f in args.tables.split(",")]), args.label)
        return 0
    if args.sweep:
        choices = [RecognitionSettings(min_posterior=float(g.rstrip("p")), allphone_agreement=not g.endswith("p"),
                                       open_vowels=not args.no_open_vowels) for g in args.sweep.split(",")]
        r = sweep(args.model, dev_set_folder(), args.part, 1.0, choices)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(r, indent=2))
        return 0
    if args.vowel_floor_sweep:
        choices = [replace(settings, vowel_floor=float(f)) for f in args.vowel_floor_sweep.split(",")]
        r = {f"s{g}": sweep(args.model, dev_set_folder(), args.part, g, choices) for g in (1.0, 0.5)}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(r, indent=2))
        return 0
    if args.held_out:
        conditions = args.conditions.split(",") if args.conditions else HELD_OUT_CONDITIONS
        r = run_held_out(args.model, args.corpus, args.held_out, conditions, settings)
        label = "held-out synthetic split"
    else:
        folder = dev_set_folder()
        if folder is None:
            print(SKIPPED)
            return 0
        r = run_dev_set(args.model, folder, (args.conditions or ",".join(DEFAULT_CONDITIONS)).split(","),
                        args.clips, args.part, settings, emotion=args.emotion)
        label = "real_speech_dev"
    r["recognition_settings"] = settings.__dict__
    print_table(r, label)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
