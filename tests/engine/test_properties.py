"""Property-based tests (hypothesis) of the promises animators rely on, at the engine level.

Over random clips, frame rates, regenerated ranges, keys and settings:
- frames outside the regenerated range come back identical (bit for bit);
- every key (per face channel, per head frame) is met exactly;
- the output is finite and has the clip's length;
- the request's arrays (the animator's animation and keys, the audio) are never modified;
- a run cancelled at any step leaves no result and changes nothing a later run sees.
"""
import functools

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.core.channels import ChannelLayout
from engine.core.motion import Constraints
from engine.generation.pipeline import GenerationJob, GenerationRequest, run
from engine.generation.settings import SampleSettings
from engine.models.model import TalkingHeadModel
from engine.speech.audio import SAMPLE_RATE, prepare_samples

N_FACE = 3
COMMON_RATES = [23.976, 24.0, 25.0, 30000 / 1001, 30.0, 48.0, 50.0, 60.0]
_SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # two shared CPU cores: a thread pool only costs time on tiny models
    yield
    torch.set_num_threads(threads)


@functools.cache
def tiny_model() -> TalkingHeadModel:
    torch.manual_seed(11)
    model = TalkingHeadModel.create(ChannelLayout("arkit", ("jawOpen", "mouthClose", "mouthSmile_L")), ["a", "b"],
                                    face_config={"ch": 16, "mults": [1, 2]}, head_config={"ch": 8, "mults": [1, 2, 2]})
    for net in (model.face, model.head):  # zero output layers would hide every mistake behind zeros
        torch.nn.init.normal_(net.out.weight, std=0.05)
    return model.eval()


@st.composite
def regenerations(draw):
    """A clip with the animator's animation, a range to remake inside it, keys and settings."""
    fps = draw(st.one_of(st.sampled_from(COMMON_RATES), st.floats(8.0, 120.0)))
    n = draw(st.integers(1, 160))
    a = draw(st.integers(0, n - 1))
    b = draw(st.integers(a, min(n - 1, a + draw(st.integers(0, 80)))))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    inside = np.zeros(n, bool)
    inside[a:b + 1] = True
    density = draw(st.sampled_from([0.0, 0.05, 0.3, 1.0]))
    c = Constraints(
        face_values=rng.uniform(-1.0, 1.5, (n, N_FACE)).astype(np.float32),
        face_mask=~inside[:, None] | (rng.random((n, N_FACE)) < density),
        head_values=rng.normal(0.0, 0.3, (n, 3)).astype(np.float32),
        head_mask=~inside | (rng.random(n) < density),
    )
    # The audio may end before the frames do, or run on after them.
    seconds = max(1.0 / SAMPLE_RATE, n / fps + draw(st.floats(-0.5, 1.0)))
    kind = draw(st.sampled_from(["speech", "silence", "noise"]))
    t = np.arange(max(1, int(seconds * SAMPLE_RATE))) / SAMPLE_RATE
    samples = {"speech": (np.sin(2 * np.pi * 3 * t) > 0) * 0.3 * np.sin(2 * np.pi * 180 * t),
               "silence": np.zeros_like(t),
               "noise": rng.standard_normal(t.size) * 0.5}[kind].astype(np.float32)
    sample_settings = SampleSettings(takes=draw(st.integers(1, 2)), seed=draw(st.integers(0, 2**31 - 2)),
                                     guidance=draw(st.floats(0.0, 2.0)), steps=draw(st.integers(1, 3)),
                                     style=draw(st.sampled_from([None, "a", "b"])),
                                     seam_blend=draw(st.sampled_from([0, 8])))
    return GenerationRequest(samples, fps, n, sample_settings, c), inside


def _copies(request):
    c = request.constraints
    return [request.samples.copy(), c.face_values.copy(), c.face_mask.copy(), c.head_values.copy(), c.head_mask.copy()]


def _unchanged(request, copies) -> bool:
    c = request.constraints
    now = [request.samples, c.face_values, c.face_mask, c.head_values, c.head_mask]
    return all(np.array_equal(x, y) for x, y in zip(now, copies))


@settings(max_examples=200, **_SETTINGS)
@given(case=regenerations())
def test_regenerating_keeps_the_outside_and_every_key_exactly(case):
    model = tiny_model()
    request, inside = case
    c, copies = request.constraints, _copies(request)
    takes = run(GenerationJob(model, request))
    assert len(takes) == request.settings.takes
    for take in takes:
        assert take.face.shape == (request.n_frames, N_FACE) and take.head.shape == (request.n_frames, 3)
        assert take.fps == request.fps
        assert np.isfinite(take.face).all() and np.isfinite(take.head).all()
        assert np.array_equal(take.face[~inside], c.face_values[~inside])
        assert np.array_equal(take.head[~inside], c.head_values[~inside])
        assert np.array_equal(take.face[c.face_mask], c.face_values[c.face_mask])
        assert np.array_equal(take.head[c.head_mask], c.head_values[c.head_mask])
    assert _unchanged(request, copies), "the engine modified the animator's animation or keys"


@settings(max_examples=80, **_SETTINGS)
@given(case=regenerations(), cancel_fraction=st.floats(0.0, 1.0))
def test_a_cancelled_run_leaves_nothing_behind(case, cancel_fraction):
    model = tiny_model()
    request, _ = case
    copies = _copies(request)
    job = GenerationJob(model, request)
    steps = iter(job)
    for _ in zip(range(int(cancel_fraction * request.settings.steps)), steps):
        pass
    steps.close()  # what closing a Blender session does on ESC or Cancel
    assert job.result is None
    assert _unchanged(request, copies)
    # Nothing of the cancelled run leaks into the next one: it equals a run on a fresh job.
    again, fresh = run(GenerationJob(model, request)), run(GenerationJob(model, request))
    for x, y in zip(again, fresh):
        assert np.array_equal(x.face, y.face) and np.array_equal(x.head, y.head)


@settings(max_examples=150, **_SETTINGS)
@given(rate=st.one_of(st.sampled_from([8000, 11025, 16000, 22050, 44100, 48000, 96000]), st.integers(4000, 192000)),
       channels=st.integers(1, 8), seconds=st.floats(0.034, 1.5),
       dtype=st.sampled_from(["float32", "float64", "int16", "int32", "uint8"]), seed=st.integers(0, 2**32 - 1))
def test_any_rate_channel_count_and_sample_type_becomes_finite_mono_16k(rate, channels, seconds, dtype, seed):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    if dtype.startswith("float"):
        data = rng.uniform(-1.0, 1.0, (n, channels)).astype(dtype)
    else:
        info = np.iinfo(dtype)
        data = rng.integers(info.min, info.max, (n, channels), endpoint=True).astype(dtype)
    mono = prepare_samples(data, rate)
    assert mono.dtype == np.float32 and mono.ndim == 1
    assert abs(mono.shape[0] - n * SAMPLE_RATE / rate) <= 1
    assert np.isfinite(mono).all()
