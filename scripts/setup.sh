#!/usr/bin/env bash
# Set up everything EnvyDepth-USD needs on a fresh Debian/Ubuntu machine:
# the system libraries (apt-get, only those missing), the CC0 test probes
# (Debian's blender-data), and the Python virtual environment in .venv/.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}

# System packages: Qt's offscreen platform needs these libraries (most images
# have them); blender-data ships the real captured HDRIs used by the tests
# and benchmarks (read from /usr/share/blender/datafiles/studiolights/world).
APT_PACKAGES="blender-data libegl1 libgl1 libglib2.0-0 libxkbcommon0 libfontconfig1 libdbus-1-3 fonts-dejavu-core"
missing=""
for p in $APT_PACKAGES; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
    if command -v apt-get >/dev/null 2>&1; then
        SUDO=""
        [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        echo "setup: installing system packages:$missing" >&2
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
    else
        echo "setup: warning: no apt-get; please install:$missing" >&2
    fi
fi

stamp=.venv/.envydepth-installed
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv" >&2
    "$PYTHON" -m venv .venv
fi
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "setup: installing Python packages into .venv" >&2
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e ".[dev]"
    # numba's kernels compile once into its cache (about 8 s): here, not on
    # the first selection
    .venv/bin/python -m envydepth_usd.selection.warmup >&2
    touch "$stamp"
fi
