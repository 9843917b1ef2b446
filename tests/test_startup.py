"""Each command imports what it runs: ``envydepth --help`` and ``info`` start
without the selection engine (numba, scipy), ``--help`` without numpy, pxr
or OpenImageIO, and ``info`` with pxr alone: no stage writer, no
OpenImageIO, and numpy only for a layer of two million VPLs or more (their
start-up time: benchmarks/bench_extract.py)."""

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


#: What writes a stage, and the engines: ``info`` only reads.
WRITER = {"envydepth_usd.usd.author", "envydepth_usd.usd.lights", "envydepth_usd.usd.lights_text",
          "envydepth_usd.usd.geometry", "envydepth_usd.usd.emissive", "envydepth_usd.usd.residual",
          "envydepth_usd.usd.finite", "envydepth_usd.lights", "envydepth_usd.lightcuts",
          "envydepth_usd.vpl", "envydepth_usd.pipeline", "envydepth_usd.export",
          "envydepth_usd.timing", "envydepth_usd.emissive"}


#: What selecting a representation in the file needs of the writer: the
#: variant set's module (and the few it imports, numpy among them).
SWITCH = {"envydepth_usd.usd.emissive", "envydepth_usd.usd.geometry", "envydepth_usd.usd.residual",
          "envydepth_usd.usd.finite", "numpy"}


@pytest.mark.parametrize("args, allowed", [([], set()), (["--representation", "lights"], SWITCH)],
                         ids=["info", "info-representation"])
def test_info_imports_the_reader_alone(args, allowed):
    stage = ROOT / "sample_stages" / "room" / "room_256.usdc"   # selects lights: not rewritten
    out, mods = _modules("info", str(stage), *args)
    assert "local layers" in out and "emissive: " in out and "x128, " in out   # texture sizes
    assert "pxr" in _roots(mods) and "envydepth_usd.usd.read" in mods
    heavy = {"numba", "scipy", "PySide6", "numpy", "OpenImageIO"} - allowed
    assert not heavy & _roots(mods), heavy & _roots(mods)
    assert not {m for m in mods if m.startswith("envydepth_usd.selection")}
    assert not (WRITER - allowed) & mods, sorted((WRITER - allowed) & mods)
    pxr = {m.split(".")[1] for m in mods if m.startswith("pxr.")}
    assert {"Usd", "UsdGeom", "UsdLux"} <= pxr      # the viewer's and the utilities' are not
    assert not {"UsdUtils", "UsdImaging", "UsdImagingGL", "UsdAppUtils", "Usdviewq", "Glf"} & pxr


def test_the_readers_schema_attributes_are_the_writers():
    # The stage's names live in usd/names.py, which the writer imports too;
    # only the schema attributes are listed twice (the writer's with their
    # types), and they must not drift apart.
    from envydepth_usd.usd import author, names
    assert names.SCHEMA_ATTRIBUTE_NAMES == tuple(author.SCHEMA_ATTRIBUTES)
