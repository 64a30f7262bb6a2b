"""Build the synthetic speech-animation corpus.

    .venv/bin/python -m tools.corpus.build --out data/corpus --utterances 3000 [--workers 2] [--small]

Deterministic in --seed: utterance k of a 3000-utterance build is utterance k of a 1500 one,
so a build can be extended, and it is resumable (utterances already written are skipped).
Writes one <index>_<voice>.npz per utterance and manifest.json (see tools/corpus/README.md).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from engine.core.channels import ARKIT_SPEECH_CHANNELS, HEAD_CHANNELS

from . import sentences as sentence_source
from .audio_fx import pad_with_silence, tempo_and_pitch, to_corpus_audio
from .install import ensure_piper_installed, ensure_tts_installed
from .synthesis import Synthesis
from .utterance import FPS, FORMAT_VERSION, animate, record_arrays
from .voices import VOICES, SpeakerStyle, Voice, speaker_style, voice_by_id

HELDOUT_SENTENCE_FRACTION = 0.10
# Utterance k is held out when k % 20 is one of these: 5 % test (held-out voice and
# sentences), 5 % val (training voices, held-out sentences).
_TEST_SLOTS, _VAL_SLOTS, _SPLIT_PERIOD = (7,), (17,), 20
CHUNK_SIZE = 12
LEAD_SILENCE_S, TRAIL_SILENCE_S = (0.1, 0.4), (0.2, 0.5)
SMALL_UTTERANCES = 40


@dataclass(frozen=True)
class PlanItem:
    index: int
    split: str  # train | val | test
    voice_id: str
    sentence_index: int
    text: str
    tempo: float  # sox tempo factor (1 = unchanged); espeak uses words_per_minute instead
    cents: float  # sox pitch shift
    words_per_minute: int  # espeak only
    espeak_pitch: int  # espeak only, 0-99
    seed: int

    @property
    def file_name(self) -> str:
        return f"{self.index:05d}_{self.voice_id.replace('/', '-').replace('+', '_')}.npz"


def corpus_sentences(seed: int, n_generated: int) -> tuple[list[str], list[int], list[int]]:
    pool = sentence_source.sentence_pool(n_generated, seed)
    train, heldout = sentence_source.split_sentences(pool, HELDOUT_SENTENCE_FRACTION, seed)
    return pool, train, heldout


def make_plan(n_utterances: int, seed: int, pool: list[str], train_sentences: list[int],
              heldout_sentences: list[int], voices: list[Voice]) -> list[PlanItem]:
    train_voices = [v for v in voices if not v.heldout]
    test_voices = [v for v in voices if v.heldout]
    weights = np.array([v.weight for v in train_voices])
    weights = weights / weights.sum()
    orders = {}
    for name, indices in (("train", train_sentences), ("heldout", heldout_sentences)):
        order = list(indices)
        random.Random(seed + 2 + len(name)).shuffle(order)
        orders[name] = order
    used = {"train": 0, "heldout": 0}
    plan = []
    for k in range(n_utterances):
        rng = np.random.default_rng([seed, k])
        slot = k % _SPLIT_PERIOD
        split = "test" if slot in _TEST_SLOTS else "val" if slot in _VAL_SLOTS else "train"
        if split == "test":
            voice = test_voices[int(rng.integers(len(test_voices)))]
        else:
            voice = train_voices[int(rng.choice(len(train_voices), p=weights))]
        pool_name = "train" if split == "train" else "heldout"
        order = orders[pool_name]
        sentence_index = order[used[pool_name] % len(order)]
        used[pool_name] += 1
        tempo = float(rng.uniform(0.8, 1.3)) if rng.random() < 0.6 else 1.0
        cents = float(rng.uniform(-350, 350)) if rng.random() < 0.5 else 0.0
        plan.append(PlanItem(
            index=k, split=split, voice_id=voice.id, sentence_index=sentence_index,
            text=pool[sentence_index], tempo=round(tempo, 3), cents=round(cents, 1),
            words_per_minute=int(rng.integers(120, 201)), espeak_pitch=int(rng.integers(25, 76)),
            seed=int(rng.integers(2**31)),
        ))
    return plan


_espeak_engine = None


def _espeak():
    global _espeak_engine  # one per worker process: libespeak-ng has global state
    if _espeak_engine is None:
        from .tts_espeak import EspeakEngine
        _espeak_engine = EspeakEngine()
    return _espeak_engine


def synthesize_items(voice: Voice, items: list[PlanItem]) -> list[Synthesis]:
    """Raw synthesis (engine sample rate) with speed and pitch variation applied."""
    if voice.engine == "flite":
        from .tts_flite import synthesize_flite
        raw = [synthesize_flite(item.text, voice.name) for item in items]
    elif voice.engine == "festival":
        from .tts_festival import synthesize_festival
        raw = synthesize_festival([item.text for item in items], voice.name)
    elif voice.engine == "espeak":
        return [_espeak().synthesize(item.text, voice.name, item.words_per_minute, item.espeak_pitch)
                for item in items]
    elif voice.engine == "piper":
        from .tts_piper import synthesize_piper
        return [synthesize_piper(item.text, voice.name, length_scale=1.0 / item.tempo) for item in items]
    else:
        raise ValueError(f"unknown engine {voice.engine}")
    return [tempo_and_pitch(s, item.tempo, item.cents) for s, item in zip(raw, items)]


def process_chunk(job: tuple[str, str, int, list[PlanItem]]) -> list[dict]:
    """Synthesise, animate and write the utterances of one voice; returns their metadata."""
    out_dir, voice_id, seed, items = job
    voice = voice_by_id(voice_id)
    style = speaker_style(voice_id, seed)
    try:
        syntheses = synthesize_items(voice, items)
    except Exception:  # find the utterance that failed: synthesise one by one
        syntheses = [None] * len(items)
    written = []
    for item, synthesis in zip(items, syntheses):
        try:
            written.append(make_utterance(out_dir, voice, style, item, synthesis))
        except Exception as error:  # one bad utterance must not stop a long build
            print(f"corpus: {item.file_name} failed: {error!r}", file=sys.stderr, flush=True)
    return written


def make_utterance(out_dir: str, voice: Voice, style: SpeakerStyle, item: PlanItem,
                   synthesis: Synthesis | None) -> dict:
    """Finish one utterance (level, padding, targets) and write its .npz atomically."""
    if synthesis is None:
        synthesis = synthesize_items(voice, [item])[0]
    rng = np.random.default_rng(item.seed)
    synthesis = to_corpus_audio(synthesis, level_dbfs=float(rng.uniform(-26, -18)))
    synthesis = pad_with_silence(synthesis, float(rng.uniform(*LEAD_SILENCE_S)),
                                 float(rng.uniform(*TRAIL_SILENCE_S)))
    face, head = animate(synthesis, item.text, style, rng)
    meta = {**asdict(item), "engine": voice.engine, "duration_s": round(synthesis.duration, 4),
            "n_frames": int(face.shape[0]), "file": item.file_name}
    arrays = record_arrays(synthesis, face, head, item.text, voice.id, item.split, style, meta)
    path = Path(out_dir) / item.file_name
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)  # a killed build never leaves a half-written utterance behind
    return meta


def chunk_jobs(out_dir: Path, seed: int, pending: list[PlanItem]) -> list[tuple]:
    by_voice: dict[str, list[PlanItem]] = {}
    for item in pending:
        by_voice.setdefault(item.voice_id, []).append(item)
    jobs = []
    for voice_id, items in by_voice.items():
        for i in range(0, len(items), CHUNK_SIZE):
            jobs.append((str(out_dir), voice_id, seed, items[i: i + CHUNK_SIZE]))
    # interleave voices so an interrupted build still has a balanced corpus
    jobs.sort(key=lambda job: job[3][0].index)
    return jobs


def read_meta(path: Path) -> dict:
    with np.load(path) as data:
        return json.loads(str(data["meta_json"]))


def write_manifest(out_dir: Path, plan: list[PlanItem], voices: list[Voice], seed: int,
                   settings: dict, pool: list[str], heldout_sentences: list[int],
                   build_seconds: float) -> dict:
    metas = [read_meta(out_dir / item.file_name) for item in plan if (out_dir / item.file_name).exists()]
    splits = {name: sorted(m["file"] for m in metas if m["split"] == name) for name in ("train", "val", "test")}
    hours = {name: round(sum(m["duration_s"] for m in metas if m["split"] == name) / 3600, 4)
             for name in splits}
    voice_info = {}
    for voice in voices:
        mine = [m for m in metas if m["voice_id"] == voice.id]
        voice_info[voice.id] = {
            "engine": voice.engine, "name": voice.name, "heldout": voice.heldout,
            "utterances": len(mine), "hours": round(sum(m["duration_s"] for m in mine) / 3600, 4),
            "style": speaker_style(voice.id, seed).to_json(),
        }
    n_harvard = len(sentence_source.harvard_sentences())
    manifest = {
        "format_version": FORMAT_VERSION,
        "fps": FPS,
        "sample_rate": 16000,
        "face_channels": list(ARKIT_SPEECH_CHANNELS),
        "head_channels": list(HEAD_CHANNELS),
        "head_convention": "neck axis-angle in radians: [0] pitch (nod, + = chin down), [1] yaw, [2] roll",
        "frame_time": "frame i shows time i / fps; T = round(audio_seconds * fps)",
        "seed": seed,
        "settings": settings,
        "counts": {"total": len(metas), **{k: len(v) for k, v in splits.items()}},
        "hours": {"total": round(sum(hours.values()), 4), **hours},
        "voices": voice_info,
        "heldout_voices": [v.id for v in voices if v.heldout],
        "sentences": {
            "total": len(pool), "harvard": n_harvard, "generated": len(pool) - n_harvard,
            "heldout_fraction": HELDOUT_SENTENCE_FRACTION,
            "heldout": [pool[i] for i in heldout_sentences],
        },
        "splits": splits,
        "split_rules": "train: training voices x training sentences; val: training voices x "
                       "held-out sentences; test: held-out voices x held-out sentences",
        "build_seconds": round(build_seconds, 1),
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="python -m tools.corpus.build", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("data/corpus"))
    parser.add_argument("--utterances", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1234)
    parser.add_argument("--generated-sentences", type=int, default=2500)
    parser.add_argument("--small", action="store_true", help=f"{SMALL_UTTERANCES} utterances, for CI and tests")
    parser.add_argument("--no-piper", action="store_true", help="leave out the Piper voice (changes the plan)")
    parser.add_argument("--no-install", action="store_true", help="do not apt-get missing TTS packages")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    n_utterances = SMALL_UTTERANCES if args.small else args.utterances
    use_piper = not args.no_piper
    if not args.no_install:
        ensure_tts_installed()
        if use_piper:
            ensure_piper_installed()
    voices = [v for v in VOICES if v.engine != "piper" or use_piper]
    pool, train_sentences, heldout_sentences = corpus_sentences(args.seed, args.generated_sentences)
    plan = make_plan(n_utterances, args.seed, pool, train_sentences, heldout_sentences, voices)
    args.out.mkdir(parents=True, exist_ok=True)
    pending = [item for item in plan if not (args.out / item.file_name).exists()]
    print(f"corpus: {len(plan)} utterances planned, {len(plan) - len(pending)} already written, "
          f"{len(pending)} to make with {args.workers} worker(s)", flush=True)
    started = time.time()
    jobs = chunk_jobs(args.out, args.seed, pending)
    done = 0
    if args.workers <= 1:
        results = map(process_chunk, jobs)
        for metas in results:
            done += len(metas)
            print(f"corpus: {done}/{len(pending)} in {time.time() - started:.0f} s", flush=True)
    else:
        ctx = multiprocessing.get_context("spawn")  # no fork: libespeak-ng state must not be shared
        with ctx.Pool(args.workers) as pool_of_workers:
            for metas in pool_of_workers.imap_unordered(process_chunk, jobs):
                done += len(metas)
                print(f"corpus: {done}/{len(pending)} in {time.time() - started:.0f} s", flush=True)
    settings = {
        "utterances": n_utterances, "generated_sentences": args.generated_sentences,
        "workers": args.workers, "piper": use_piper, "tempo_range": [0.8, 1.3],
        "tempo_share": 0.6, "pitch_cents_range": [-350, 350], "pitch_share": 0.5,
        "espeak_words_per_minute": [120, 200], "espeak_pitch": [25, 75],
        "level_dbfs_range": [-26, -18], "lead_silence_s": list(LEAD_SILENCE_S),
        "trail_silence_s": list(TRAIL_SILENCE_S),
    }
    previous = args.out / "manifest.json"
    previous_seconds = json.loads(previous.read_text()).get("build_seconds", 0.0) if previous.exists() else 0.0
    manifest = write_manifest(args.out, plan, voices, args.seed, settings, pool, heldout_sentences,
                              previous_seconds + time.time() - started)
    print(f"corpus: {manifest['counts']} utterances, {manifest['hours']['total']:.2f} h, "
          f"{time.time() - started:.0f} s this run", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
