"""What a transcript buys: lip sync with and without it, and how exactly the aligner times phones.

    .venv/bin/python -m tools.transcript_quality [--model DIR] [--corpus data/corpus] [--clips 60]
        [--takes 3] [--span S] [--strength X] [--rounding] [--timing-per-voice 8]
        [--real-speech LIST.tsv] [--json out/transcript_quality.json]

1. Held-out synthetic split (the quality table's clips; their transcripts are the corpus 'text'):
   bilabial-closure share, open-vowel share and lip DTW (mm; on the demo head and with the
   channel proxy of engine.phonemes) of K takes per clip generated from the audio alone and with
   the transcript's lip constraints (same seeds), plus
   the aligner's phone-onset error against the corpus's exact phone timings.
2. Alignment timing per voice on the other splits (every synthetic voice of the corpus), cheap.
3. Real speech, when a list of recordings with known text is given (lines: audio path, a tab,
   the transcript): whether the aligner accepts each recording's own transcript and rejects the
   others' (no reference timings exist for these, so no timing error is reported).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from engine.phonemes import SILENCE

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

    from engine.alignment import shared_aligner
    from engine.checkpoint import load_model
    from engine.datasets import load_split
    from engine.phonemes import lip_aperture_proxy
    from engine.pipeline import GenerationJob, GenerationRequest, run
    from engine.sampling import SampleSettings
    from engine.transcript_constraints import transcript_constraints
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
    from engine.alignment import AlignmentError, shared_aligner
    from engine.datasets import load_split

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


def real_speech(list_file: Path) -> dict:
    """Own transcript accepted? Every other recording's transcript rejected?"""
    from engine.alignment import AlignmentError, shared_aligner
    from engine.audio import load_audio

    rows = [line.split("\t", 1) for line in list_file.read_text().splitlines() if "\t" in line]
    recordings = [(Path(path), text.strip(), load_audio(path)) for path, text in rows]
    aligner = shared_aligner()
    own, wrong, details = [], [], []
    for path, text, samples in recordings:
        for other_path, other_text, _ in recordings:
            try:
                score = aligner.align(samples, other_text).score_per_frame
            except AlignmentError:
                score = None
            (own if other_path == path else wrong).append(score is not None)
            if other_path == path:
                details.append({"audio": str(path), "text": text, "score_per_frame": score})
    return {"recordings": len(recordings), "own_transcript_accepted": float(np.mean(own)) if own else float("nan"),
            "other_transcript_rejected": float(1 - np.mean(wrong)) if wrong else float("nan"),
            "details": details}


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
    r = q.get("real_speech")
    if r:
        print(f"real speech: {r['recordings']} recordings, own transcript accepted {r['own_transcript_accepted']:.2f}, "
              f"other recordings' transcripts rejected {r['other_transcript_rejected']:.2f}")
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
    p.add_argument("--real-speech", type=Path, default=None, help="TSV of real recordings: audio path <TAB> transcript")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "transcript_quality.json")
    args = p.parse_args(argv)
    q: dict = {"model": str(args.model), "corpus": str(args.corpus)}
    if args.clips:
        from engine.sampling import DEFAULT_STEPS

        card = json.loads((args.model / "card.json").read_text())
        steps = args.steps or card.get("sampler", {}).get("steps", DEFAULT_STEPS)
        from engine.transcript_constraints import TranscriptSettings

        transcript = TranscriptSettings(strength=args.strength, rounding=args.rounding,
                                        **({"span_s": args.span} if args.span else {}))
        q["held_out"] = held_out(args.model, args.corpus, args.clips, steps, args.guidance, args.takes, transcript)
    if args.timing_per_voice:
        q["timing_per_voice"] = timing_per_voice(args.corpus, args.timing_per_voice)
    q["real_speech"] = real_speech(args.real_speech) if args.real_speech else None
    print_report(q)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(q, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
