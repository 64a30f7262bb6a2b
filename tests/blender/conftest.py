"""Blender tests: helpers (extension_sandbox, layout_probe) import from this folder, and every test
here counts as a `blender` test, so `make test` reruns all of them on Blender 4.5."""
import sys
from pathlib import Path

import pytest

HELPERS = Path(__file__).resolve().parent
if str(HELPERS) not in sys.path:
    sys.path.insert(0, str(HELPERS))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if HELPERS in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.blender)


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> Path:
    """The small random ARKit model (snippets.save_tiny_model); modules may define their own."""
    pytest.importorskip("torch")
    from snippets import save_tiny_model

    return save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")
