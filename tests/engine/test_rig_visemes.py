"""Viseme-only characters: the retarget closes at bilabials, opens at open vowels, and is fast.

The ARKit curves are the held-out corpus targets (tests/data/heldout: real phone timings, the
curves the model is trained to produce) and poses built from engine.speech.phonemes' viseme targets.
"""
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from engine.core.channels import ARKIT_SPEECH_CHANNELS
from engine.research.datasets import load_split
from engine.research.metrics import bilabial_closure_share, open_vowel_share, phone_frames
from engine.speech.phonemes import BILABIALS, OPEN_VOWELS, lip_aperture_proxy, viseme_target
from engine.rigs.conventions import OCULUS, RHUBARB, VRM, detect_viseme_set
from engine.rigs.visemes import (_design, _features, box_least_squares, retarget_to_visemes, viseme_definitions,
                                 viseme_ridge, visemes_to_arkit)

CH = ARKIT_SPEECH_CHANNELS
HELD_OUT = Path(__file__).resolve().parents[1] / "data" / "heldout"
OPEN_SHOWN_BY = {"oculus": {"aa", "O", "E"}, "rhubarb": {"C", "D", "E"}, "vrm": {"aa", "oh", "ee"}}
CLOSED = {"oculus": "PP", "rhubarb": "A", "vrm": "neutral"}


@pytest.fixture(scope="module")
def clips():
    return load_split(HELD_OUT, "test")


def _events(clip, labels, pick):
    """The frame of each phone in `labels` where the lips are most closed (pick=argmin) or open."""
    aperture = lip_aperture_proxy(clip.face, CH)
    for label, start, end in clip.phones:
        frames = phone_frames(start, end, 30.0, len(clip.face))
        if label in labels and len(frames):
            yield label, frames[pick(aperture[frames])]


@pytest.mark.parametrize("viseme_set", [OCULUS, RHUBARB, VRM], ids=lambda s: s.name)
def test_bilabials_close_and_open_vowels_open_on_held_out_curves(clips, viseme_set):
    closed, opened, n_closed, n_open = 0, 0, 0, 0
    for clip in clips:
        weights = retarget_to_visemes(clip.face, CH, viseme_set)
        stacked = np.stack([weights[v] for v in viseme_set.visemes], axis=1)
        assert stacked.min() >= 0.0 and stacked.max() <= 1.0
        for _, frame in _events(clip, BILABIALS, np.argmin):
            n_closed += 1
            closed += viseme_set.visemes[int(stacked[frame].argmax())] == CLOSED[viseme_set.name]
        for _, frame in _events(clip, OPEN_VOWELS, np.argmax):
            n_open += 1
            opened += viseme_set.visemes[int(stacked[frame].argmax())] in OPEN_SHOWN_BY[viseme_set.name]
    assert n_closed > 30 and n_open > 20
    assert closed / n_closed >= 0.95, (closed, n_closed)
    assert opened / n_open >= 0.75, (opened, n_open)


def test_pp_is_near_one_where_the_lips_are_shut():
    # The corpus's own closures, and a mocap-style one: lips sealed against a dropped jaw.
    poses = np.stack([viseme_target(p, CH) for p in ("P", "B", "M")])
    sealed = np.zeros((1, len(CH)), np.float32)
    sealed[0, CH.index("jawOpen")] = sealed[0, CH.index("mouthClose")] = 0.3
    weights = retarget_to_visemes(np.vstack([poses, sealed]), CH, OCULUS)
    assert (weights["PP"] >= 0.95).all(), weights["PP"]
    others = sum(weights[v] for v in OCULUS.visemes if v not in ("PP", "sil"))
    assert (others <= 0.1).all()
    # A labiodental is not a closure: F shows FF.
    f = retarget_to_visemes(viseme_target("F", CH)[None], CH, OCULUS)
    assert f["FF"][0] > f["PP"][0]


def test_the_viseme_head_keeps_the_arkit_heads_lip_sync_shares(clips):
    """Measure the retarget: a viseme head whose keys are the visemes' ARKit definitions sculpted
    on the demo head, against the demo head itself, on the same held-out curves (inner-lip
    aperture in mm, the closure / open-vowel shares of the quality table)."""
    from tools.quality import DemoHeadAperture

    aperture = DemoHeadAperture(CH)
    for viseme_set in (OCULUS, RHUBARB):
        arkit = {"closure": [], "open": []}
        viseme = {"closure": [], "open": []}
        for clip in clips:
            shown = visemes_to_arkit(retarget_to_visemes(clip.face, CH, viseme_set), viseme_set, CH)
            for scores, face in ((arkit, clip.face), (viseme, shown)):
                gap = aperture(face)
                scores["closure"].append(bilabial_closure_share(gap, clip.phones))
                scores["open"].append(open_vowel_share(gap, clip.phones))
        for metric in ("closure", "open"):
            assert np.nanmean(viseme[metric]) >= np.nanmean(arkit[metric]) - 0.05, (viseme_set.name, metric)


def test_the_fit_is_exact_and_a_minute_retargets_in_well_under_a_second(clips):
    design, scale, _ = _design(OCULUS)
    face = np.concatenate([c.face for c in clips])
    features, _, _ = _features(face, CH, scale)
    ridge = viseme_ridge(OCULUS)
    fitted = box_least_squares(design, features[:200], ridge)
    augmented = np.vstack([design, np.diag(np.sqrt(ridge))])
    for row in range(0, 200, 7):
        reference = lsq_linear(augmented, np.concatenate([features[row], np.zeros(len(ridge))]), bounds=(0, 1),
                               tol=1e-12).x
        np.testing.assert_allclose(fitted[row], reference, atol=1e-3)
    minute = np.tile(face, (1800 // len(face) + 1, 1))[:1800]
    retarget_to_visemes(minute[:10], CH, OCULUS)
    start = time.perf_counter()
    retarget_to_visemes(minute, CH, OCULUS)
    assert time.perf_counter() - start < 1.0  # ~0.05 s on an idle core; the machine is shared


def test_definitions_are_poses_and_sets_are_found_by_their_key_names():
    for viseme_set in (OCULUS, VRM, RHUBARB):
        definitions = viseme_definitions(viseme_set)
        assert set(definitions) == set(viseme_set.visemes)
        assert all(0.0 <= d.min() and d.max() <= 1.0 for d in definitions.values())
    oculus = viseme_definitions(OCULUS, CH)
    assert oculus["aa"][CH.index("jawOpen")] > 0.5 > oculus["PP"][CH.index("jawOpen")] + 0.4
    assert oculus["PP"][CH.index("mouthPress_L")] > 0.3
    assert detect_viseme_set(["Basis", "aa", "ih", "ou", "ee", "oh", "blink"])[0].name == "vrm"
    assert detect_viseme_set(["Fcl_MTH_A", "Fcl_MTH_I", "Fcl_MTH_U", "Fcl_MTH_E", "Fcl_MTH_O"])[1]["aa"] == "Fcl_MTH_A"
    assert detect_viseme_set(["A", "I", "U", "E", "O", "Blink"])[0].name == "vrm"  # VRM 0.x
    found = detect_viseme_set(["mouth_" + c for c in "ABCDEFGHX"])
    assert found[0].name == "rhubarb" and found[1]["X"] == "mouth_X"
    preston = detect_viseme_set(["MBP", "etc", "E", "AI", "O", "U", "FV", "L", "rest"])
    assert preston[0].name == "rhubarb" and preston[1]["A"] == "MBP" and preston[1]["C"] == "E"
    assert preston[1]["E"] == "O" and preston[1]["D"] == "AI"
    assert detect_viseme_set(["vrc.v_pp", "vrc.v_aa", "vrc.v_oh", "vrc.v_ih"])[1]["O"] == "vrc.v_oh"
    assert detect_viseme_set(["Basis", "jawOpen", "mouthClose"]) is None
