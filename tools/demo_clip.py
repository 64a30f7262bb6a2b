"""The sample clip `make demo` and the Blender flow tests animate: assets/audio/demo_speech.wav.

Spoken by flite's free "slt" voice (16 kHz mono, about 4 seconds). The file is committed;
`python -m tools.demo_clip` makes it again (installing flite with tools/apt_install.sh if needed).
"""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO_CLIP = ROOT / "assets" / "audio" / "demo_speech.wav"
TEXT = "Hello! I am the demo head. Watch my lips move as I speak."
VOICE = "slt"


def make_demo_clip(path: Path = DEMO_CLIP) -> Path:
    subprocess.run(["bash", str(ROOT / "tools" / "apt_install.sh"), "flite"], check=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["flite", "-voice", VOICE, "-t", TEXT, "-o", str(path)], check=True)
    return path


if __name__ == "__main__":
    print(make_demo_clip(Path(sys.argv[1]) if len(sys.argv) > 1 else DEMO_CLIP))
