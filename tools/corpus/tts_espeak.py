"""espeak-ng through libespeak-ng.so.1 (ctypes): audio plus phoneme events, in-process.

Event times match the audio (checked against the digital silence of stop closures), but
espeak reports a plosive at its burst and leaves the closure silence in the previous phone.
flite and festival count the closure as part of the stop, and the targets expect that, so
each stop's start is moved back to the start of its closure gap (found in the audio), or by a
typical closure length where no gap shows (voiced stops keep a voicing bar).
"""
from __future__ import annotations

import ctypes

import numpy as np

from engine.speech.phonemes import AFFRICATES, PLOSIVES, SILENCE, espeak_to_arpabet

from .synthesis import Phone, Synthesis, close_to_duration, split_phone, tidy_phones

_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_PHONEME_EVENTS = 0x0001
_EVENT_LIST_TERMINATED = 0
_EVENT_PHONEME = 7
_CHARS_UTF8 = 1
_RATE, _PITCH = 1, 3
_TYPICAL_CLOSURE_S = 0.05


class _Event(ctypes.Structure):
    _fields_ = [
        ("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
        ("text_position", ctypes.c_int), ("length", ctypes.c_int),
        ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
        ("user_data", ctypes.c_void_p), ("id", ctypes.c_char * 8),
    ]


_Callback = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_Event))


class EspeakEngine:
    """One per process: libespeak-ng keeps global state."""

    def __init__(self):
        self._lib = ctypes.CDLL("libespeak-ng.so.1")
        self.sample_rate = self._lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None,
                                                       _INITIALIZE_PHONEME_EVENTS)
        if self.sample_rate <= 0:
            raise RuntimeError("espeak-ng failed to initialise")
        self._chunks: list[np.ndarray] = []
        self._events: list[tuple[str, int]] = []  # (mnemonic, sample position)
        self._callback = _Callback(self._on_audio)  # keep a reference: C holds the pointer
        self._lib.espeak_SetSynthCallback(self._callback)

    def _on_audio(self, wav, n_samples, events) -> int:
        if n_samples > 0:
            self._chunks.append(np.ctypeslib.as_array(wav, (n_samples,)).copy())
        i = 0
        while events[i].type != _EVENT_LIST_TERMINATED:
            if events[i].type == _EVENT_PHONEME:
                self._events.append((events[i].id.decode("ascii", "replace"), events[i].sample))
            i += 1
        return 0

    def synthesize(self, text: str, voice: str, words_per_minute: int, pitch: int) -> Synthesis:
        self._chunks, self._events = [], []
        if self._lib.espeak_SetVoiceByName(voice.encode()) != 0:
            raise RuntimeError(f"espeak-ng has no voice {voice!r}")
        self._lib.espeak_SetParameter(_RATE, int(words_per_minute), 0)
        self._lib.espeak_SetParameter(_PITCH, int(pitch), 0)
        data = text.encode("utf-8")
        self._lib.espeak_Synth(data, len(data) + 1, 0, 1, 0, _CHARS_UTF8, None, None)
        self._lib.espeak_Synchronize()
        audio = (np.concatenate(self._chunks) if self._chunks else np.zeros(1, np.int16))
        audio = audio.astype(np.float32) / 32768.0
        phones = events_to_phones(self._events, len(audio), self.sample_rate)
        phones = move_stops_to_closure_start(phones, audio, self.sample_rate)
        return Synthesis(audio, self.sample_rate, close_to_duration(phones, len(audio) / self.sample_rate))


def events_to_phones(events: list[tuple[str, int]], n_samples: int, sr: int) -> list[Phone]:
    """Phoneme events mark starts; a phone ends where the next one starts."""
    phones: list[Phone] = []
    for (mnemonic, sample), next_event in zip(events, events[1:] + [("", n_samples)]):
        start, end = sample / sr, max(next_event[1], sample) / sr
        labels = espeak_to_arpabet(mnemonic)
        if not labels:  # a modifier: its time belongs to the phone before it
            if phones:
                phones[-1].end = end
            continue
        phones.extend(split_phone(labels, start, end))
    return tidy_phones(phones)


def _level_db(audio: np.ndarray, sr: int, hop_s: float) -> np.ndarray:
    hop = max(1, int(sr * hop_s))
    n = len(audio) // hop
    frames = audio[: n * hop].reshape(n, hop)
    return 10 * np.log10(np.mean(frames**2, axis=1) + 1e-12)


def move_stops_to_closure_start(phones: list[Phone], audio: np.ndarray, sr: int) -> list[Phone]:
    hop_s = 0.005
    level = _level_db(audio, sr, hop_s)
    silent = level < (np.percentile(level, 95) - 45)
    out = [Phone(p.label, p.start, p.end) for p in phones]
    for i in range(1, len(out)):
        stop, prev = out[i], out[i - 1]
        if stop.label not in PLOSIVES | AFFRICATES or prev.label == SILENCE:
            continue
        frame = int(stop.start / hop_s) - 1
        gap_start = frame
        while gap_start > 0 and gap_start < len(silent) and silent[gap_start]:
            gap_start -= 1
        gap_s = (frame - gap_start) * hop_s
        closure = gap_s if gap_s >= 0.015 else _TYPICAL_CLOSURE_S
        # never take more than 60 % of the previous phone
        new_start = max(stop.start - closure, prev.start + 0.4 * (prev.end - prev.start))
        prev.end = stop.start = new_start
    return out
