"""Forced alignment of speech against its transcript: word and phone times in ARPAbet.

pocketsphinx (an optional dependency; its PyPI wheel ships the US-English acoustic model and
dictionary) aligns 16 kHz audio in two passes: a word-level pass over the transcript's word
sequence, then a phone-level pass restricted to that word path. One decoder per process is
reused, because loading the acoustic model costs more than aligning a sentence; its feature
front end starts afresh for every alignment, so none depends on the ones before it.

Nothing here may break a generation: `align_transcript` turns every failure (package missing,
no English words, a transcript that does not match the audio, decoder errors) into a message
and no alignment, and the caller generates from the audio alone. Words missing from the
dictionary get a pronunciation from `letter_to_sound` and are named in the message.
"""
from __future__ import annotations

import hashlib
import re
import threading
from dataclasses import dataclass

import numpy as np

from ..core.errors import UserError
from .audio import SAMPLE_RATE
from .letter_to_sound import latin_letter_share, letter_to_sound, transcript_words
from .phonemes import ARPABET_PHONES, SILENCE

FRAME_S = 0.01  # pocketsphinx's frame shift
# A boundary at decoder frame k lies between the centres of 25.6 ms windows k - 1 and k, a few ms
# after k * FRAME_S: phone onsets read as k * FRAME_S come out 3-8 ms early against flite,
# festival and Piper's exact timings (tools/transcript_quality.py measures it).
TIME_OFFSET_S = 0.005
# Wider beams are retries for the utterances whose path falls out of the default one.
BEAMS = (1e-48, 1e-80, 1e-120)
# Stretches of exact digital zeros (padded clips) break the decoder's features; a deterministic
# dither about 76 dB below full scale removes that without changing any real recording.
DITHER = 1.5e-4
# The path score per frame: pocketsphinx's scaled log-likelihood relative to the best senone of
# each frame, so it does not depend on loudness. Measured: matching transcripts -6 to -16 for
# flite, festival and Piper voices (also with noise at 20 dB SNR) and -7 to -12 for real read
# words, -10 to -47 for the robotic espeak-ng voices; another sentence of the same voice -26 to
# -65 (median -45).
MIN_SCORE_PER_FRAME = -30.0
# Silence and filler segments absorb whatever speech the transcript does not name, and they score
# well, so a short text on longer audio passes the score test ("five five" on "go somewhere and do
# something": -7.3 per frame). Frames within LOUD_DB of the clip's loud level (its 99th-percentile
# frame energy) are speech; at most MAX_SPEECH_IN_SILENCE of them may lie in silence. Measured on
# the true transcripts: 0 to 0.10 on 14 real recordings, 0 on the 60 held-out clips, 0 to 0.22 on
# 112 clips of 15 other synthetic voices; another recording's text or half of its own: up to 0.96.
LOUD_DB = 20.0
MAX_SPEECH_IN_SILENCE = 0.25
# More unknown words than this share means the text is probably not English.
MAX_GUESSED_SHARE = 0.5
# Every phone of pocketsphinx's 3-state models takes at least three frames.
MIN_FRAMES_PER_PHONE = 3
# The phone pass keeps every frame's states, so its memory grows with the square of the length
# (290 s in one piece: 1.7 GB, 27 s); longer clips are aligned in pieces of about 10-20 s.
CHUNK_FRAMES = 2000
_FRAME_BYTES = 2 * int(SAMPLE_RATE * FRAME_S)  # 16-bit samples per decoder frame


@dataclass(frozen=True)
class AlignedPhone:
    label: str  # ARPAbet (no stress digits); SIL for silence and noise
    start: float  # seconds from the start of the audio
    end: float


@dataclass(frozen=True)
class AlignedWord:
    word: str  # lowercase, as read from the transcript
    start: float
    end: float
    phones: tuple[AlignedPhone, ...]


@dataclass(frozen=True)
class Alignment:
    words: tuple[AlignedWord, ...]  # the spoken words, in order
    phones: tuple[AlignedPhone, ...]  # every segment in time order, silences included
    guessed: tuple[str, ...]  # words pronounced by the letter-to-sound fallback
    score_per_frame: float

    def phone_tuples(self) -> list[tuple[str, float, float]]:
        """(label, start s, end s) as engine.research.metrics and the corpus use them."""
        return [(p.label, p.start, p.end) for p in self.phones]


# Every message about a transcript that is not used ends the same way.
FALLBACK = ", so the takes come from the audio alone."


class AlignmentError(UserError):
    """The transcript cannot be aligned; str() says why, in one sentence."""


@dataclass(frozen=True)
class TranscriptAlignment:
    alignment: Alignment | None  # None: generate from the audio alone
    message: str  # one sentence for the user; empty when every word aligned as written


def _pcm16(samples: np.ndarray) -> bytes:
    samples = np.asarray(samples, np.float32)
    noise = np.random.default_rng(0).normal(0.0, DITHER, samples.shape).astype(np.float32)
    return (np.clip(samples + noise, -1.0, 1.0) * 32767.0).astype("<i2").tobytes()


def _phone_label(name: str) -> str:
    return name if name in ARPABET_PHONES else SILENCE


def _is_filler(word: str) -> bool:
    return word.startswith(("<", "[", "+"))


def _dictionary_word(name: str) -> str:
    return re.sub(r"\(\d+\)$", "", name)  # alternative pronunciations are spelled word(2)


class ForcedAligner:
    """Aligns audio against transcripts with one reused pocketsphinx decoder per beam."""

    def __init__(self):
        self._decoders: dict[float, object] = {}
        self._guessed: set[str] = set()  # words this aligner added to its dictionaries
        self._lock = threading.Lock()  # a decoder holds one utterance at a time
        # Regenerate Range aligns the same clip and text again and again: keep the last result.
        self._last: tuple[tuple, Alignment] | None = None

    def _decoder(self, beam: float):
        if beam not in self._decoders:
            from pocketsphinx import Decoder

            # The word beam widens with the beam (7e-29 is pocketsphinx's default).
            decoder = Decoder(samprate=SAMPLE_RATE, bestpath=False, loglevel="FATAL",
                              beam=beam, pbeam=beam, wbeam=min(7e-29, beam * 1e20))
            _add_words(decoder, sorted(self._guessed))
            self._decoders[beam] = decoder
        return self._decoders[beam]

    def _pronounce(self, words: list[str]) -> tuple[str, ...]:
        """Give unknown words letter-to-sound pronunciations; return the transcript's guessed words."""
        decoder = self._decoder(BEAMS[0])
        unique = list(dict.fromkeys(words))
        new = [w for w in unique if w not in self._guessed and decoder.lookup_word(w) is None]
        self._guessed.update(new)
        for d in self._decoders.values():
            _add_words(d, new)
        return tuple(w for w in unique if w in self._guessed)

    def align(self, samples: np.ndarray, transcript: str) -> Alignment:
        """Word and phone times of `transcript` spoken in `samples` (mono float32, 16 kHz).

        Raises AlignmentError when the text is not English or does not match the audio.
        """
        key = (hashlib.blake2b(np.ascontiguousarray(samples, np.float32).tobytes(), digest_size=16).digest(), transcript)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        alignment = self._align(samples, transcript)
        self._last = (key, alignment)
        return alignment

    def _align(self, samples: np.ndarray, transcript: str) -> Alignment:
        if latin_letter_share(transcript) < 0.8:
            raise AlignmentError("The transcript is not in the Latin alphabet, and only English can be aligned.")
        words = transcript_words(transcript)
        if not words:
            raise AlignmentError("The transcript has no words to align.")
        with self._lock:
            guessed = self._pronounce(words)
            if len(words) > 1 and len(guessed) > MAX_GUESSED_SHARE * len(words):
                raise AlignmentError(f"{len(guessed)} of the transcript's {len(words)} words are not in the English "
                                     "dictionary, so it is probably not English.")
            n_frames = len(samples) // int(SAMPLE_RATE * FRAME_S)
            n_phones = sum(len(self._pronunciation(w)) for w in words)
            if n_phones * MIN_FRAMES_PER_PHONE > n_frames:
                raise AlignmentError(f"The transcript has more words than {len(samples) / SAMPLE_RATE:.1f} s of "
                                     "audio can hold.")
            raw = _pcm16(samples)
            if n_frames <= CHUNK_FRAMES:
                segments = self._aligned_piece(raw, words, 0)
            else:
                segments = [seg for start, end, piece_words in self._pieces(raw, words)
                            for seg in self._aligned_piece(raw[start * _FRAME_BYTES:end * _FRAME_BYTES],
                                                           piece_words, start)]
        alignment = _to_alignment(segments, guessed, len(samples) / SAMPLE_RATE)
        if alignment.score_per_frame < MIN_SCORE_PER_FRAME:
            raise AlignmentError("The transcript does not match the audio well enough to trust its timings.")
        unmatched = speech_in_silence(samples, segments)
        if unmatched > MAX_SPEECH_IN_SILENCE:
            raise AlignmentError(f"The transcript accounts for only {100 * (1 - unmatched):.0f} % of the speech in the "
                                 "audio (words missing, or another recording's text).")
        return alignment

    def _pronunciation(self, word: str) -> list[str]:
        found = self._decoder(BEAMS[0]).lookup_word(word)
        return found.split() if found else list(letter_to_sound(word))

    def _aligned_piece(self, raw: bytes, words: list[str], first_frame: int) -> list:
        """Word and phone segments of `words` in `raw`, frames counted from `first_frame`."""
        for beam in BEAMS:
            segments = _two_pass(self._decoder(beam), raw, " ".join(words))
            if segments is not None:
                return [(name, start + first_frame, length, score, [(p, s + first_frame, d) for p, s, d in phones])
                        for name, start, length, score, phones in segments]
        raise AlignmentError("The transcript could not be aligned to the audio.")

    def _pieces(self, raw: bytes, words: list[str]) -> list[tuple[int, int, list[str]]]:
        """Long audio: (first frame, end frame, words) pieces cut in pauses that a word-level pass
        over the whole clip finds, so the memory-hungry phone pass only ever sees a piece."""
        for beam in BEAMS:
            decoder = self._decoder(beam)
            decoder.set_align_text(" ".join(words))
            _decode(decoder, raw)
            if decoder.hyp() is not None:
                break
        else:
            raise AlignmentError("The transcript could not be aligned to the audio.")
        pieces, start, piece_words = [], 0, []
        for seg in decoder.seg():
            if _is_filler(seg.word):
                if seg.end_frame + 1 - start >= CHUNK_FRAMES // 2 and piece_words:
                    cut = (seg.start_frame + seg.end_frame + 1) // 2  # the middle of the pause
                    pieces.append((start, cut, piece_words))
                    start, piece_words = cut, []
                continue
            if seg.start_frame - start >= CHUNK_FRAMES and piece_words:  # no pause for a long time
                pieces.append((start, seg.start_frame, piece_words))
                start, piece_words = seg.start_frame, []
            piece_words.append(_dictionary_word(seg.word))
        if piece_words:
            pieces.append((start, len(raw) // _FRAME_BYTES, piece_words))
        elif pieces:  # trailing silence joins the last piece
            pieces[-1] = (pieces[-1][0], len(raw) // _FRAME_BYTES, pieces[-1][2])
        return pieces


def speech_in_silence(samples: np.ndarray, segments) -> float:
    """Share of the clip's loud frames (see LOUD_DB) that the alignment gives to silence or fillers."""
    step = int(SAMPLE_RATE * FRAME_S)
    n = len(samples) // step
    if n == 0:
        return 0.0
    frames = np.asarray(samples[:n * step], np.float64).reshape(n, step)
    energy_db = 10.0 * np.log10(np.mean(frames * frames, axis=1) + 1e-10)
    loud = energy_db > np.percentile(energy_db, 99) - LOUD_DB
    silent = np.zeros(n, bool)
    for name, start, length, _score, _phones in segments:
        if _is_filler(name):
            silent[max(start, 0):start + length] = True
    return float(np.mean(silent[loud]))


def _two_pass(decoder, raw: bytes, text: str):
    """Word pass, then phone pass; None when no path survives the beam."""
    decoder.set_align_text(text)
    _decode(decoder, raw)
    if decoder.hyp() is None:
        return None
    decoder.set_alignment()
    _decode(decoder, raw, fresh=False)
    # Read the alignment only: hyp() after set_alignment() crashes pocketsphinx 5.1.1.
    return [(w.name, w.start, w.duration, w.score, [(p.name, p.start, p.duration) for p in w])
            for w in decoder.get_alignment()]


def _add_words(decoder, words: list[str]) -> None:
    # Rebuilding the search after each word is slow: only the last addition updates it.
    for i, word in enumerate(words):
        decoder.add_word(word, " ".join(letter_to_sound(word)), i == len(words) - 1)


def _decode(decoder, raw: bytes, fresh: bool = True) -> None:
    # The feature front end carries its noise estimate and cepstral mean over from the last
    # utterance (timings shifted by 10 ms and pauses appeared with what was aligned before): a
    # fresh one (0.02 ms; a fresh decoder costs 0.56 s) makes every alignment depend on its own
    # audio only. The phone pass keeps what the word pass learnt from the same audio (a fresh one
    # there times phones alike but put one more espeak clip of 120 below MIN_SCORE_PER_FRAME).
    if fresh:
        decoder.reinit_feat()
    decoder.start_utt()
    decoder.process_raw(raw, full_utt=True)
    decoder.end_utt()


def _to_alignment(segments, guessed: tuple[str, ...], audio_seconds: float) -> Alignment:
    def _seconds(frame: int) -> float:
        return 0.0 if frame <= 0 else round(min(audio_seconds, frame * FRAME_S + TIME_OFFSET_S), 4)

    words, phones = [], []
    total_score = total_frames = 0
    for name, start, length, score, word_phones in segments:
        total_score += score
        total_frames += length
        if _is_filler(name):
            phones.append(AlignedPhone(SILENCE, _seconds(start), _seconds(start + length)))
            continue
        own = tuple(AlignedPhone(_phone_label(p), _seconds(s), _seconds(s + d)) for p, s, d in word_phones)
        words.append(AlignedWord(_dictionary_word(name), _seconds(start), _seconds(start + length), own))
        phones.extend(own)
    return Alignment(tuple(words), tuple(phones), guessed, total_score / max(total_frames, 1))


_shared: ForcedAligner | None = None


def shared_aligner() -> ForcedAligner:
    """The process's aligner (its decoders load on first use)."""
    global _shared
    if _shared is None:
        _shared = ForcedAligner()
    return _shared


def pocketsphinx_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("pocketsphinx") is not None


def align_transcript(samples: np.ndarray, transcript: str | None, aligner: ForcedAligner | None = None
                     ) -> TranscriptAlignment:
    """Align when possible; otherwise no alignment and a message saying why (never raises)."""
    if not transcript or not transcript.strip():
        return TranscriptAlignment(None, "")
    if aligner is None and not pocketsphinx_available():
        return TranscriptAlignment(None, "The transcript needs the optional package pocketsphinx (Install "
                                         "Dependencies in the 3DiFACE preferences)" + FALLBACK)
    try:
        alignment = (aligner or shared_aligner()).align(samples, transcript)
    except AlignmentError as error:
        return TranscriptAlignment(None, str(error).rstrip(".") + FALLBACK)
    except (RuntimeError, ValueError, OSError) as error:  # the decoder's own failures
        return TranscriptAlignment(None, f"The aligner failed on the transcript ({error})" + FALLBACK)
    if alignment.guessed:
        return TranscriptAlignment(alignment, "Guessed the pronunciation of words not in the dictionary: "
                                              + ", ".join(alignment.guessed) + ".")
    return TranscriptAlignment(alignment, "")
