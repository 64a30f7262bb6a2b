import json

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
