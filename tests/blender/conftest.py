"""Blender tests import their helpers (extension_sandbox, layout_probe) from this folder."""
import sys
from pathlib import Path

HELPERS = str(Path(__file__).resolve().parent)
if HELPERS not in sys.path:
    sys.path.insert(0, HELPERS)
