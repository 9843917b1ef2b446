"""Each command imports what it runs: ``envydepth --help`` and ``info`` start
without the selection engine (numba, scipy), and ``--help`` without numpy,
pxr or OpenImageIO (their start-up time: benchmarks/bench_extract.py)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import json, sys
from envydepth_usd.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
sys.stdout.flush()
print("MODULES=" + json.dumps(sorted(sys.modules)))
"""


def _modules(*args):
    r = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stdout.splitlines() if x.startswith("MODULES="))
    return r.stdout, set(json.loads(line[len("MODULES="):]))


def _roots(modules):
    return {m.split(".")[0] for m in modules}


@pytest.mark.parametrize("args", [["--help"], ["extract", "--help"], ["--version"]])
def test_help_imports_no_engine_numpy_pxr_or_openimageio(args):
    out, mods = _modules(*args)
    assert "envydepth" in out
    heavy = {"numba", "pxr", "OpenImageIO", "numpy", "scipy", "PySide6"} & _roots(mods)
    assert not heavy, heavy
    assert not {m for m in mods if m.startswith("envydepth_usd.selection")}


def test_info_imports_pxr_but_not_the_selection_engine():
    stage = ROOT / "sample_stages" / "room" / "room_256.usdc"
    out, mods = _modules("info", str(stage))
    assert "local layers" in out
    assert "pxr" in _roots(mods)
    assert not {"numba", "scipy", "PySide6"} & _roots(mods)
    assert not {m for m in mods if m.startswith("envydepth_usd.selection")}
