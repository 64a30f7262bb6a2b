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


@pytest.fixture(scope="module")
def clips():
    wanted = set(NAMES)
    return [c for c in dev.load_dev_set(FOLDER) if c.name in wanted]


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


def test_recognised_pins_close_these_real_bilabials_without_more_false_closures(clips):
    """Measured (tools/real_speech_dev.py, default sampler at s = 1, seeds = manifest rows): 25 of
    these 27 bilabials close with the pins, 18 from the audio alone; false closures 117 and 106 of
    491 frames. The guard allows a margin for other platforms' arithmetic."""
    from engine.models.checkpoint import load_model
    from engine.speech.recognition import RecognitionSettings
    from tools.quality import DemoHeadAperture

    model = load_model(dev.ROOT / "assets" / "models" / "default")
    aperture = DemoHeadAperture(model.layout.face)
    pins = dev.constraints_for("s1.0_recognised", model, clips, RecognitionSettings())
    counts = [dev.clip_counts(aperture(f), c.phones) for c, f in zip(clips, dev.model_faces(model, clips, 1.0, pins))]
    closed, bilabials = (sum(c["closure"][i] for c in counts) for i in (0, 1))
    shut, frames = (sum(c["false_closure"][i] for c in counts) for i in (0, 1))
    assert bilabials == 27
    assert closed >= 23
    assert shut / frames <= 117 / 491 + 0.03
