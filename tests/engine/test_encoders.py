"""Audio encoders: shapes at any length, trainable vs frozen parameters, exact windowed encoding,
config round trips, and a tiny wav2vec2 written to a temporary folder (real loading code)."""
import json
import os
import pickle
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from engine.core.channels import ChannelLayout
from engine.core.errors import UserError
from engine.models.checkpoint import load_model, save_model
from engine.models.encoders import WAV2VEC2_FILES, AudioEncoder, MelEncoder, Wav2Vec2Encoder, build_encoder
from engine.models.model import TalkingHeadModel
from engine.speech.audio import SAMPLE_RATE
from model_tampering import RunsCode

torch.set_num_threads(1)


def speech_like(seconds, seed=0, batch=1):
    """Noise bursts at a syllable-like rate over a faint noise floor (no digital silence)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * SAMPLE_RATE)
    t = np.arange(n) / SAMPLE_RATE
    envelope = 0.1 * (np.sin(2 * np.pi * 3.7 * t + rng.uniform(0, 6)) > 0.2) + 0.002
    return torch.from_numpy((envelope * rng.standard_normal((batch, n))).astype(np.float32))


@pytest.fixture(scope="module")
def mel_encoder():
    torch.manual_seed(0)
    return MelEncoder().eval()


@pytest.mark.parametrize("n_frames", [1, 2, 7, 30, 299, 1000, 10000])
def test_mel_shapes_for_matching_audio(mel_encoder, n_frames):
    wave = speech_like(max(n_frames, 1) / 30.0, batch=2)
    with torch.no_grad():
        features = mel_encoder(wave, n_frames)
    assert features.shape == (2, n_frames, 64)
    assert torch.isfinite(features).all()
    assert not torch.allclose(features[0], features[1])  # the two batch items are different audio


@pytest.mark.parametrize("n_samples,n_frames", [(1, 1), (100, 3), (16000, 1), (16000, 10000), (123457, 231)])
def test_mel_stretches_any_audio_length_to_any_frame_count(mel_encoder, n_samples, n_frames):
    with torch.no_grad():
        features = mel_encoder(torch.randn(1, n_samples) * 0.1, n_frames)
    assert features.shape == (1, n_frames, 64)
    assert torch.isfinite(features).all()


def test_mel_silence_is_finite_and_differs_from_speech(mel_encoder):
    with torch.no_grad():
        silent = mel_encoder(torch.zeros(1, 3 * SAMPLE_RATE), 90)
        speech = mel_encoder(speech_like(3.0), 90)
    assert torch.isfinite(silent).all()
    assert torch.allclose(silent[0, 40], silent[0, 50], atol=1e-5)  # silence is stationary away from the edges
    assert (speech - silent).abs().mean() > 0.05


@pytest.mark.parametrize("gain", [0.03, 0.3, 4.0])
def test_mel_features_ignore_gain(mel_encoder, gain):
    wave = speech_like(3.0)
    with torch.no_grad():
        reference = mel_encoder(wave, 90)
        scaled = mel_encoder(wave * gain, 90)
    assert (scaled - reference).abs().max() < 2e-3


def test_mel_normalised_log_mel_range():
    encoder = MelEncoder()
    mel = encoder.log_mel(speech_like(2.0))
    assert mel.shape == (1, 80, 1 + 2 * SAMPLE_RATE // 160)
    # loud frames sit near 0 and the bursts' gaps well below it
    assert -1.0 < float(torch.quantile(mel, 0.95)) < 2.0
    assert float(mel.min()) < -1.5


def test_mel_filterbank_covers_the_spectrum():
    filters = MelEncoder().mel_filters
    assert filters.shape == (80, 257)
    assert (filters.max(dim=1).values > 0.3).all()  # no empty band
    peaks = filters.argmax(dim=1)
    assert (peaks[1:] >= peaks[:-1]).all() and peaks[-1] > 240  # ordered, reaching Nyquist


def test_mel_gradients_reach_every_parameter():
    encoder = MelEncoder()
    encoder(speech_like(1.0), 30).square().mean().backward()
    assert encoder.frozen_parameters() == {}
    for name, parameter in encoder.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name


def test_set_trainable_freezes_everything():
    encoder = MelEncoder()
    encoder.set_trainable(False)
    assert encoder.trainable_parameters() == []
    assert set(encoder.frozen_parameters()) == {name for name, _ in encoder.named_parameters()}
    encoder.set_trainable(True)
    assert len(encoder.trainable_parameters()) == len(list(encoder.parameters()))


def test_mel_parameter_count_is_small():
    count = sum(p.numel() for p in MelEncoder().parameters())
    assert 50_000 < count < 400_000


@pytest.mark.parametrize("n_samples", [10 * SAMPLE_RATE, 10 * SAMPLE_RATE + 1234])
@pytest.mark.parametrize("start,end", [(0, 1), (0, 40), (100, 130), (140, 141), (250, 300), (299, 300), (0, 300)])
def test_encode_range_equals_the_full_encoding(mel_encoder, n_samples, start, end):
    torch.manual_seed(1)
    wave = speech_like(n_samples / SAMPLE_RATE, seed=3)
    n_frames = 300 if n_samples % 160 == 0 else 301
    end, start = min(end, n_frames), min(start, n_frames - 1)
    with torch.no_grad():
        full = mel_encoder(wave, n_frames)
        window = mel_encoder.encode_range(wave, n_frames, start, end)
    torch.testing.assert_close(window, full[:, start:end], atol=2e-5, rtol=1e-4)


def test_encode_range_runs_the_network_on_the_window_only(mel_encoder):
    calls = []
    handle = mel_encoder.motion_blocks.register_forward_hook(lambda module, args, out: calls.append(out.shape[-1]))
    try:
        with torch.no_grad():
            mel_encoder.encode_range(speech_like(20.0), 600, 300, 310)
    finally:
        handle.remove()
    assert calls == [10 + 2 * mel_encoder.context_frames]


def test_receptive_field_is_as_documented(mel_encoder):
    """A change at one mel frame moves outputs within context_frames of it, and none beyond."""
    n_frames, n_mel = 200, 667
    positions = (np.arange(n_frames) + 0.5) * (n_mel - 1) / n_frames
    torch.manual_seed(2)
    mel = torch.randn(1, 80, n_mel)
    bumped = mel.clone()
    bumped[..., 333] += 5.0
    with torch.no_grad():
        change = (mel_encoder._encode_mel(bumped, 0, positions) - mel_encoder._encode_mel(mel, 0, positions))
    changed = torch.nonzero(change.abs().amax(dim=(0, 2)) > 0).flatten().numpy()
    centre = 333 / (n_mel - 1) * n_frames
    assert changed.size > 0
    reach = np.abs(changed - centre).max()
    assert reach <= mel_encoder.context_frames
    assert reach >= sum(mel_encoder.motion_dilations)  # the motion-rate blocks alone reach this far
    assert mel_encoder.receptive_field_frames == 2 * mel_encoder.context_frames + 1
    assert 15 <= mel_encoder.receptive_field_frames <= 30 * 1.5  # about 0.5 to 1.5 s at 30 fps


def test_mel_encodes_60_seconds_quickly(mel_encoder):
    wave = speech_like(60.0)
    with torch.no_grad():
        mel_encoder(wave, 1800)
        best = min(_seconds(lambda: mel_encoder(wave, 1800)) for _ in range(3))
    assert best < 0.5  # about 0.03 s on one thread when the machine is idle; lenient for shared CI


def _seconds(function):
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def test_mel_config_round_trip():
    encoder = MelEncoder(out_dim=32, channels=48, mel_dilations=(1,), motion_dilations=(1, 3))
    config = json.loads(json.dumps(encoder.config()))
    rebuilt = build_encoder(config)
    assert isinstance(rebuilt, MelEncoder) and rebuilt.config() == encoder.config()
    rebuilt.load_state_dict(encoder.state_dict(), strict=True)
    wave = speech_like(1.0)
    with torch.no_grad():
        torch.testing.assert_close(rebuilt(wave, 30), encoder(wave, 30))
    assert rebuilt(wave, 30).shape == (1, 30, 32)


@pytest.mark.parametrize("config,message", [
    ({"kind": "deepspeech"}, "unknown audio front end"),
    ({}, "unknown audio front end"),
    ({"kind": "mel", "width": 3}, "settings are invalid"),
])
def test_build_encoder_errors(config, message):
    with pytest.raises(UserError, match=message):
        build_encoder(config)


@pytest.mark.parametrize("bad_frames", [0, -3, 2.5])
def test_invalid_frame_counts_are_rejected(mel_encoder, bad_frames):
    with pytest.raises(ValueError):
        mel_encoder(torch.zeros(1, 1600), bad_frames)


def test_invalid_ranges_are_rejected(mel_encoder):
    with pytest.raises(ValueError):
        mel_encoder.encode_range(torch.zeros(1, 16000), 30, 10, 31)


def test_importing_encoders_does_not_import_transformers():
    code = "import engine.models.encoders, sys; print('transformers' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            cwd=str(__import__("pathlib").Path(__file__).resolve().parents[2]))
    assert result.stdout.strip() == "False"


# --- wav2vec2 -------------------------------------------------------------------------------

def tiny_wav2vec2_config():
    from transformers import Wav2Vec2Config

    return Wav2Vec2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64,
        conv_dim=(16,) * 7, num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=2, vocab_size=12,
    )


@pytest.fixture(scope="module")
def tiny_wav2vec2_folder(tmp_path_factory):
    """A randomly initialised wav2vec2 saved like facebook/wav2vec2-base-960h (a CTC checkpoint)."""
    from transformers import Wav2Vec2ForCTC

    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("wav2vec2-tiny")
    model = Wav2Vec2ForCTC(tiny_wav2vec2_config())
    model.save_pretrained(folder)
    (folder / "preprocessor_config.json").write_text(json.dumps({"do_normalize": True, "sampling_rate": 16000}))
    return folder, model.wav2vec2.state_dict()


def test_wav2vec2_loads_saved_weights(tiny_wav2vec2_folder):
    folder, saved = tiny_wav2vec2_folder
    encoder = Wav2Vec2Encoder(folder, out_dim=24)
    loaded = encoder.model.state_dict()
    for name in ("feature_extractor.conv_layers.0.conv.weight", "encoder.layers.1.attention.k_proj.weight"):
        torch.testing.assert_close(loaded[name], saved[name])


@pytest.mark.parametrize("n_samples,n_frames", [(16000, 30), (16000, 1), (8000, 77), (300, 2)])
def test_wav2vec2_shapes(tiny_wav2vec2_folder, n_samples, n_frames):
    encoder = Wav2Vec2Encoder(tiny_wav2vec2_folder[0], out_dim=24).eval()
    with torch.no_grad():
        features = encoder(torch.randn(2, n_samples) * 0.1, n_frames)
    assert features.shape == (2, n_frames, 24)
    assert torch.isfinite(features).all()
    assert encoder.receptive_field_frames is None and encoder.context_frames is None


def test_wav2vec2_interpolates_cnn_features_before_the_transformer(tiny_wav2vec2_folder):
    encoder = Wav2Vec2Encoder(tiny_wav2vec2_folder[0]).eval()
    lengths = []
    handle = encoder.model.encoder.register_forward_hook(lambda m, args, out: lengths.append(out[0].shape[1]))
    with torch.no_grad():
        encoder(torch.randn(1, 32000) * 0.1, 60)  # the CNN gives 99 frames at 50 Hz
    handle.remove()
    assert lengths == [60]


def test_wav2vec2_cnn_frozen_rest_trainable(tiny_wav2vec2_folder):
    encoder = Wav2Vec2Encoder(tiny_wav2vec2_folder[0]).train()
    frozen = encoder.frozen_parameters()
    assert frozen and all(name.startswith(encoder.always_frozen) for name in frozen)
    assert any(name.startswith("model.feature_extractor.") for name in frozen)
    encoder(torch.randn(2, 16000) * 0.1, 30).square().mean().backward()
    for name, parameter in encoder.named_parameters():
        if name in frozen:
            assert parameter.grad is None, name
        else:
            assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name
    encoder.set_trainable(False)
    assert encoder.trainable_parameters() == []
    encoder.set_trainable(True)
    assert set(encoder.frozen_parameters()) == set(frozen)


def test_wav2vec2_range_encoding_uses_the_whole_clip(tiny_wav2vec2_folder):
    encoder = Wav2Vec2Encoder(tiny_wav2vec2_folder[0]).eval()
    wave = torch.randn(1, 24000) * 0.1
    with torch.no_grad():
        torch.testing.assert_close(encoder.encode_range(wave, 45, 10, 20), encoder(wave, 45)[:, 10:20])


def test_wav2vec2_input_normalisation_follows_the_folder(tmp_path):
    from transformers import Wav2Vec2Model

    torch.manual_seed(0)
    Wav2Vec2Model(tiny_wav2vec2_config()).save_pretrained(tmp_path)
    wave = torch.randn(1, 16000) * 0.1
    assert Wav2Vec2Encoder(tmp_path).normalize_input  # base-960h's default
    (tmp_path / "preprocessor_config.json").write_text(json.dumps({"do_normalize": False}))
    raw = Wav2Vec2Encoder(tmp_path).eval()
    assert not raw.normalize_input
    with torch.no_grad():
        assert not torch.allclose(raw(wave, 30), raw(wave * 3, 30), atol=1e-4)


def test_wav2vec2_config_round_trip(tiny_wav2vec2_folder):
    encoder = Wav2Vec2Encoder(tiny_wav2vec2_folder[0], out_dim=16).eval()
    config = json.loads(json.dumps(encoder.config()))
    assert config == {"kind": "wav2vec2", "path": str(tiny_wav2vec2_folder[0].resolve()), "out_dim": 16}
    rebuilt = build_encoder(config).eval()
    rebuilt.load_state_dict(encoder.state_dict(), strict=True)
    wave = torch.randn(1, 16000) * 0.1
    with torch.no_grad():
        torch.testing.assert_close(rebuilt(wave, 30), encoder(wave, 30))


def _copy_folder(source, target, skip=()):
    target.mkdir()
    for item in source.iterdir():
        if item.name not in skip:
            (target / item.name).write_bytes(item.read_bytes())
    return target


def test_wav2vec2_folder_errors(tiny_wav2vec2_folder, tmp_path):
    source = tiny_wav2vec2_folder[0]
    with pytest.raises(UserError, match="does not exist"):
        Wav2Vec2Encoder(tmp_path / "nowhere")
    no_config = _copy_folder(source, tmp_path / "no_config", skip={"config.json"})
    with pytest.raises(UserError, match="has no config.json"):
        Wav2Vec2Encoder(no_config)
    no_weights = _copy_folder(source, tmp_path / "no_weights", skip={"model.safetensors"})
    with pytest.raises(UserError, match="has no weights"):
        Wav2Vec2Encoder(no_weights)
    wrong_type = _copy_folder(source, tmp_path / "bert")
    config = json.loads((wrong_type / "config.json").read_text())
    (wrong_type / "config.json").write_text(json.dumps({**config, "model_type": "bert"}))
    with pytest.raises(UserError, match="not wav2vec2"):
        Wav2Vec2Encoder(wrong_type)
    corrupt = _copy_folder(source, tmp_path / "corrupt")
    (corrupt / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(UserError, match="could not be loaded"):
        Wav2Vec2Encoder(corrupt)
    truncated = _copy_folder(source, tmp_path / "truncated")
    weights = (truncated / "model.safetensors").read_bytes()
    (truncated / "model.safetensors").write_bytes(weights[: len(weights) // 2])
    with pytest.raises(UserError, match="could not be loaded"):
        Wav2Vec2Encoder(truncated)
    with pytest.raises(UserError, match="does not exist"):
        build_encoder({"kind": "wav2vec2", "path": str(tmp_path / "moved")})
    huge_config = _copy_folder(source, tmp_path / "huge_config")
    os.truncate(huge_config / "config.json", 65 << 20)  # sparse: refused by its size, never read
    with pytest.raises(UserError, match="65 MiB; the most this reads is 64 MiB"):
        Wav2Vec2Encoder(huge_config)


def test_wav2vec2_pickle_weights_are_refused_before_transformers_sees_them(tiny_wav2vec2_folder, tmp_path):
    pickled = _copy_folder(tiny_wav2vec2_folder[0], tmp_path / "bin_only", skip={"model.safetensors"})
    marker = tmp_path / "code-ran"
    (pickled / "pytorch_model.bin").write_bytes(pickle.dumps(RunsCode(marker)))
    with pytest.raises(UserError, match=r"only pytorch_model\.bin weights.*convert them to model\.safetensors"):
        Wav2Vec2Encoder(pickled)
    # Beside safetensors weights the pickle is ignored, not loaded.
    (pickled / "model.safetensors").write_bytes((tiny_wav2vec2_folder[0] / "model.safetensors").read_bytes())
    Wav2Vec2Encoder(pickled)
    assert not marker.exists()


def _wav2vec2_model(folder, out_dim=8):
    torch.manual_seed(0)
    return TalkingHeadModel.create(ChannelLayout("arkit", ("jawOpen", "mouthClose")), ["a"],
                                   encoder_config={"kind": "wav2vec2", "path": str(folder), "out_dim": out_dim},
                                   face_config={"ch": 8, "mults": [1, 2]}, with_head=False)


def test_a_saved_wav2vec2_model_carries_its_folder_and_loads_from_it(tiny_wav2vec2_folder, tmp_path):
    model = _wav2vec2_model(tiny_wav2vec2_folder[0])
    folder = save_model(model, tmp_path / "model")
    card = json.loads((folder / "card.json").read_text())
    assert card["encoder"]["path"] == "wav2vec2"
    assert sorted(p.name for p in (folder / "wav2vec2").iterdir()) == sorted(WAV2VEC2_FILES)
    loaded = load_model(folder).eval()
    assert loaded.encoder.path == (folder / "wav2vec2").resolve()
    wave = torch.randn(1, 16000) * 0.1
    with torch.no_grad():
        torch.testing.assert_close(loaded.encoder(wave, 30), model.eval().encoder(wave, 30))


def _card_naming(folder, path):
    card = json.loads((folder / "card.json").read_text())
    card["encoder"]["path"] = str(path)
    (folder / "card.json").write_text(json.dumps(card))


def test_a_card_may_not_send_the_wav2vec2_loader_out_of_the_model_folder(tiny_wav2vec2_folder, tmp_path, monkeypatch):
    folder = save_model(_wav2vec2_model(tiny_wav2vec2_folder[0]), tmp_path / "model")
    outside = _copy_folder(tiny_wav2vec2_folder[0], tmp_path / "elsewhere")
    (folder / "escape").symlink_to(outside, target_is_directory=True)
    monkeypatch.setattr(Wav2Vec2Encoder, "__init__", lambda *a, **k: pytest.fail("the encoder was built"))
    for path in (outside, "../elsewhere", "escape", folder / "escape", "~"):
        _card_naming(folder, path)
        with pytest.raises(UserError, match=r"wav2vec2 folder named by the model card .* is outside .*model\.$"):
            load_model(folder)


def test_audio_encoder_is_the_common_base(tiny_wav2vec2_folder):
    assert isinstance(MelEncoder(), AudioEncoder)
    assert isinstance(Wav2Vec2Encoder(tiny_wav2vec2_folder[0]), AudioEncoder)
