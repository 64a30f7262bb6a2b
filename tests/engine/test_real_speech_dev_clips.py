"""Guards on a few clips of the real-speech development set (../shared/real_speech_dev, or
REAL_SPEECH_DEV=DIR): true transcripts align where the set's reference puts the bilabials, the
recogniser's confident bilabials are real ones, and lip sync with its pins does not fall back.
Skipped when the set or pocketsphinx is absent; the set is read in place, never copied."""
import numpy as np
import pytest

from engine.speech.alignment import pocketsphinx_available
from engine.speech.phonemes import BILABIALS
from tools import real_speech_dev as dev

FOLDER = dev.dev_set_folder()
pytestmark = pytest.mark.skipif(FOLDER is None or not pocketsphinx_available(),
                                reason="needs ../shared/real_speech_dev (or REAL_SPEECH_DEV) and pocketsphinx")
# Short sentences of three sources and four speakers: 27 bilabials.
NAMES = ("cathy_arctic_a0022", "arctic_axb_a0006", "vctk_p225_022", "vctk_p226_005")


# Short validation clips whose open vowels (without AH) the bilabial pins alone left shut: 14 vowels.
VOWEL_NAMES = ("cathy_arctic_a0265", "cathy_arctic_b0266", "arctic_aew_a0003", "vctk_p225_020")


@pytest.fixture(scope="module")
def clips():
    return dev.load_dev_set(FOLDER, names=set(NAMES))


@pytest.fixture(scope="module")
def model():
    from engine.models.checkpoint import load_model

    return load_model(dev.ROOT / "assets" / "models" / "default")


def _onsets(phones):
    return np.array([start for label, start, _ in phones if label in BILABIALS])


def test_true_transcripts_align_with_the_bilabials_where_the_reference_has_them(clips):
    from engine.speech.alignment import align_transcript, shared_aligner

    assert len(clips) == len(NAMES)
    for c in clips:
        outcome = align_transcript(c.samples, c.text, shared_aligner())
        assert outcome.alignment is not None, f"{c.name}: {outcome.message}"
        found, reference = _onsets(outcome.alignment.phone_tuples()), _onsets(c.phones)
        assert len(found) == len(reference)
        # The reference is the same aligner family (two passes with sox's resampling): within 2 frames.
        assert np.median(np.abs(found - reference)) <= 0.02 and np.abs(found - reference).max() <= 0.06


def test_confident_recognised_bilabials_lie_on_real_ones(clips):
    from engine.speech.recognition import RecognitionSettings, confident_bilabials, recognise

    kept, true = 0, 0
    for c in clips:
        reference = [(s, e) for label, s, e in c.phones if label in BILABIALS]
        for p in confident_bilabials(recognise(c.samples), RecognitionSettings()):
            kept += 1
            true += any(s - 0.05 < p.end and e + 0.05 > p.start for s, e in reference)
    assert kept >= 10  # these clips hold 27 bilabials
    assert true / kept >= 0.9


def _recognised_counts(model, clips, guidance: float, settings=None) -> dict:
    """The clips' summed counts (tools.real_speech_dev.clip_counts) with the recognised pins."""
    from engine.speech.recognition import RecognitionSettings
    from tools.quality import DemoHeadAperture

    aperture = DemoHeadAperture(model.layout.face)
    pins = dev.constraints_for(f"s{guidance}_recognised", model, clips, settings or RecognitionSettings())
    counts = [dev.clip_counts(aperture(f), c.phones) for c, f in zip(clips, dev.model_faces(model, clips, guidance, pins))]
    return {k: tuple(sum(c[k][i] for c in counts) for i in (0, 1)) for k in counts[0]}


def test_recognised_pins_close_these_real_bilabials_without_more_false_closures(clips, model):
    """Measured (tools/real_speech_dev.py, default sampler at s = 1, seeds = manifest rows): 25 of
    these 27 bilabials close with the pins, 17 from the audio alone; false closures 112 and 111 of
    491 frames (the speech model: 25 and 18, 117 and 106). The guard allows a margin for other
    platforms' arithmetic."""
    counts = _recognised_counts(model, clips, 1.0)
    closed, bilabials = counts["closure"]
    shut, frames = counts["false_closure"]
    assert bilabials == 27
    assert closed >= 23
    assert shut / frames <= 112 / 491 + 0.03


@pytest.mark.parametrize("guidance, shut_measured", [(1.0, 77), (0.5, 93)])
def test_recognised_open_vowels_open_on_these_real_clips(model, guidance, shut_measured):
    """Measured (tools/real_speech_dev.py, default sampler, seeds = manifest rows): with the floors
    of the recognised open vowels all 14 of these clips' open vowels without AH open at s = 1 and
    at s = 0.5, 10 with the bilabial pins alone; false closures 77 (s = 1) and 93 (s = 0.5) of 319
    frames, 77 and 94 without the floors (the speech model, the default before emotions: 61 and 76
    either way). The guard allows one vowel and 3 points of false closure."""
    clips = dev.load_dev_set(FOLDER, names=set(VOWEL_NAMES))
    assert len(clips) == len(VOWEL_NAMES)
    counts = _recognised_counts(model, clips, guidance)
    opened, vowels = counts["open_without_AH"]
    shut, frames = counts["false_closure"]
    assert (vowels, frames) == (14, 319)
    assert opened >= 13
    assert shut / frames <= shut_measured / frames + 0.03
