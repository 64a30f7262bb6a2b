"""In-process bpy tests import the repository root as the package `threediface` (the extension id)
without running its register() code: the bridge reaches the engine by relative imports.

Importing this module sets that up; it is idempotent. `threediface.operators` is a bare package
too, so a test imports one operator module without its __init__ importing all the others.
"""
import sys
import types
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]

if "threediface" not in sys.modules:
    _package = types.ModuleType("threediface")
    _package.__path__ = [str(REPO_ROOT)]
    sys.modules["threediface"] = _package
if "threediface.operators" not in sys.modules:
    _operators = types.ModuleType("threediface.operators")
    _operators.__path__ = [str(REPO_ROOT / "operators")]
    sys.modules["threediface.operators"] = _operators
