"""Per-stage time of the extraction at 1024x512 and 2048x1024 (median of 3).

    .venv/bin/python benchmarks/bench_extract.py [--runs 3] [--sizes 1024 2048]

Probes: the synthetic box room (6 layers: window, lamp, floor, ceiling, walls,
and a distant catch-all) and Debian blender-data's CC0 courtyard (4 layers),
resampled to each size; and a fully local 1024x512 case (every pixel a VPL on
a floor or a ceiling, 524,288 VPLs, built without the pipeline) for the USD
write alone. Stages: strokes + selection (sub-sampled engine), primitives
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
    from envydepth_usd.resources import sample_annotations
    ann = load_annotations(sample_annotations("courtyard"))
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


def fully_local_case(h=512, w=1024):
    """A reconstruction whose every pixel is a VPL: the top half on a
    ceiling, the bottom half on a floor (the stage write's worst case)."""
    from envydepth_usd.latlong import pixel_directions, pixel_solid_angles
    from envydepth_usd.reconstruction import LayerResult, Reconstruction
    from envydepth_usd.vpl import make_vpls
    rng = np.random.default_rng(0)
    radiance = rng.uniform(0.1, 2.0, size=(h, w, 3)).astype(np.float32)
    ann = parse_annotations({
        "format": "envydepth-annotations", "version": 1, "probe": "p.exr",
        "layers": [{"name": "ceiling", "primitive": {"type": "horizontal_plane", "height": 2.0}},
                   {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5}}]})
    dirs, omega = pixel_directions(h, w), pixel_solid_angles(h, w)
    top = np.zeros((h, w), bool)
    top[: h // 2] = True
    layers = []
    for lay, mask, height in ((ann.layers[0], top, 2.0), (ann.layers[1], ~top, -1.5)):
        r, c = np.nonzero(mask)
        d = dirs[r, c]
        n = np.broadcast_to((0.0, -np.sign(height), 0.0), d.shape).copy()
        vpls = make_vpls(d, height / d[:, 1], n, radiance[r, c].astype(np.float64),
                         omega[r, c], np.stack([r, c], axis=1))
        layers.append(LayerResult(layer=lay, selection=mask, local=mask, vpls=vpls))
    return Reconstruction(annotations=ann, radiance=radiance, residual=np.zeros_like(radiance),
                          owner=np.where(top, 0, 1), layers=layers)


def time_fully_local(runs):
    rec = fully_local_case()
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            t0 = time.perf_counter()
            usd.write_stage(rec, Path(tmp) / "big.usdc")
            times.append(time.perf_counter() - t0)
    return times, rec.vpl_count()


def baseline_exact_per_iteration():
    """Seconds per pass of the paper's filter with the full kernel, per N^2."""
    rad, _, _ = synthetic.box_room().render(32, 64)
    g = sel.range_guide(rad)
    s = np.zeros((32, 64))
    s[28, :] = 1
    s[16, :] = -1
    t0 = time.perf_counter()
    sel.propagate_exact(g, s, iterations=200)
    return (time.perf_counter() - t0) / (2048 ** 2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048])
    args = ap.parse_args(argv)
    times, nvpl = time_fully_local(args.runs)
    print(f"1024x512 fully local ({nvpl:,} VPLs), USD write alone: "
          f"{statistics.median(times):.3f} s (spread {max(times) - min(times):.3f} s)\n")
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
                  f"-> sub-sampled engine speed-up about {est / sel_t:,.0f}x (estimated)")


if __name__ == "__main__":
    main()
