"""The selection engine of another commit against this tree's, in one process.

    .venv/bin/python benchmarks/ab_selection.py [COMMIT] [--runs 5] [--cases 1600x1,1600x6,4096x1]

A machine's speed varies from one to the next (up to 3x), so a change's cost
is measured against an older engine run alternately in the same process: that
commit's ``envydepth_usd/selection.py`` (an engine of one module, before the
selection package) is loaded from git as a module and
timed ("old fast") beside this tree's fast and fine engines on the benchmark
probes (``tests/agreement_reference.py``). Each run: range encoding, stroke
rasterisation (this tree's, for all three) and ``select``, caches cleared.
Prints medians and the ratio to the old engine. Default commit: d89321e, the
engine of 2026-12-14, whose figures met the interactive targets.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
# the benchmark probes are the agreement tests' too: they live beside them
sys.path.insert(0, str(ROOT / "tests"))

from agreement_reference import probes, resample  # noqa: E402
from bench_selection import clear_caches  # noqa: E402
from envydepth_usd import selection as new  # noqa: E402
from envydepth_usd.strokes import rasterize_strokes  # noqa: E402


def load_engine(commit):
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:envydepth_usd/selection.py"],
                         capture_output=True, text=True, check=True).stdout
    # (an engine of one module, before the selection package: its imports
    # point at the package's kernels and work grid)
    src = (src.replace("from .latlong import", "from envydepth_usd.latlong import")
              .replace("from . import kernels", "from envydepth_usd.selection import kernels")
              .replace("from .workgrid import", "from envydepth_usd.selection.workgrid import"))
    mod = types.ModuleType("selection_at_" + commit)
    sys.modules[mod.__name__] = mod              # (dataclasses look their module up)
    exec(compile(src, mod.__name__, "exec"), mod.__dict__)
    return mod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("commit", nargs="?", default="d89321e")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--cases", default="1600x1,1600x6,4096x1",
                    help="WIDTHxLAYERS, comma-separated")
    args = ap.parse_args(argv)
    old = load_engine(args.commit)
    variants = [("old fast", old, "fast"), ("fast", new, "fast"), ("fine", new, "fine")]
    cases = [(int(c.split("x")[0]) // 2, int(c.split("x")[1])) for c in args.cases.split(",")]
    print(f"{args.commit} against this tree, median of {args.runs} runs (3 at 4096 wide)")
    for name, full, layers in probes():
        for h, k in cases:
            rad = resample(full, h)
            t = {v[0]: [] for v in variants}
            for _ in range(args.runs if h < 2000 else min(args.runs, 3)):
                for label, mod, engine in variants:
                    clear_caches()
                    if mod is old:
                        # the old engine's own caches (a copy of its module's internals)
                        mod._neighbourhood.cache_clear()
                        mod._calibrated_sigma_s.cache_clear()
                    t0 = time.perf_counter()
                    g = mod.range_guide(rad)
                    seeds = np.stack([rasterize_strokes(l.strokes, h, 2 * h) for l in layers[:k]])
                    mod.select(g, seeds, engine=engine)
                    t[label].append(time.perf_counter() - t0)
            med = {label: statistics.median(v) for label, v in t.items()}
            ref = med["old fast"]
            print(f"{name:22s} {2 * h}x{h}, {k} layer(s): "
                  + ", ".join(f"{label} {v:.3f} s ({v / ref:.2f}x)" for label, v in med.items()),
                  flush=True)


if __name__ == "__main__":
    main()
