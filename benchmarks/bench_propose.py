"""``envydepth propose``: its time at 1024x512, and what the proposal is worth.

    .venv/bin/python benchmarks/bench_propose.py [--runs 5] [--accuracy]

Speed: :func:`envydepth_usd.propose.propose` on 1024x512 probes (the
synthetic box room and street canyon; Debian blender-data's CC0 interior and
courtyard), median and spread of ``--runs`` runs in one process, after one
warm-up run (numba's compiled loops loaded). The baseline, in the same
process, is the selection engine's propagation of one layer (a single
include stroke, its seeds, guard and propagation: ``compute_selections``) on
the same probe: what one stroke costs in ``extract``.

``--accuracy``: for the synthetic rooms and the canyon (256x512, their true
camera height, no hand stroke), the mean absolute irradiance error at the
receivers of tests/test_propose.py, of ``propose`` + ``extract`` against
plain IBL's, and the estimated ceiling against the truth.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from envydepth_usd import synthetic  # noqa: E402
from envydepth_usd.annotations import parse_annotations  # noqa: E402
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.pipeline import compute_selections  # noqa: E402
from envydepth_usd.probe import read_probe  # noqa: E402
from envydepth_usd.propose import propose  # noqa: E402

WORLDS = Path("/usr/share/blender/datafiles/studiolights/world")


def probes():
    out = [("box room (synthetic)", synthetic.box_room().render(512, 1024)[0], 1.5),
           ("street canyon (synthetic)", synthetic.canyon_probe(512, supersample=1).radiance, 1.6)]
    for name in ("interior", "courtyard"):
        p = WORLDS / f"{name}.exr"
        if p.is_file():
            out.append((f"{name}.exr (blender-data)", np.asarray(read_probe(p).radiance), 1.5))
    return out


def one_stroke(rad):
    doc = parse_annotations({"format": "envydepth-annotations", "version": 1, "probe": "p.exr",
                             "layers": [{"name": "floor",
                                         "primitive": {"type": "horizontal_plane", "height": -1.5},
                                         "strokes": [{"mode": "include", "radius_deg": 3.0,
                                                      "points": [[0.1, 0.85], [0.4, 0.85]]}]}]})
    compute_selections(doc, rad)


def timed(fn, runs):
    fn()                                    # warm-up
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), max(ts)


def speed(runs):
    print("| probe (1024x512) | propose: median (min-max) | one-layer propagation | ratio |")
    print("| --- | --- | --- | --- |")
    for name, rad, h in probes():
        rad = np.ascontiguousarray(rad, dtype=np.float32)
        assert rad.shape[:2] == (512, 1024), rad.shape
        p = timed(lambda rad=rad, h=h: propose(rad, h), runs)
        b = timed(lambda rad=rad: one_stroke(rad), runs)
        print(f"| {name} | {p[0]:.2f} s ({p[1]:.2f}-{p[2]:.2f}) | {b[0]:.2f} s | {p[0] / b[0]:.1f} |")


def accuracy():
    from test_propose import errors, proposed
    print("| scene (256x512) | error: proposal / IBL (sum over receivers) | worst receiver | ceiling |")
    print("| --- | --- | --- | --- |")
    canyon = synthetic.canyon_probe(256)
    for name, scene, rad, kw in [
            ("box room", synthetic.box_room(), None, {}),
            ("polygon room", synthetic.polygon_room(), None, {}),
            ("street canyon", canyon.scene, canyon.radiance,
             {"receivers": [(-0.3, 0, 0), (-1.5, 0, 0), (0.5, 0, 0), (0, 1.5, 0), (0, -1.0, 0),
                            (0, 0, 1.0), (0, 0, -1.5), (-0.7, 0.7, 0.7)], "truth_height": 512})]:
        prop, rec, _ = proposed(scene, rad=rad)
        err = errors(scene, rec, **kw)
        c = prop.ceiling
        ceil = (f"{c.height:.3f} m ({c.low:.2f}-{c.high:.2f}; truth {scene.ceiling_y:g})"
                if c is not None else "none (exterior)")
        print(f"| {name} | {err[:, 0].sum() / err[:, 1].sum():.3f} | "
              f"{(err[:, 0] / err[:, 1]).max():.3f} | {ceil} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--accuracy", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EnvyDepthWarning)
    speed(args.runs)
    if args.accuracy:
        print()
        accuracy()


if __name__ == "__main__":
    main()
