#!/usr/bin/env bash
# Development environments, made from nothing and quick when already made:
#   .venv    Blender 5.0 (bpy module) + engine + test tools   <- requirements/dev.txt
#   .venv45  Blender 4.5 LTS, same pins with bpy replaced      <- requirements/blender45.txt
# Each environment keeps a stamp of the exact requirement set it was installed from; a matching
# stamp skips pip entirely, so a second run takes about a second.
set -euo pipefail
cd "$(dirname "$0")/.."

# bpy 4.5 and 5.0 wheels exist for CPython 3.11 only.
PYTHON=${PYTHON:-$(command -v python3.11 || command -v python3)}
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    echo "setup: need Python 3.11 for the bpy module, found $("$PYTHON" --version)" >&2
    exit 1
fi

# Shared libraries the bpy module links against that a minimal Debian may lack.
BPY_RUNTIME_DEBS=(libx11-6 libxrender1 libxxf86vm1 libxfixes3 libxi6 libxkbcommon0 libsm6 libxext6 libgl1)

# requirement_set OVERRIDE_FILE: dev.txt with every package named in OVERRIDE_FILE replaced.
requirement_set() {
    local override=${1:-}
    if [ -z "$override" ]; then
        cat requirements/dev.txt
        return
    fi
    local names
    names=$(grep -Eo '^[A-Za-z0-9_.-]+' "$override" | paste -sd'|')
    grep -Ev "^(${names})([=<>!~ ]|$)" requirements/dev.txt
    grep -Ev '^\s*(#|$)' "$override"
}

check_imports() {
    "$1/bin/python" -c 'import bpy, numpy, torch, soundfile, soxr, safetensors, pytest, hypothesis'
}

make_env() {
    local env=$1 override=${2:-}
    local reqs="$env/setup-requirements.txt" stamp="$env/.setup-stamp" wanted
    wanted=$( { requirement_set "$override"; "$PYTHON" --version; } | sha256sum | cut -d' ' -f1)
    if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$wanted" ] && [ -x "$env/bin/python" ]; then
        echo "setup: $env is up to date"
        return
    fi
    echo "setup: installing $env (this takes a few minutes the first time)"
    [ -x "$env/bin/python" ] || "$PYTHON" -m venv "$env"
    requirement_set "$override" > "$reqs"
    # This machine's pip configuration names index folders that may be absent; pip warns once per
    # package about each, which buries real messages.
    "$env/bin/python" -m pip install --quiet --disable-pip-version-check -r "$reqs" \
        2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
    if ! check_imports "$env" 2>/dev/null; then
        tools/apt_install.sh "${BPY_RUNTIME_DEBS[@]}"
        check_imports "$env"
    fi
    echo "$wanted" > "$stamp"
    echo "setup: $env ready ($("$env/bin/python" -c 'import bpy; print("Blender", bpy.app.version_string)'))"
}

make_env .venv
make_env .venv45 requirements/blender45.txt
