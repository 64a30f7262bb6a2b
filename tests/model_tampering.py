"""Damaging a saved model folder on purpose, for the bad-input tests (engine and Blender)."""
import json
import os

from safetensors.torch import load_file, save_file


def edit_card(folder, change):
    """Apply `change(card_dict)` to the folder's card.json."""
    path = folder / "card.json"
    card = json.loads(path.read_text())
    change(card)
    path.write_text(json.dumps(card))


def rewrite_weights(folder, change):
    """Apply `change(tensors)` to the weights; the card's checksum goes, so loading reaches them."""
    edit_card(folder, lambda card: card.pop("weights_sha256"))
    tensors = load_file(str(folder / "weights.safetensors"))
    change(tensors)
    save_file(tensors, str(folder / "weights.safetensors"))


class RunsCode:
    """Unpickling this runs a shell command that creates `marker`."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))
