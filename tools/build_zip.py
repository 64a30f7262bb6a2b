"""Build the installable extension zip with Blender's own builder: `python tools/build_zip.py [DIR]`."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "blender"))
from extension_sandbox import build_extension_zip  # noqa: E402

if __name__ == "__main__":
    output_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
    output_dir.mkdir(parents=True, exist_ok=True)
    print(build_extension_zip(output_dir))
