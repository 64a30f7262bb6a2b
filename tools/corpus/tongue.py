"""The tongue's one visible speech gesture: its tip between the teeth on TH and DH.

The dental fricatives are made with the tongue tip against or between the upper teeth, the only
English phones whose tongue shows from the front; viseme sets name them for it (the MPEG-4 and
Oculus viseme "TH", shown with the tip between the teeth). ARKit's tongueOut is the nearest
shape. On every other phone the tongue stays behind the teeth, so tongueOut is 0 there.

The gesture peaks in the phone's middle and falls off over about 40 ms either side (the tongue
tip moves fast); voiced DH, mostly in short function words ("the", "that"), is made less far
forward than TH. Each speaker shows it 0.7-1.3 times as far.
"""
from __future__ import annotations

import numpy as np

DENTAL_PEAK = {"TH": 0.4, "DH": 0.25}  # tongueOut in the phone's middle
EDGE_S = 0.04  # the half-Gaussian's width either side of the phone
SPEAKER_GAIN = (0.7, 1.3)


def tongue_out(phones, n_frames: int, fps: float, speaker_gain: float) -> np.ndarray:
    """(n_frames,) tongueOut for an utterance's phones ((label, start_s, end_s))."""
    times = np.arange(n_frames) / fps
    out = np.zeros(n_frames, np.float64)
    for label, start, end in phones:
        peak = DENTAL_PEAK.get(label.upper().rstrip("012"))
        if peak is None:
            continue
        middle, half = 0.5 * (start + end), 0.5 * (end - start)
        distance = np.maximum(np.abs(times - middle) - 0.5 * half, 0.0)  # flat over the middle half
        out = np.maximum(out, peak * speaker_gain * np.exp(-0.5 * (distance / EDGE_S) ** 2))
    return out.astype(np.float32)
