"""What a transcript buys: lip sync with and without it, and how exactly the aligner times phones.

    .venv/bin/python -m tools.transcript_quality [--model DIR] [--corpus data/corpus] [--clips 60]
        [--takes 3] [--span S] [--strength X] [--rounding] [--timing-per-voice 8]
        [--real-speech LIST.tsv] [--real-takes 5] [--json out/transcript_quality.json]

1. Held-out synthetic split (the quality table's clips; their transcripts are the corpus 'text'):
   bilabial-closure share, open-vowel share and lip DTW (mm; on the demo head and with the
   channel proxy of engine.speech.phonemes) of K takes per clip generated from the audio alone and with
   the transcript's lip constraints (same seeds), plus
   the aligner's phone-onset error against the corpus's exact phone timings.
2. Alignment timing per voice on the other splits (every synthetic voice of the corpus), cheap.
3. Real speech, when a list of recordings with known text is given (lines: audio path, a tab,
   the transcript; `make real-speech` writes data/real_speech/manifest.tsv): whether the aligner
   accepts each recording's own transcript and rejects the others' with the user's message, and
   the lip-sync table (loudness baseline, model at s = 0.5 and 1.0, at s = 1.0 with the
   transcript; K takes each). Nobody labelled these recordings: the reference phones are the
   aligner's own, and the target is the corpus's procedural target built from them, so the
   with-transcript row pins closures exactly where the reference puts them, and no timing
   error can be reported.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.speech.phonemes import SILENCE

ROOT = Path(__file__).resolve().parents[1]
# The dictionary has no schwa symbol: its AH is the corpus's AH or AX.
_SAME_PHONE = {"AX": "AH"}


def _unified(label: str) -> str:
    return _SAME_PHONE.get(label, label)


def matched_phones(aligned, reference) -> list[tuple[tuple, tuple]]:
    """Pairs (aligned phone, reference phone) of equal label on a minimum-edit path between the
    two spoken phone sequences (silences left out); phones are (label, start s, end s)."""
    a = [p for p in aligned if p[0] != SILENCE]
    r = [p for p in reference if p[0] != SILENCE]
    cost = np.zeros((len(a) + 1, len(r) + 1))
    cost[:, 0], cost[0, :] = np.arange(len(a) + 1), np.arange(len(r) + 1)
    for i in range(1, len(a) + 1):
        for j in range(1, len(r) + 1):
            cost[i, j] = min(cost[i - 1, j] + 1, cost[i, j - 1] + 1,
                             cost[i - 1, j - 1] + (_unified(a[i - 1][0]) != _unified(r[j - 1][0])))
    pairs, i, j = [], len(a), len(r)
    while i and j:
        same = _unified(a[i - 1][0]) == _unified(r[j - 1][0])
        if cost[i, j] == cost[i - 1, j - 1] + (not same):
            if same:
                pairs.append((a[i - 1], r[j - 1]))
            i, j = i - 1, j - 1
        elif cost[i, j] == cost[i - 1, j] + 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


def onset_errors(aligned, reference) -> np.ndarray:
    """Signed onset errors in seconds (aligned minus reference) of the matched phones."""
    return np.array([x[1] - y[1] for x, y in matched_phones(aligned, reference)], np.float64)


def _timing_summary(errors: list[float], accepted: int, tried: int) -> dict:
    e = np.asarray(errors, np.float64)
    return {"utterances": tried, "aligned": accepted, "phones": int(e.size),
            "median_abs_onset_error_ms": float(np.median(np.abs(e)) * 1000) if e.size else float("nan"),
            "median_signed_onset_error_ms": float(np.median(e) * 1000) if e.size else float("nan"),
            "p90_abs_onset_error_ms": float(np.percentile(np.abs(e), 90) * 1000) if e.size else float("nan"),
            "share_within_20ms": float(np.mean(np.abs(e) <= 0.02)) if e.size else float("nan")}


def held_out(model_dir: Path, corpus: Path, n_clips: int, steps: int, guidance: float, takes: int,
             transcript, log=print) -> dict:
    import torch

    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.settings import SampleSettings
    from engine.models.checkpoint import load_model
    from engine.research.datasets import load_split
    from engine.speech.alignment import shared_aligner
    from engine.speech.phonemes import lip_aperture_proxy
    from engine.speech.transcript_constraints import transcript_constraints
    from tools.quality import DemoHeadAperture, lip_sync_scores

    torch.set_num_threads(1)
    model = load_model(model_dir)
    clips = load_split(corpus, "test", n_clips)
    apertures = {"demo_head": DemoHeadAperture(model.layout.face),
                 "channel_proxy": lambda face: lip_aperture_proxy(face, model.layout.face)}
    aligner = shared_aligner()
    plain, pinned, errors, messages = [], [], [], defaultdict(int)
    accepted = 0
    align_seconds = 0.0
    started = time.perf_counter()
    for i, u in enumerate(clips):
        n = u.face.shape[0]
        t0 = time.perf_counter()
        tc = transcript_constraints(u.samples, u.text, model.layout.face, 30.0, n, settings=transcript, aligner=aligner)
        align_seconds += time.perf_counter() - t0
        if tc.alignment is not None:
            accepted += 1
            errors.extend(onset_errors(tc.alignment.phone_tuples(), u.phones).tolist())
        if tc.message:
            messages[tc.message] += 1
        # K takes from one job: each take is one sample, the shares average over all of them.
        settings = SampleSettings(takes=takes, steps=steps, guidance=guidance, seed=i)
        plain.extend(t.face for t in run(GenerationJob(model, GenerationRequest(u.samples, 30.0, n, settings))))
        pinned.extend(t.face for t in run(GenerationJob(model, GenerationRequest(u.samples, 30.0, n, settings,
                                                                                tc.constraints))))
        if (i + 1) % 10 == 0:
            log(f"  {i + 1}/{len(clips)} clips, {time.perf_counter() - started:.0f} s")
    repeated = [u for u in clips for _ in range(takes)]
    audio_seconds = sum(u.samples.shape[0] for u in clips) / 16000
    return {"clips": len(clips), "takes_per_clip": takes, "voices": sorted({u.voice for u in clips}),
            "guidance": guidance, "steps": steps, "transcript_settings": dataclasses.asdict(transcript),
            "results": {kind: {"target": lip_sync_scores(aperture, clips, [u.face for u in clips]),
                               "without_transcript": lip_sync_scores(aperture, repeated, plain),
                               "with_transcript": lip_sync_scores(aperture, repeated, pinned)}
                        for kind, aperture in apertures.items()},
            "alignment": {**_timing_summary(errors, accepted, len(clips)),
                          "realtime_factor": audio_seconds / max(align_seconds, 1e-9)},
            "messages": dict(messages), "seconds": round(time.perf_counter() - started, 1)}


def timing_per_voice(corpus: Path, per_voice: int) -> dict:
    """Alignment acceptance and onset error for `per_voice` utterances of every voice (val + train)."""
    from engine.research.datasets import load_split
    from engine.speech.alignment import AlignmentError, shared_aligner

    aligner = shared_aligner()
    by_voice: dict[str, list] = defaultdict(list)
    for split in ("val", "train"):
        for u in load_split(corpus, split):
            if len(by_voice[u.voice]) < per_voice:
                by_voice[u.voice].append(u)
    out, all_errors, all_ok, all_n = {}, [], 0, 0
    for voice, utterances in sorted(by_voice.items()):
        errors, ok = [], 0
        for u in utterances:
            try:
                alignment = aligner.align(u.samples, u.text)
            except AlignmentError:
                continue
            ok += 1
            errors.extend(onset_errors(alignment.phone_tuples(), u.phones).tolist())
        out[voice] = _timing_summary(errors, ok, len(utterances))
        all_errors += errors
        all_ok += ok
        all_n += len(utterances)
    out["all"] = _timing_summary(all_errors, all_ok, all_n)
    return out


REAL_REFERENCE = ("reference phone timings: pocketsphinx forced alignment of the true transcript "
                  "(engine/speech/alignment.py), not a human labelling")


# A sentence none of the recordings says: the "wrong transcript" check.
UNRELATED_SENTENCE = "The birch canoe slid on the smooth planks."


def real_speech(list_file: Path) -> dict:
    """Own transcript accepted? An unrelated sentence and every other recording's transcript
    rejected, with the message the user sees? (Another recording may share most of the words,
    as the card names do: its acceptance is listed.)"""
    from engine.speech.alignment import align_transcript, shared_aligner
    from engine.speech.audio import load_audio
    from tools.real_speech import read_manifest

    recordings = [(path, text, load_audio(path)) for path, text in read_manifest(list_file)]
    own, wrong, details, messages, accepted_wrong, unrelated = [], [], [], defaultdict(int), [], []
    for path, text, samples in recordings:
        aligner = shared_aligner()  # each alignment starts afresh (engine/speech/alignment.py resets the front end)
        for other_path, other_text in [(path, text)] + [(p, t) for p, t, _ in recordings if p != path]:
            outcome = align_transcript(samples, other_text, aligner)
            if other_path == path:
                own.append(outcome.alignment is not None)
                details.append({"audio": str(path), "text": text, "message": outcome.message,
                                "score_per_frame": outcome.alignment and outcome.alignment.score_per_frame})
                continue
            wrong.append(outcome.alignment is not None)
            if outcome.alignment is None:
                messages[outcome.message] += 1
            else:
                accepted_wrong.append({"audio": path.name, "text": other_text,
                                       "score_per_frame": round(outcome.alignment.score_per_frame, 1)})
        unrelated.append(align_transcript(samples, UNRELATED_SENTENCE, aligner))
    return {"recordings": len(recordings), "own_transcript_accepted": float(np.mean(own)) if own else float("nan"),
            "other_transcript_rejected": float(1 - np.mean(wrong)) if wrong else float("nan"),
            "accepted_other_transcripts": accepted_wrong, "rejection_messages": dict(messages),
            "unrelated_sentence": UNRELATED_SENTENCE,
            "unrelated_rejected": float(np.mean([o.alignment is None for o in unrelated])) if unrelated else float("nan"),
            "unrelated_messages": sorted({o.message for o in unrelated if o.alignment is None}),
            "details": details}


def procedural_target(samples: np.ndarray, phones, text: str, style, channels) -> tuple[np.ndarray, np.ndarray]:
    """(face in `channels` order, head) the synthetic corpus would pair with this audio and these
    phones: tools.corpus.utterance.animate, the corpus's own target builder."""
    from engine.core.channels import ARKIT_SPEECH_CHANNELS
    from engine.speech.audio import SAMPLE_RATE
    from tools.corpus.synthesis import Phone, Synthesis
    from tools.corpus.utterance import animate

    duration = samples.shape[0] / SAMPLE_RATE
    covered = [Phone(label, start, end) for label, start, end in phones]
    # The target builder needs phones that cover the whole clip.
    if covered[0].start > 0:
        covered.insert(0, Phone(SILENCE, 0.0, covered[0].start))
    if covered[-1].end < duration:
        covered.append(Phone(SILENCE, covered[-1].end, duration))
    face, head = animate(Synthesis(samples, SAMPLE_RATE, covered), text, style, np.random.default_rng(0))
    arkit = {name: i for i, name in enumerate(ARKIT_SPEECH_CHANNELS)}
    ordered = np.stack([face[:, arkit[c]] if c in arkit else np.zeros(face.shape[0], np.float32) for c in channels],
                       axis=1)
    return ordered.astype(np.float32), head


def target_style(model):
    """The corpus speaking style of the model's default style (its most neutral training voice)."""
    from tools.corpus.build import parse_args
    from tools.corpus.voices import speaker_style

    return speaker_style(model.default_style, parse_args([]).seed)


@dataclass
class RealRecording:
    clip: object  # engine.research.datasets.Utterance: phones from the alignment, face = the procedural target
    alignment: object  # engine.speech.alignment.Alignment of its own transcript
    transcript: object  # engine.speech.transcript_constraints.TranscriptConstraints at the CLI's defaults


def aligned_real_clips(list_file: Path, model) -> tuple[list[RealRecording], list[dict]]:
    """The listed recordings whose own transcript aligns; and those that did not, with the message."""
    from engine.core.timing import frames_for_duration
    from engine.research.datasets import Utterance
    from engine.speech.alignment import shared_aligner
    from engine.speech.audio import SAMPLE_RATE, load_audio
    from engine.speech.transcript_constraints import TranscriptSettings, transcript_constraints
    from tools.real_speech import read_manifest

    style = target_style(model)
    recordings, rejected = [], []
    for path, text in read_manifest(list_file):
        # As `python -m engine generate --transcript` does it (alignments do not depend on earlier ones).
        samples = load_audio(path)
        n = frames_for_duration(samples.shape[0] / SAMPLE_RATE, 30.0)
        aligner = shared_aligner()
        tc = transcript_constraints(samples, text, model.layout.face, 30.0, n, settings=TranscriptSettings(),
                                    aligner=aligner)
        if tc.alignment is None:
            rejected.append({"audio": str(path), "message": tc.message})
            continue
        phones = tc.alignment.phone_tuples()
        face, head = procedural_target(samples, phones, text, style, model.layout.face)
        recordings.append(RealRecording(Utterance(Path(path), "real", "real", text, samples, face, head, phones),
                                        tc.alignment, tc))
    return recordings, rejected


def _phone_words(alignment) -> dict[tuple[str, float], str]:
    return {(p.label, p.start): w.word for w in alignment.words for p in w.phones}


def missed_bilabials(aperture, recordings, faces, takes: int) -> list[dict]:
    """Every bilabial that at least one take leaves open: clip, word, time, share of takes closed."""
    from engine.research import metrics
    from engine.speech.phonemes import BILABIALS

    out = []
    for k, r in enumerate(recordings):
        u, words = r.clip, _phone_words(r.alignment)
        apertures = [aperture(f) for f in faces[k * takes:(k + 1) * takes]]
        for phone in u.phones:
            if phone[0] not in BILABIALS:
                continue
            closed = float(np.mean([metrics.bilabial_closure_share(a, [phone]) for a in apertures]))
            if closed < 1.0:
                out.append({"clip": u.path.stem, "word": words.get(phone[:2], "?"), "phone": phone[0],
                            "start_s": round(phone[1], 3), "closed_share": round(closed, 2)})
    return out


def pooled_share(share, aperture, clips, faces, labels) -> float:
    """A share over all phones of `labels` together (clips of many such phones weigh more), where
    tools.quality averages per clip: share(aperture, phones, labels) is a shares function of engine.research.metrics."""
    weighted, total = 0.0, 0
    for u, face in zip(clips, faces):
        n = sum(p[0] in labels for p in u.phones)
        if n:
            weighted += n * share(aperture(face), u.phones, labels)
            total += n
    return weighted / total if total else float("nan")


def real_speech_quality(model_dir: Path, list_file: Path, takes: int = 5, steps: int | None = None,
                        eta: float | None = None, log=print) -> dict:
    """Lip sync on real recordings: loudness baseline, the model at s = 0.5 and 1.0, and at s = 1.0
    with the transcript's lip constraints, scored as tools.quality scores the synthetic split but
    against the procedural target built from the aligned phones."""
    import torch

    from engine.generation.pipeline import GenerationJob, GenerationRequest, run
    from engine.generation.settings import SampleSettings
    from engine.models.checkpoint import load_model
    from engine.research import metrics
    from engine.speech.phonemes import BILABIALS, OPEN_VOWELS
    from tools.quality import DemoHeadAperture, lip_sync_scores, loudness_baseline

    torch.set_num_threads(1)
    model = load_model(model_dir)
    sampler = model.card.get("sampler", {})
    steps = steps or sampler.get("steps")
    eta = sampler.get("eta") if eta is None else eta
    started = time.perf_counter()
    recordings, rejected = aligned_real_clips(list_file, model)
    clips = [r.clip for r in recordings]
    if not clips:
        return {"reference": REAL_REFERENCE, "clips": 0, "rejected": rejected, "results": {}}
    aperture = DemoHeadAperture(model.layout.face)
    jaw = model.layout.face.index("jawOpen")
    rest = model.face_norm.mean.copy()
    rest[jaw] = 0.0
    jaw_p95 = float(np.percentile(np.concatenate([u.face[:, jaw] for u in clips]), 95))
    repeated = [u for u in clips for _ in range(takes)]

    def faces_at(guidance: float, with_transcript: bool) -> list[np.ndarray]:
        faces = []
        for i, r in enumerate(recordings):
            u, n = r.clip, r.clip.face.shape[0]
            constraints = r.transcript.constraints if with_transcript else None
            settings = SampleSettings(takes=takes, steps=steps, eta=eta, guidance=guidance, seed=i)
            faces.extend(t.face for t in run(GenerationJob(model, GenerationRequest(u.samples, 30.0, n, settings,
                                                                                    constraints))))
        return faces

    predictions = {"loudness_baseline": [loudness_baseline(u.samples, u.face.shape[0], rest, jaw, jaw_p95)
                                         for u in repeated],
                   "model_s0.5": faces_at(0.5, False), "model_s1.0": faces_at(1.0, False),
                   "model_s1.0_transcript": faces_at(1.0, True)}
    results = {}
    for name, (rows, faces) in {"target": (clips, [u.face for u in clips]),
                                **{n: (repeated, f) for n, f in predictions.items()}}.items():
        results[name] = {
            **lip_sync_scores(aperture, rows, faces),
            # Real clips hold one to eight bilabials: pooled over all of them as well.
            "bilabial_closure_share_pooled": pooled_share(metrics.bilabial_closure_share, aperture, rows, faces,
                                                          BILABIALS),
            # The dictionary spells every schwa AH, so real speech's "open vowels" include them.
            "open_vowel_share_without_AH": float(np.nanmean(
                [metrics.open_vowel_share(aperture(f), u.phones, OPEN_VOWELS - {"AH"}) for u, f in zip(rows, faces)]))}
    with warnings.catch_warnings():  # a clip without bilabials has no closure share (NaN), as it should
        warnings.simplefilter("ignore", RuntimeWarning)
        per_clip = {u.path.stem: {name: lip_sync_scores(aperture, [u] * takes, faces[k * takes:(k + 1) * takes])
                                  for name, faces in predictions.items()} for k, u in enumerate(clips)}
    labels = [p[0] for u in clips for p in u.phones]
    log(f"  real speech scored in {time.perf_counter() - started:.0f} s")
    return {"reference": REAL_REFERENCE, "target": "tools.corpus.utterance.animate on the aligned phones, style of "
            f"'{model.default_style}'", "clips": len(clips), "rejected": rejected, "takes_per_clip": takes,
            "steps": steps, "eta": eta, "audio_seconds": round(sum(u.samples.shape[0] for u in clips) / 16000, 2),
            "counts": {"bilabials": sum(label in BILABIALS for label in labels),
                       "open_vowels": sum(label in OPEN_VOWELS for label in labels),
                       "open_vowels_without_AH": sum(label in OPEN_VOWELS - {"AH"} for label in labels)},
            "results": results, "per_clip": per_clip,
            "missed_bilabials": {name: missed_bilabials(aperture, recordings, predictions[name], takes)
                                 for name in ("model_s1.0", "model_s1.0_transcript")}}


def print_real_speech_table(r: dict) -> None:
    print(f"real speech: {r['clips']} recordings ({r.get('audio_seconds', 0)} s), {r.get('takes_per_clip')} takes each; "
          f"{r['reference']}")
    for item in r["rejected"]:
        print(f"  not aligned: {item['audio']}: {item['message']}")
    if not r["results"]:
        return
    c = r["counts"]
    print(f"  {c['bilabials']} bilabials, {c['open_vowels']} open vowels ({c['open_vowels_without_AH']} without AH, "
          "which also spells every schwa)")
    print(f"{'predictor':<24}{'closure share':>15}{'pooled':>8}{'open share':>12}{'open w/o AH':>13}{'lip DTW mm':>12}")
    for name, s in r["results"].items():
        print(f"{name:<24}{s['bilabial_closure_share']:>15.3f}{s['bilabial_closure_share_pooled']:>8.3f}"
              f"{s['open_vowel_share']:>12.3f}{s['open_vowel_share_without_AH']:>13.3f}{s['lip_dtw_mm']:>12.3f}")
    print("  (shares are means over clips, as tools.quality computes them; 'pooled' counts every bilabial once)")
    for name, missed in r["missed_bilabials"].items():
        words = ", ".join(f"{m['word']}/{m['phone']} {m['closed_share']:.1f}" for m in missed) or "none"
        print(f"  bilabials left open by {name} (share of takes closed): {words}")


def print_report(q: dict) -> None:
    h = q.get("held_out")
    if h:
        print(f"held-out synthetic split: {h['clips']} clips x {h['takes_per_clip']} takes ({', '.join(h['voices'])}), "
              f"s = {h['guidance']}, {h['steps']} steps, transcript settings {h['transcript_settings']}")
        print(f"{'aperture':<15}{'predictor':<22}{'closure share':>15}{'open share':>12}{'lip DTW mm':>12}")
        for kind, rows in h["results"].items():
            for name, r in rows.items():
                print(f"{kind:<15}{name:<22}{r['bilabial_closure_share']:>15.3f}{r['open_vowel_share']:>12.3f}"
                      f"{r['lip_dtw_mm']:>12.3f}")
        a = h["alignment"]
        print(f"alignment: {a['aligned']}/{a['utterances']} aligned, median |onset error| "
              f"{a['median_abs_onset_error_ms']:.1f} ms (signed {a['median_signed_onset_error_ms']:+.1f} ms, "
              f"p90 {a['p90_abs_onset_error_ms']:.1f} ms) over {a['phones']} phones, {a['realtime_factor']:.0f}x real time")
        for message, count in h["messages"].items():
            print(f"  {count} x {message}")
    if q.get("timing_per_voice"):
        print(f"{'voice':<28}{'aligned':>9}{'phones':>8}{'median |err| ms':>17}{'signed ms':>11}{'<=20 ms':>9}")
        for voice, a in q["timing_per_voice"].items():
            print(f"{voice:<28}{a['aligned']:>4}/{a['utterances']:<4}{a['phones']:>8}{a['median_abs_onset_error_ms']:>17.1f}"
                  f"{a['median_signed_onset_error_ms']:>+11.1f}{a['share_within_20ms']:>9.2f}")
    if q.get("real_speech_quality"):
        print_real_speech_table(q["real_speech_quality"])
    r = q.get("real_speech")
    if r:
        print(f"real speech: {r['recordings']} recordings, own transcript accepted {r['own_transcript_accepted']:.2f}, "
              f"other recordings' transcripts rejected {r['other_transcript_rejected']:.2f}")
        for message, count in r["rejection_messages"].items():
            print(f"  {count} x {message}")
        for item in r["accepted_other_transcripts"]:
            print(f"  accepted for {item['audio']}: '{item['text']}' (score {item['score_per_frame']}/frame)")
        print(f"  unrelated sentence '{r['unrelated_sentence']}' rejected for {r['unrelated_rejected']:.2f} of them: "
              + " / ".join(r["unrelated_messages"]))
    elif "real_speech" in q:
        print("real speech: none measured (no recordings with known text were given)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=ROOT / "assets" / "models" / "default")
    p.add_argument("--corpus", type=Path, default=ROOT / "data" / "corpus")
    p.add_argument("--clips", type=int, default=60, help="held-out clips to generate (0: skip generation)")
    p.add_argument("--steps", type=int, default=None, help="sampler steps (default: the model card's)")
    p.add_argument("--guidance", type=float, default=0.5)
    p.add_argument("--takes", type=int, default=3, help="takes per clip with and without the transcript")
    p.add_argument("--span", type=float, default=None, help="pinned span in seconds (default: TranscriptSettings')")
    p.add_argument("--strength", type=float, default=1.0)
    p.add_argument("--rounding", action="store_true")
    p.add_argument("--timing-per-voice", type=int, default=8, help="utterances per voice for the timing table (0: skip)")
    p.add_argument("--real-speech", type=Path, default=None,
                   help="TSV of real recordings: audio path <TAB> transcript (make real-speech writes "
                        "data/real_speech/manifest.tsv)")
    p.add_argument("--real-takes", type=int, default=5, help="takes (seeds) per real recording and predictor")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "transcript_quality.json")
    args = p.parse_args(argv)
    q: dict = {"model": str(args.model), "corpus": str(args.corpus)}
    if args.clips:
        from engine.generation.settings import card_sampler

        steps = args.steps or card_sampler(json.loads((args.model / "card.json").read_text()))["steps"]
        from engine.speech.transcript_constraints import TranscriptSettings

        transcript = TranscriptSettings(strength=args.strength, rounding=args.rounding,
                                        **({"span_s": args.span} if args.span else {}))
        q["held_out"] = held_out(args.model, args.corpus, args.clips, steps, args.guidance, args.takes, transcript)
    if args.timing_per_voice:
        q["timing_per_voice"] = timing_per_voice(args.corpus, args.timing_per_voice)
    q["real_speech"] = real_speech(args.real_speech) if args.real_speech else None
    if args.real_speech:
        q["real_speech_quality"] = real_speech_quality(args.model, args.real_speech, args.real_takes, args.steps)
    print_report(q)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(q, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
