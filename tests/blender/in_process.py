"""In-process bpy tests import the repository root as the package `threediface` (the extension id)
without running its register() code: the bridge reaches the engine by relative imports.

Importing this module sets that up; it is idempotent.
"""
import sys
import types
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]

if "threediface" not in sys.modules:
    _package = types.ModuleType("threediface")
    _package.__path__ = [str(REPO_ROOT)]
    sys.modules["threediface"] = _package
