"""Shared test setup: the repository root is importable, so `import engine` works, and so are the
helpers in this folder (model_tampering)."""
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
for folder in (REPO_ROOT, REPO_ROOT / "tests"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
