"""The stage write's own authoring of another commit against this tree's, in one process.

    .venv/bin/python benchmarks/ab_authoring.py [COMMIT] [--runs 7] [--width 1600]

The write's Python around USD (the lights' usda text, the proxy mesh and its
quads, the VPL points) is a few tenths of a second in a write of several
seconds on a machine whose speed varies from one run to the next, so it is
measured alone, against that commit's ``envydepth_usd/usd/geometry.py`` and
``envydepth_usd/usd/lights_text.py`` loaded from git as modules, alternately in
this process: on the synthetic box room with six layers (``bench_write``'s
case), at the default light budget. Each run authors every layer's
``Proxy`` and ``VPLs`` into a fresh in-memory stage and builds and parses
the ``Lights`` text (:func:`.usd.lights.lights_layer`); the light-budget
reduction is done once beforehand (the same code for both). Prints the
median of each step and the ratio this tree / COMMIT; checks once that both
author the same values (the stage-equality test is the full check). Default
commit: 91eb140, before the compiled quads, widths and extents.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import envydepth_usd.usd  # noqa: E402,F401  (registers the schema first)
from bench_write import room_case  # noqa: E402
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.lights import DEFAULT_BUDGET, allocate_budget, reduce_vpls  # noqa: E402
from envydepth_usd.usd import geometry, lights, lights_text  # noqa: E402
from envydepth_usd.usd.finite import FiniteChecks  # noqa: E402
from pxr import Sdf, Usd  # noqa: E402


def load_module(commit: str, name: str):
    """``envydepth_usd/usd/<name>.py`` of ``commit`` as a module of the
    ``envydepth_usd.usd`` package (its relative imports are this tree's)."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:envydepth_usd/usd/{name}.py"],
                         capture_output=True, text=True, check=True).stdout
    full = f"envydepth_usd.usd.{name}_at_{commit}"
    spec = importlib.util.spec_from_loader(full, loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "envydepth_usd.usd"
    sys.modules[full] = mod
    exec(compile(src, full, "exec"), mod.__dict__)
    return mod


def author(geo, text, recon, sets):
    """Seconds of each step: the lights' text (and its parse), the proxies, the points."""
    t = {}
    t0 = time.perf_counter()
    entries = [(Sdf.Path(f"/EnvyDepth/Layers/L{i}/Lights"), s) for i, s in enumerate(sets)]
    spent = [0.0]

    def timed_text(*a):
        t1 = time.perf_counter()
        out = text.lights_prim_text(*a)
        spent[0] += time.perf_counter() - t1
        return out

    original = lights.lights_prim_text
    lights.lights_prim_text = timed_text
    try:
        bulk = lights.lights_layer(entries, [])
    finally:
        lights.lights_prim_text = original
    t["lights text + parse"] = time.perf_counter() - t0
    t["  of which the text"] = spent[0]
    stage = Usd.Stage.CreateInMemory()
    checks = FiniteChecks()
    height, width = np.asarray(recon.residual).shape[:2]
    t["proxy mesh"] = t["VPL points"] = 0.0
    for i, lr in enumerate(recon.local_layers):
        vpls = lr.vpls
        positions = np.asarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
        normals = np.asarray(vpls.normals, dtype=np.float64).reshape(-1, 3)
        points = geo.vec3f(positions)
        t0 = time.perf_counter()
        geo.author_proxy(stage, f"/L{i}/Proxy", vpls, (height, width), positions, points, checks)
        t1 = time.perf_counter()
        geo.author_vpls(stage, f"/L{i}/VPLs", vpls, positions, normals, points, checks)
        t["VPL points"] += time.perf_counter() - t1
        t["proxy mesh"] += t1 - t0
    t["all"] = t["lights text + parse"] + t["proxy mesh"] + t["VPL points"]
    return t, stage, bulk


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("commit", nargs="?", default="91eb140")
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--width", type=int, default=1600)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EnvyDepthWarning)
    old = (load_module(args.commit, "geometry"), load_module(args.commit, "lights_text"))
    new = (geometry, lights_text)
    name, recon = room_case(args.width)
    shares = allocate_budget([lr.vpls for lr in recon.local_layers], DEFAULT_BUDGET)
    sets = [reduce_vpls(lr.vpls, max(s, 1)) for lr, s in zip(recon.local_layers, shares)]
    # the same values, once (and the compiler warm)
    (_, a, la), (_, b, lb) = author(*old, recon, sets), author(*new, recon, sets)
    same = la.layer.ExportToString() == lb.layer.ExportToString()
    for path in ("/L2/Proxy", "/L2/VPLs"):
        pa, pb = a.GetPrimAtPath(path), b.GetPrimAtPath(path)
        for attr in pa.GetAttributes():
            va, vb = attr.Get(), pb.GetAttribute(attr.GetName()).Get()
            same &= np.asarray(va).tobytes() == np.asarray(vb).tobytes() if va is not None else True
    times = {"old": [], "new": []}
    for _ in range(args.runs):
        for label, mods in (("old", old), ("new", new)):
            times[label].append(author(*mods, recon, sets)[0])
    print(f"{name}, {recon.vpl_count():,} VPLs, {sum(len(s) for s in sets)} lights: "
          f"{args.commit} against this tree, median of {args.runs} runs, same values: "
          f"{'yes' if same else 'NO'}")
    print(f"  {'step':<22} {args.commit:>9} {'this tree':>10} {'ratio':>6}")
    for step in times["old"][0]:
        mo = statistics.median(t[step] for t in times["old"])
        mn = statistics.median(t[step] for t in times["new"])
        print(f"  {step:<22} {mo:8.3f}s {mn:9.3f}s {mn / mo:6.2f}")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
