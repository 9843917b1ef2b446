"""Shared fixtures: real CC0 probes from Debian's blender-data, tmp folders."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from ui_room import recovery_dir, room_probe  # noqa: F401  (the panel tests' fixtures)

#: Debian's blender-data ships the CC0 studio-light HDRIs here
#: (`scripts/setup.sh`, which `make test` runs, installs it).
BLENDER_WORLD_DIR = Path(os.environ.get(
    "ENVYDEPTH_BLENDER_WORLDS", "/usr/share/blender/datafiles/studiolights/world"))

REPO_ROOT = Path(__file__).resolve().parent.parent


def blender_world(name: str) -> Path:
    p = BLENDER_WORLD_DIR / name
    if not p.is_file():
        if os.environ.get("CI"):
            pytest.fail(f"{p} missing: the test command installs Debian's blender-data")
        pytest.skip(f"{p} missing: apt-get install blender-data")
    return p


@pytest.fixture
def courtyard_exr() -> Path:
    return blender_world("courtyard.exr")


@pytest.fixture
def interior_exr() -> Path:
    return blender_world("interior.exr")
