"""Welding the emissive meshes where layers meet: the rules against no weld.

    .venv/bin/python benchmarks/bench_weld.py [--heights 128 256] [--receivers 24]
        [--truth-height 512] [--quadrature 512]

For the box room and the street canyon rendered at each height x 2 height
and extracted with their annotations (``envydepth_usd/representation_error.py``),
the RMS (max) relative luminance error at ``--receivers`` receivers
0.3-1.5 m from the probe centre against the scene's own irradiance, of the
lights representation and of the emissive one unwelded and welded at the
nearest and at the farthest of the layers' hits (``emissive/weld.py``);
and the meshes' open edges (edges only one face has, over all the layers:
the cracks, and the borders with pixels no mesh covers).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_emissive import commit, pct  # noqa: E402  (the same table's conventions)

from envydepth_usd.emissive import emissive_representation  # noqa: E402
from envydepth_usd.emissive.weld import open_edges  # noqa: E402
from envydepth_usd.lights import relative_errors  # noqa: E402
from envydepth_usd.proxy_light import proxy_irradiance, proxy_scene  # noqa: E402
from envydepth_usd.representation_error import (lights_irradiance, receivers,  # noqa: E402
                                                scene_case, true_irradiance)

RULES = (None, "nearest", "farthest")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heights", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--receivers", type=int, default=24)
    ap.add_argument("--truth-height", type=int, default=512)
    ap.add_argument("--quadrature", type=int, default=512)
    a = ap.parse_args(argv)
    print(f"commit {commit()}; receivers {a.receivers}, truth {a.truth_height} rows, "
          f"quadrature {a.quadrature} rows")
    print("| scene | probe | lights | unwelded | nearest | farthest | emissive / lights: "
          "unwelded, nearest, farthest | open edges: unwelded, nearest |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in ("room", "canyon"):
        for h in a.heights:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                case = scene_case(name, h)
            pts, nrm = receivers(case, a.receivers)
            truth = true_irradiance(case.scene, pts, nrm, a.truth_height, suns=case.recon.suns)
            lights = relative_errors(lights_irradiance(case.recon, pts, nrm), truth)
            errs, edges = [], []
            for rule in RULES:
                rep = emissive_representation(case.recon, weld=rule)
                e = proxy_irradiance(proxy_scene(rep), pts, nrm, suns=tuple(case.recon.suns),
                                     height=a.quadrature)
                errs.append(relative_errors(e, truth))
                edges.append(open_edges(rep.surfaces))
            ratios = ", ".join(f"{e[1] / lights[1]:.2f}" for e in errs)
            print(f"| {name} | {2 * h}×{h} | {pct(lights)} | "
                  + " | ".join(pct(e) for e in errs)
                  + f" | {ratios} | {edges[0]}, {edges[1]} |", flush=True)


if __name__ == "__main__":
    main()
