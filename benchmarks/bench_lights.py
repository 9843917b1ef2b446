"""Renderer-facing lights against the full VPL set, per variant and budget.

    .venv/bin/python benchmarks/bench_lights.py [--height 256] [--budgets 256 1024 4096 16384]

For each probe (the synthetic box room and the real courtyard sample) the
stage is written with ``write_stage(..., lights=N)``, every variant is read
back from the file (``usd.lights.read_lights``: what is measured is what was
authored) and its irradiance is compared with the full VPL set's
(``vpl.vpl_irradiance``):

* centre: the probe centre, 512 receiver normals (Fibonacci lattice);
* receivers: up to 512 points 0.3-1.5 m from the centre, at least 0.2 m in
  front of every surface, each with its own normal.

Errors are relative luminance errors (max and RMS) over receivers whose VPL
irradiance is at least 5% of the largest (``lights.relative_errors``).
``spheres (focus ignored)`` is the ``spheres`` variant in a renderer that
drops the ShapingAPI focus (uniform emission in the front hemisphere), e.g.
Blender's importer. The time to author the ``spheres`` variant alone is
measured separately (median of 3) at each budget.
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

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from envydepth_usd import usd  # noqa: E402  (registers the schema first)
from envydepth_usd import lights as L  # noqa: E402
from envydepth_usd.annotations import load_annotations  # noqa: E402
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.pipeline import extract  # noqa: E402
from envydepth_usd.resources import SAMPLE_NAMES, sample_annotations  # noqa: E402
from envydepth_usd.vpl import vpl_irradiance  # noqa: E402

from pxr import Sdf, Usd  # noqa: E402

SAMPLES = {name: sample_annotations(name) for name in SAMPLE_NAMES}


def sphere_write_time(lights, repeats=3):
    """Seconds to author one ``spheres`` variant of ``lights`` in memory and save it."""
    from envydepth_usd.usd.lights import light_radii, light_spec, orientation_quaternions
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            layer = Sdf.Layer.CreateNew(str(Path(d) / "s.usdc"))
            q = orientation_quaternions(lights.axes)
            r = light_radii(lights.positions)
            Lr = lights.intensity / (np.pi * r * r)[:, None]
            with Sdf.ChangeBlock():
                root = Sdf.CreatePrimInLayer(layer, "/Lights")
                root.specifier = Sdf.SpecifierDef
                for j in range(len(lights)):
                    light_spec(layer, Sdf.Path(f"/Lights/Light_{j:05d}"), "SphereLight",
                                r[j], Lr[j], q[j], lights.positions[j])
            layer.Save()
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run(name, height, budgets, out):
    ann = load_annotations(SAMPLES[name])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(ann, work_height=None) if height is None else _extract(ann, height)
    sets = [lr.vpls for lr in rec.local_layers if len(lr.vpls)]
    names = [lr.name for lr in rec.local_layers if len(lr.vpls)]
    n_vpl = sum(len(v) for v in sets)
    pts, nrm = L.receivers_in_front(sets, 512)
    cn = L.fibonacci_directions(512)
    E_c = sum(vpl_irradiance(v, np.zeros(3), cn) for v in sets)
    E_r = sum(vpl_irradiance(v, pts, nrm) for v in sets)
    h, w = rec.radiance.shape[:2]
    out.append(f"\n### {name}, {w}x{h}, {n_vpl} VPLs in {len(sets)} layers, "
               f"{len(pts)} receivers\n")
    out.append("| budget | variant | lights | centre max | centre RMS | receivers max "
               "| receivers RMS | reduce (s) | write stage (s) | spheres variant write (s) |")
    out.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as d:
        for budget in budgets:
            t0 = time.perf_counter()
            shares = L.allocate_budget(sets, budget)
            reduced = [L.reduce_vpls(v, b) for v, b in zip(sets, shares)]
            t_reduce = time.perf_counter() - t0
            path = Path(d) / f"{name}_{budget}.usdc"
            t0 = time.perf_counter()
            usd.write_stage(rec, path, lights=budget)
            t_write = time.perf_counter() - t0
            t_spheres = sphere_write_time(L.LightSet.concatenate(reduced))
            stage = Usd.Stage.Open(str(path))
            from envydepth_usd.usd.lights import read_lights
            from envydepth_usd.annotations import sanitize_prim_name
            rows = []
            for variant, lobe, label in (("disks", "cosine", "disks"),
                                         ("spheres", "cosine", "spheres"),
                                         ("instanced", "cosine", "instanced"),
                                         ("spheres", "hemisphere", "spheres (focus ignored)")):
                got = L.LightSet.concatenate([
                    read_lights(stage, f"/EnvyDepth/Layers/{sanitize_prim_name(n)}/Lights",
                                variant) for n in names])
                c = L.relative_errors(L.light_irradiance(got, np.zeros(3), cn, lobe=lobe), E_c)
                r = L.relative_errors(L.light_irradiance(got, pts, nrm, lobe=lobe), E_r)
                rows.append(f"| {budget} | {label} | {len(got)} | {c[0]:.2%} | {c[1]:.2%} | "
                            f"{r[0]:.2%} | {r[1]:.2%} | {t_reduce:.2f} | {t_write:.2f} | "
                            f"{t_spheres:.2f} |")
            out.extend(rows)
            print("\n".join(rows), flush=True)


def _extract(ann, height):
    from envydepth_usd.imagefile import read_image
    from envydepth_usd.probe import probe_from_array
    from scipy.ndimage import zoom
    img, _ = read_image(ann.probe_path())
    f = height / img.shape[0]
    small = np.stack([zoom(img[..., c], f, order=1) for c in range(3)], axis=-1)
    return extract(ann, probe=probe_from_array(np.maximum(small, 0).astype(np.float32)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=256,
                    help="probe height the samples are resampled to (default 256)")
    ap.add_argument("--budgets", type=int, nargs="+", default=[256, 1024, 4096, 16384])
    ap.add_argument("--samples", nargs="+", default=list(SAMPLES), choices=list(SAMPLES))
    args = ap.parse_args(argv)
    out = []
    for name in args.samples:
        run(name, args.height, args.budgets, out)
    print("\n".join(out))


if __name__ == "__main__":
    main()
