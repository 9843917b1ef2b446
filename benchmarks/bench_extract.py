"""Per-stage time of the extraction at 1024x512 and 2048x1024 (median of 3).

    .venv/bin/python benchmarks/bench_extract.py [--runs 3] [--sizes 1024 2048]

Probes: the synthetic box room (6 layers: window, lamp, floor, ceiling, walls,
and a distant catch-all) and Debian blender-data's CC0 courtyard (4 layers),
resampled to each size. Stages: strokes + selection (fast engine), primitives
and VPLs, residual, USD write (.usdc). The baseline printed beside the fast
selection is the paper's straightforward filter (same kernel and iteration
count, vectorised numpy, full resolution) timed on a 64x32 probe, where it
is feasible, scaled by its O(N^2) cost (an estimate, labelled as such).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envydepth_usd import synthetic  # noqa: E402
from envydepth_usd.annotations import load_annotations, parse_annotations  # noqa: E402
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.pipeline import extract  # noqa: E402
from envydepth_usd.probe import probe_from_array, read_probe  # noqa: E402
from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd import usd  # noqa: E402


def room_case(width):
    room = synthetic.box_room()
    rad, _, _ = room.render(width // 2, width)
    doc = synthetic.room_annotation(room, window_distance=3.0)
    doc["layers"].append({"name": "rest", "primitive": {"type": "distant"},
                          "strokes": [{"mode": "include", "radius_deg": 2.0, "points": [[0.5, 0.5]]}]})
    return "room (6 layers)", probe_from_array(rad), parse_annotations(doc)


def courtyard_case(width):
    from skimage.transform import resize
    path = Path("/usr/share/blender/datafiles/studiolights/world/courtyard.exr")
    if not path.is_file():
        return None
    p = read_probe(path)
    rad = np.asarray(p.radiance)
    if rad.shape[1] != width:
        rad = resize(rad, (width // 2, width), order=1, anti_aliasing=width < rad.shape[1]).astype(np.float32)
    ann = load_annotations(ROOT / "sample_stages" / "courtyard" / "courtyard.json")
    return f"courtyard ({len(ann.layers)} layers, real)", probe_from_array(rad), ann


def time_case(name, probe, ann, runs):
    stages = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", EnvyDepthWarning)
                t0 = time.perf_counter()
                rec = extract(ann, probe=probe)
                total = time.perf_counter() - t0
                t1 = time.perf_counter()
                usd.write_stage(rec, Path(tmp) / "bench.usdc")
                t_usd = time.perf_counter() - t1
            for k, v in rec.timings.items():
                stages.setdefault(k, []).append(v)
            stages.setdefault("usd write", []).append(t_usd)
            stages.setdefault("total", []).append(total + t_usd)
    return stages, rec.vpl_count()


def baseline_exact_per_iteration():
    """Seconds per pass of the paper's filter with the full kernel, per N^2."""
    rad, _, _ = synthetic.box_room().render(32, 64)
    g = sel.range_guide(rad)
    s = np.zeros((32, 64)); s[28, :] = 1; s[16, :] = -1
    t0 = time.perf_counter()
    sel.propagate_exact(g, s, iterations=200)
    return (time.perf_counter() - t0) / (2048 ** 2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048])
    args = ap.parse_args(argv)
    per_n2 = baseline_exact_per_iteration()
    print(f"baseline (paper's filter, full kernel, 200 passes): {per_n2 * 1e9:.3f} s per 10^9 pixel pairs")
    for width in args.sizes:
        for make in (room_case, courtyard_case):
            case = make(width)
            if case is None:
                print(f"{width}x{width // 2}: courtyard skipped (apt-get install blender-data)")
                continue
            name, probe, ann = case
            stages, nvpl = time_case(name, probe, ann, args.runs)
            print(f"\n{width}x{width // 2} {name}: {nvpl} VPLs, median of {args.runs} runs")
            for k, v in stages.items():
                med = statistics.median(v)
                spread = max(v) - min(v)
                print(f"  {k:<12} {med:8.3f} s  (spread {spread:.3f} s)")
            n = width * width // 2
            est = per_n2 * n * n
            sel_t = statistics.median(stages["selection"])
            print(f"  baseline selection estimate at this size: {est:,.0f} s "
                  f"-> fast engine speed-up about {est / sel_t:,.0f}x (estimated)")


if __name__ == "__main__":
    main()
