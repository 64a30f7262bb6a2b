"""Check a built corpus: do the targets close on bilabials, open on open vowels, and line up
with the audio?  Prints per-engine figures; with matplotlib installed, --plot writes PNGs.

    .venv/bin/python -m tools.corpus.verify data/corpus [--limit 300] [--plot out/corpus_plots]

Timing: where a vowel meets a voiceless stop, the level must drop near the labelled
boundary (vowel_to_stop_gap_offset_ms: quartiles of audio drop minus label time).

Measured on the target's lip aperture proxy (engine.speech.phonemes.lip_aperture_proxy), with the
shares defined as in the default-model issue: a P/B/M phone counts as closed when the aperture
falls below 15 % of the clip's 95th-percentile aperture during it; an open vowel counts as
open when the aperture rises above 40 % of it.
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from engine.speech.phonemes import BILABIALS, OPEN_VOWELS, SILENCE, VOWELS, lip_aperture_proxy

from . import prosody


def phone_frames(start: float, end: float, fps: float, n_frames: int) -> np.ndarray:
    """Frames whose time lies in [start, end); the nearest frame when none does."""
    frames = np.arange(int(np.ceil(start * fps)), int(np.ceil(end * fps)))
    frames = frames[(frames >= 0) & (frames < n_frames)]
    if frames.size == 0:
        frames = np.array([min(n_frames - 1, int(round(0.5 * (start + end) * fps)))])
    return frames


def stop_gap_offsets(labels, starts, ends, audio: np.ndarray, sr: int) -> list[float]:
    """Timing check against the audio: for each vowel followed by a voiceless stop, the time
    from the labelled vowel end to where the level drops 20 dB below the vowel's median."""
    hop_s = 0.005
    hop = int(sr * hop_s)
    n = len(audio) // hop
    level = 10 * np.log10(np.mean(audio[: n * hop].reshape(n, hop).astype(np.float64) ** 2, axis=1) + 1e-10)
    offsets = []
    for i in range(len(labels) - 1):
        if labels[i] not in VOWELS or labels[i + 1] not in ("P", "T", "K"):
            continue
        mid, end = int(0.5 * (starts[i] + ends[i]) / hop_s), int(ends[i] / hop_s)
        if end - mid < 2 or end + 30 >= n:
            continue
        vowel_level = np.median(level[mid:end])
        below = np.nonzero(level[mid: end + 30] < vowel_level - 20)[0]
        if below.size:
            offsets.append((mid + below[0]) * hop_s - ends[i])
    return offsets


def utterance_stats(data) -> dict:
    fps = float(data["fps"])
    face = data["face"]
    aperture = lip_aperture_proxy(face, tuple(data["face_channels"]))
    p95 = np.percentile(aperture, 95)
    audio = data["audio"].astype(np.float32) / 32768.0
    sr = int(data["sample_rate"])
    level = prosody.loudness_db(audio, sr, fps, len(face))
    level = level - np.percentile(level, 95)
    closed, opened, closure_levels, vowel_levels = [], [], [], []
    labels, starts, ends = data["phone_labels"], data["phone_starts"], data["phone_ends"]
    for label, start, end in zip(labels, starts, ends):
        frames = phone_frames(start, end, fps, len(face))
        if label in BILABIALS:
            is_closed = aperture[frames].min() < 0.15 * p95
            closed.append(is_closed)
            if label != "M" and is_closed:
                closure_levels.append(level[frames[aperture[frames] < 0.15 * p95]].mean())
        elif label in OPEN_VOWELS:
            opened.append(aperture[frames].max() > 0.4 * p95)
            vowel_levels.append(level[frames].mean())
    speech = [s for label, s in zip(labels, starts) if label != SILENCE]
    loud_frames = np.nonzero(level > -25.0)[0]
    onset_offset = (loud_frames[0] / fps - speech[0]) if speech and loud_frames.size else np.nan
    meta = json.loads(str(data["meta_json"]))
    gaps = stop_gap_offsets(labels, starts, ends, audio, sr)
    return {
        "stop_gap_offsets": gaps,
        "engine": meta["engine"], "voice": str(data["voice"]), "duration": len(audio) / sr,
        "closed": closed, "opened": opened, "closure_level": closure_levels,
        "vowel_level": vowel_levels, "onset_offset": onset_offset,
        "blinks": int(np.sum(np.diff((face[:, list(data["face_channels"]).index("eyeBlink_L")] > 0.5).astype(int)) == 1)),
        "head_deg": np.rad2deg(data["head"]),
        "aperture_p95": p95,
    }


def summarise(stats: list[dict]) -> dict:
    groups = defaultdict(list)
    for s in stats:
        groups[s["engine"]].append(s)
        groups["all"].append(s)
    table = {}
    for name, items in sorted(groups.items()):
        closed = np.concatenate([s["closed"] for s in items]) if items else np.array([])
        opened = np.concatenate([s["opened"] for s in items])
        closure_level = np.concatenate([s["closure_level"] for s in items])
        vowel_level = np.concatenate([s["vowel_level"] for s in items])
        minutes = sum(s["duration"] for s in items) / 60
        head = np.concatenate([s["head_deg"] for s in items])
        table[name] = {
            "utterances": len(items),
            "bilabial_closure_share": round(float(closed.mean()), 4),
            "open_vowel_share": round(float(opened.mean()), 4),
            "pb_closure_level_db": round(float(np.median(closure_level)), 1),
            "open_vowel_level_db": round(float(np.median(vowel_level)), 1),
            "onset_offset_ms_median": round(1000 * float(np.nanmedian([s["onset_offset"] for s in items])), 1),
            "vowel_to_stop_gap_offset_ms": [round(1000 * float(q), 1) for q in np.percentile(
                np.concatenate([s["stop_gap_offsets"] for s in items]), [25, 50, 75])],
            "blinks_per_minute": round(sum(s["blinks"] for s in items) / minutes, 1),
            "head_std_deg": [round(float(v), 2) for v in head.std(axis=0)],
            "head_max_abs_deg": round(float(np.abs(head).max()), 2),
            "aperture_p95_mm": round(float(np.median([s["aperture_p95"] for s in items])), 2),
        }
    return table


def plot_utterance(data, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fps = float(data["fps"])
    face = data["face"]
    names = list(data["face_channels"])
    t = np.arange(len(face)) / fps
    audio = data["audio"].astype(np.float32) / 32768.0
    sr = int(data["sample_rate"])
    fig, axes = plt.subplots(4, 1, figsize=(14, 9), sharex=True)
    axes[0].plot(np.arange(len(audio)) / sr, audio, lw=0.3, color="gray")
    axes[0].set_title(f"{data['voice']}: {data['text']}")
    aperture = lip_aperture_proxy(face, tuple(names))
    axes[1].plot(t, aperture, label="aperture proxy (mm)", color="k")
    for label, start, end in zip(data["phone_labels"], data["phone_starts"], data["phone_ends"]):
        color = "tab:red" if label in BILABIALS else "tab:green" if label in OPEN_VOWELS else None
        if color:
            axes[1].axvspan(start, end, color=color, alpha=0.2)
        axes[1].text(0.5 * (start + end), aperture.max() * 1.02, label, fontsize=6, ha="center")
    axes[1].legend(loc="upper right")
    for name in ("jawOpen", "mouthClose", "mouthPress_L", "mouthFunnel", "mouthPucker", "mouthSmile_L", "mouthRollLower"):
        axes[2].plot(t, face[:, names.index(name)], label=name)
    for name in ("eyeBlink_L", "browInnerUp", "browDown_L"):
        axes[2].plot(t, face[:, names.index(name)], "--", label=name)
    axes[2].legend(loc="upper right", fontsize=7, ncol=2)
    head = np.rad2deg(data["head"])
    for i, name in enumerate(("pitch", "yaw", "roll")):
        axes[3].plot(t, head[:, i], label=f"head {name} (deg)")
    axes[3].legend(loc="upper right", fontsize=7)
    axes[3].set_xlabel("s")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.corpus.verify")
    parser.add_argument("corpus", type=Path)
    parser.add_argument("--limit", type=int, default=0, help="check only the first N utterances")
    parser.add_argument("--plot", type=Path, help="write PNGs of a few utterances here")
    args = parser.parse_args(argv)
    files = sorted(args.corpus.glob("*.npz"))
    if args.limit:
        files = files[: args.limit]
    stats = []
    for path in files:
        with np.load(path) as data:
            stats.append(utterance_stats(data))
    print(json.dumps(summarise(stats), indent=1))
    if args.plot:
        args.plot.mkdir(parents=True, exist_ok=True)
        by_engine = {}
        for path in files:
            engine = path.stem.split("_", 1)[1].split("-")[0]
            by_engine.setdefault(engine, path)
        for engine, path in by_engine.items():
            with np.load(path) as data:
                plot_utterance(data, args.plot / f"{path.stem}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
