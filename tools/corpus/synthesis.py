"""What every TTS driver returns: audio and the ARPAbet phones with their times."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.speech.phonemes import SILENCE


@dataclass
class Phone:
    label: str  # ARPAbet
    start: float  # seconds
    end: float


@dataclass
class Synthesis:
    audio: np.ndarray  # float32 mono in [-1, 1]
    sample_rate: int
    phones: list[Phone]

    @property
    def duration(self) -> float:
        return len(self.audio) / self.sample_rate


def phones_from_ends(labels_and_ends: list[tuple[str, float]]) -> list[Phone]:
    """Segments given as (label, end time) pairs starting at 0, as flite and festival print them."""
    phones, start = [], 0.0
    for label, end in labels_and_ends:
        phones.append(Phone(label, start, end))
        start = end
    return tidy_phones(phones)


def split_phone(labels: tuple[str, ...], start: float, end: float) -> list[Phone]:
    """One source segment that is several ARPAbet phones: the first takes 60 % of the time."""
    if len(labels) == 1:
        return [Phone(labels[0], start, end)]
    first_end = start + 0.6 * (end - start)
    rest = (end - first_end) / (len(labels) - 1)
    out = [Phone(labels[0], start, first_end)]
    for i, label in enumerate(labels[1:]):
        out.append(Phone(label, first_end + i * rest, first_end + (i + 1) * rest))
    return out


def tidy_phones(phones: list[Phone]) -> list[Phone]:
    """Drop empty segments and merge neighbouring silences."""
    out: list[Phone] = []
    for phone in phones:
        if phone.end - phone.start <= 1e-4:
            continue
        if out and phone.label == SILENCE and out[-1].label == SILENCE:
            out[-1].end = phone.end
            continue
        out.append(Phone(phone.label, phone.start, phone.end))
    return out


def close_to_duration(phones: list[Phone], duration: float) -> list[Phone]:
    """Make the phones cover [0, duration]: clip what runs over, pad the end with silence."""
    out = [Phone(p.label, p.start, min(p.end, duration)) for p in phones if p.start < duration]
    if not out or out[-1].end < duration - 1e-3:
        out.append(Phone(SILENCE, out[-1].end if out else 0.0, duration))
    if out[0].start > 1e-3:
        out.insert(0, Phone(SILENCE, 0.0, out[0].start))
    return tidy_phones(out)


def scale_times(phones: list[Phone], factor: float) -> list[Phone]:
    return [Phone(p.label, p.start * factor, p.end * factor) for p in phones]
