"""Installs the Debian TTS packages the corpus needs (flite, festival + voices, espeak-ng, sox).

Never MBROLA voices: they are non-free and non-commercial.
"""
from __future__ import annotations

import os
import subprocess

DEBIAN_PACKAGES = (
    "flite", "festival", "festvox-us-slt-hts", "festvox-kallpc16k", "festvox-kdlpc16k",
    "espeak-ng", "libespeak-ng1", "sox", "libsox-fmt-all",
)


def missing_packages(packages=DEBIAN_PACKAGES) -> list[str]:
    missing = []
    for package in packages:
        result = subprocess.run(["dpkg-query", "-W", "-f=${Status}", package],
                                capture_output=True, text=True)
        if "install ok installed" not in result.stdout:
            missing.append(package)
    return missing


def ensure_tts_installed() -> None:
    missing = missing_packages()
    if not missing:
        return
    sudo = [] if os.geteuid() == 0 else ["sudo"]
    print(f"corpus: installing {' '.join(missing)}", flush=True)
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    subprocess.run(sudo + ["apt-get", "update", "-qq"], check=True, env=env)
    subprocess.run(sudo + ["apt-get", "install", "-y", "-qq", *missing], check=True, env=env)
