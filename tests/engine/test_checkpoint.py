import json
import re

import pytest
import torch
from safetensors.torch import load_file, save_file

from engine.core.errors import UserError
from engine.models.checkpoint import load_model, save_model


@pytest.fixture
def saved(tmp_path, make_model):
    model = make_model()
    for p in model.face.parameters():
        torch.nn.init.normal_(p, std=0.1)
    save_model(model, tmp_path / "m", {"training": {"note": "test"}})
    return model, tmp_path / "m"


def test_round_trip_restores_weights_card_and_layout(saved):
    model, folder = saved
    back = load_model(folder)
    assert back.layout == model.layout and back.styles == model.styles
    for name, module in model.modules().items():
        for (k, v), (k2, v2) in zip(module.state_dict().items(), back.modules()[name].state_dict().items()):
            assert k == k2 and torch.equal(v, v2)
    card = json.loads((folder / "card.json").read_text())
    assert card["format_version"] == 1 and card["fps"] == 30.0 and card["training"] == {"note": "test"}
    assert card["encoder"]["kind"] == "mel"


def test_missing_folder_and_files(tmp_path, saved):
    _, folder = saved
    with pytest.raises(UserError, match="does not exist"):
        load_model(tmp_path / "nothing")
    (folder / "weights.safetensors").unlink()
    with pytest.raises(UserError, match="missing"):
        load_model(folder)


def test_truncated_weights_are_refused(saved):
    _, folder = saved
    path = folder / "weights.safetensors"
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(UserError, match="damaged"):
        load_model(folder)


def test_truncated_weights_without_checksum_are_refused(saved):
    _, folder = saved
    card = json.loads((folder / "card.json").read_text())
    card.pop("weights_sha256")
    (folder / "card.json").write_text(json.dumps(card))
    path = folder / "weights.safetensors"
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(UserError, match="damaged"):
        load_model(folder)


def test_newer_format_version_is_refused(saved):
    _, folder = saved
    card = json.loads((folder / "card.json").read_text())
    card["format_version"] = 99
    (folder / "card.json").write_text(json.dumps(card))
    with pytest.raises(UserError, match="newer version"):
        load_model(folder)


def _rewrite_weights(folder, change):
    card = json.loads((folder / "card.json").read_text())
    card.pop("weights_sha256")
    (folder / "card.json").write_text(json.dumps(card))
    tensors = load_file(str(folder / "weights.safetensors"))
    change(tensors)
    save_file(tensors, str(folder / "weights.safetensors"))


def test_non_finite_weights_are_refused(saved):
    _, folder = saved
    _rewrite_weights(folder, lambda t: t["face.out.bias"].fill_(float("nan")))
    with pytest.raises(UserError, match="non-finite"):
        load_model(folder)


def test_mismatched_shapes_are_refused(saved):
    _, folder = saved
    def grow(t):
        t["face.out.bias"] = torch.zeros(7)
    _rewrite_weights(folder, grow)
    with pytest.raises(UserError, match="do not match"):
        load_model(folder)


def test_damaged_card_is_refused(saved):
    _, folder = saved
    (folder / "card.json").write_text("{not json")
    with pytest.raises(UserError, match="damaged"):
        load_model(folder)
    (folder / "card.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(UserError, match="not a 3DiFACE model"):
        load_model(folder)


def test_a_pickle_named_like_weights_is_never_executed(tmp_path, saved):
    import os
    import pickle

    _, folder = saved
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    (folder / "weights.safetensors").write_bytes(pickle.dumps(Evil()))
    with pytest.raises(UserError):
        load_model(folder)
    assert not marker.exists()


# --- The card's schema: checked before any network is built -----------------------------------

def _edit(folder, change):
    card = json.loads((folder / "card.json").read_text())
    change(card)
    (folder / "card.json").write_text(json.dumps(card))


BAD_CARDS = {
    "weights_a_number": (lambda c: c.update(weights=7), "weights is 7, not text"),
    "weights_null": (lambda c: c.update(weights=None), "weights is null, not text"),
    "weights_absolute": (lambda c: c.update(weights="/etc/passwd"), "weights is an absolute path"),
    "negative_blocks": (lambda c: c["face"]["config"].update(res_blocks=-2), "face.config.res_blocks is -2, less than 0"),
    "zero_channels": (lambda c: c["head"]["config"].update(ch=0), "head.config.ch is 0, less than 1"),
    "channels_as_text": (lambda c: c["face"]["config"].update(ch="64"), "face.config.ch is '64', not a whole number"),
    "huge_channels": (lambda c: c["face"]["config"].update(ch=10**7), "face.config.ch is 10000000, more than 1024"),
    "absurd_levels": (lambda c: c["face"]["config"].update(mults=[2] * 40), "face.config.mults has 40 entries"),
    "huge_encoder": (lambda c: c["encoder"].update(channels=10**6), "encoder.channels is 1000000, more than 512"),
    "short_norm": (lambda c: c["face"]["norm"]["mean"].pop(), "face.norm.mean has 2 values, but the layout has 3"),
    "norm_of_text": (lambda c: c["head"]["norm"].update(std=["a", "b", "c"]), "head.norm.std holds something"),
    "layout_a_list": (lambda c: c.update(layout=[1, 2]), "layout is [1, 2], not a JSON object"),
    "no_face_channels": (lambda c: c["layout"].update(face=[]), "layout.face has 0 channels"),
    "fps_tiny": (lambda c: c.update(fps=1e-9), "fps is 1e-09, but this engine runs models at 30 fps"),
    "sampler_steps": (lambda c: c.update(sampler={"steps": 10**9}), "sampler.steps is 1000000000, more than 1000"),
    "styles_not_a_list": (lambda c: c.update(styles="a"), "styles is 'a', not a list"),
}


@pytest.mark.parametrize("kind", BAD_CARDS)
def test_a_bad_card_field_is_one_sentence_naming_it_before_any_network_is_built(saved, monkeypatch, kind):
    import engine.models.checkpoint

    _, folder = saved
    change, fragment = BAD_CARDS[kind]
    _edit(folder, change)
    monkeypatch.setattr(engine.models.checkpoint, "_networks", lambda *a: pytest.fail("a network was built"))
    with pytest.raises(UserError, match=re.escape(fragment)) as caught:
        load_model(folder)
    message = str(caught.value)
    assert message.startswith(f"The model card in {folder} is invalid: ") and message.endswith(".")
    assert "\n" not in message


def test_a_card_describing_a_giant_network_is_sized_on_the_meta_device_only(saved, monkeypatch):
    import engine.models.checkpoint

    _, folder = saved
    _edit(folder, lambda c: c["face"]["config"].update(ch=1024, mults=[16, 16]))  # 14 billion parameters
    devices = []
    build = engine.models.checkpoint._networks

    def spy(*args):
        devices.append(torch.empty(0).device.type)
        return build(*args)

    monkeypatch.setattr(engine.models.checkpoint, "_networks", spy)
    with pytest.raises(UserError, match=r"describes networks of \d+ million parameters, more than the 50 million"):
        load_model(folder)
    assert devices == ["meta"], "the real networks were built"


def test_the_weights_path_stays_inside_the_model_folder_and_the_refusal_hides_existence(saved, tmp_path):
    _, folder = saved
    secret = tmp_path / "secret.safetensors"
    secret.write_bytes((folder / "weights.safetensors").read_bytes())  # loadable, were it allowed
    (folder / "link.safetensors").symlink_to(secret)
    messages = []
    for name in ("../secret.safetensors", "../nothing-here.safetensors", "link.safetensors"):
        _edit(folder, lambda c: (c.pop("weights_sha256", None), c.update(weights=name)))
        with pytest.raises(UserError, match="is outside") as caught:
            load_model(folder)
        messages.append(str(caught.value).replace(name, "NAME"))
    assert messages[0] == messages[1] == messages[2], messages


def test_a_card_that_is_a_fifo_or_a_link_to_dev_zero_is_refused_without_reading_it(saved):
    import os

    _, folder = saved
    card = folder / "card.json"
    card.unlink()
    os.mkfifo(card)  # reading it would block forever
    with pytest.raises(UserError, match=r"card.json' is a named pipe \(FIFO\), not a regular file"):
        load_model(folder)
    card.unlink()
    card.symlink_to("/dev/zero")  # reading it would never end
    with pytest.raises(UserError, match="card.json' is a device, not a regular file"):
        load_model(folder)
