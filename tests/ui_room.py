"""What the panel's Qt tests share: the synthetic box room as a probe file
(known surfaces: ``Room.render`` gives each pixel's surface id), 256x128,
and a recovery folder of each test's own. The fixtures are registered by
``conftest.py``; a module that wants the recovery folder for every test
says ``pytestmark = pytest.mark.usefixtures("recovery_dir")``."""

from __future__ import annotations

import pytest

from envydepth_usd import synthetic
from envydepth_usd.probe import write_probe_exr

H, W = 128, 256

#: How long a test waits for an event (ms): generous, so a loaded machine
#: only makes a test slower, never fails it; a test that passes never waits
#: it out.
WAIT_MS = 120_000


@pytest.fixture(scope="module")
def room_probe(tmp_path_factory):
    room = synthetic.box_room()
    rad, _, sid = room.render(H, W, supersample=2)
    path = tmp_path_factory.mktemp("probe") / "room.exr"
    write_probe_exr(path, rad)
    return path, sid


@pytest.fixture
def recovery_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("ENVYDEPTH_RECOVERY_DIR", str(tmp_path / "recovery"))
    return tmp_path / "recovery"
