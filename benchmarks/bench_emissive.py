"""The emissive representation against the lights one, and its tracer.

    .venv/bin/python benchmarks/bench_emissive.py [--heights 128 256] [--receivers 24]
        [--truth-height 512] [--quadrature 512] [--runs 3] [--skip-errors] [--skip-speed]

Errors (``envydepth_usd/representation_error.py``): the synthetic box room
and street canyon rendered at each height x 2 height, extracted with their
annotations; at ``--receivers`` receivers 0.3-1.5 m from the probe centre
the RMS and max relative luminance error of each representation against the
scene's own irradiance there (the sun: the stage's DistantLight, its
visibility the scene's; and, in brackets, against the disk's closed form).
The emissive column is repeated with nearest texture filtering.

Tracer: the room's emissive meshes at 1024x512 (every pixel a quad): the
BVH's build, closest-hit and shadow rays per second from receivers near
the centre (median of ``--runs``, after a warm-up compiling them), against
a brute-force numpy test of every ray against every triangle on a slice of
the rays (the ratio per ray). And the preview's three panels at 320x200.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from envydepth_usd.bvh import build_bvh, closest_hit, occluded  # noqa: E402
from envydepth_usd.emissive import emissive_representation  # noqa: E402
from envydepth_usd.proxy_light import proxy_irradiance, proxy_scene, triangulate  # noqa: E402
from envydepth_usd.representation_error import (receivers, representation_errors,  # noqa: E402
                                                scene_case)


def commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def pct(e):
    return f"{100 * e[1]:.2f} % ({100 * e[0]:.1f} %)"


def errors(heights, n, truth_height, quadrature):
    print("| scene | probe | receivers | lights: RMS (max) | emissive: RMS (max) | emissive / lights "
          "| emissive, nearest texels | against the disk's closed form: lights / emissive RMS |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in ("canyon", "room"):
        for h in heights:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                case = scene_case(name, h)
            pts, nrm = receivers(case, n)
            rep = emissive_representation(case.recon)
            r = representation_errors(case, pts, nrm, emissive=rep, truth_height=truth_height,
                                      height=quadrature)
            near = proxy_irradiance(proxy_scene(rep, filtering="nearest"), pts, nrm,
                                    suns=tuple(case.recon.suns), height=quadrature)
            from envydepth_usd.lights import relative_errors
            en = relative_errors(near, r.truth)
            print(f"| {name} | {2 * h}×{h} | {len(pts)} | {pct(r.lights_error)} | "
                  f"{pct(r.emissive_error)} | {r.emissive_error[1] / r.lights_error[1]:.2f} | "
                  f"{pct(en)} | {100 * r.lights_error_disk[1]:.2f} % / "
                  f"{100 * r.emissive_error_disk[1]:.2f} % |", flush=True)


def brute(tri, o, d):
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    best = np.full(len(d), np.inf)
    for s in range(0, len(tri), 20000):
        a, b, c = v0[s:s + 20000], e1[s:s + 20000], e2[s:s + 20000]
        p = np.cross(d[:, None], c[None])
        det = (b[None] * p).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1 / det
            q0 = o[:, None] - a[None]
            b1 = (q0 * p).sum(-1) * inv
            q = np.cross(q0, b[None])
            b2 = (d[:, None] * q).sum(-1) * inv
            t = (c[None] * q).sum(-1) * inv
        ok = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t > 1e-7)
        best = np.minimum(best, np.where(ok, t, np.inf).min(1))
    return best


def speed(runs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        case = scene_case("room", 512)
    rep = emissive_representation(case.recon)
    tri = np.concatenate([np.asarray(s.points)[triangulate(s.face_vertex_counts,
                                                           s.face_vertex_indices)]
                          for s in rep.surfaces])
    rng = np.random.default_rng(0)
    n = 1_000_000
    o = rng.uniform(-0.5, 0.5, size=(n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    build_bvh(tri[:100])
    closest_hit(build_bvh(tri[:100]), o[:10], d[:10])
    occluded(build_bvh(tri[:100]), o[:10], d[:10], tmax=1.0)
    tb, tc, to = [], [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        bvh = build_bvh(tri)
        tb.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        t, _, _ = closest_hit(bvh, o, d)
        tc.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        occluded(bvh, o, d, tmax=1.5)
        to.append(time.perf_counter() - t0)
    m = 40
    t0 = time.perf_counter()
    tt = brute(tri, o[:m], d[:m])
    t_brute = (time.perf_counter() - t0) / m
    assert np.allclose(tt, t[:m], rtol=1e-9), "the BVH and brute force disagree"
    per_ray = statistics.median(tc) / n
    print(f"| room 1024×512, {len(rep.surfaces)} surfaces | {len(tri):,} triangles | "
          f"BVH build {statistics.median(tb):.2f} s | "
          f"closest hit {n / statistics.median(tc) / 1e6:.2f} M rays/s | "
          f"shadow rays (≤ 1.5 m) {n / statistics.median(to) / 1e6:.2f} M rays/s | "
          f"brute force {1 / t_brute:.0f} rays/s: the BVH {t_brute / per_ray:,.0f}× faster |")


def preview(runs):
    from envydepth_usd.preview import PreviewInput, render_panels
    from envydepth_usd.lights import LightSet, allocate_budget, reduce_vpls
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        case = scene_case("room", 256)
    rec = case.recon
    sets = [lr.vpls for lr in rec.local_layers if len(lr.vpls)]
    ls = LightSet.concatenate([reduce_vpls(v, b) for v, b in zip(sets, allocate_budget(sets, 1024))])
    inp = PreviewInput(np.asarray(rec.radiance, np.float64), np.asarray(rec.residual, np.float64),
                       ls, case.scene.floor_y, "local", [], emissive_representation(rec))
    render_panels(inp, 32, 20)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        render_panels(inp, 320, 200)
        times.append(time.perf_counter() - t0)
    two = []
    from dataclasses import replace
    for _ in range(runs):
        t0 = time.perf_counter()
        render_panels(replace(inp, emissive=None), 320, 200)
        two.append(time.perf_counter() - t0)
    print(f"| preview 320×200, room 512×256 | IBL + lights panels {statistics.median(two):.1f} s | "
          f"+ emissive panel {statistics.median(times):.1f} s |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heights", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--receivers", type=int, default=24)
    ap.add_argument("--truth-height", type=int, default=512,
                    help="rows of the truth's probes (2x2 supersampled)")
    ap.add_argument("--quadrature", type=int, default=512,
                    help="rows of the emissive quadrature's grid of directions")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--skip-errors", action="store_true")
    ap.add_argument("--skip-speed", action="store_true")
    a = ap.parse_args(argv)
    print(f"commit {commit()}, {time.strftime('%Y-%m-%d')}")
    if not a.skip_errors:
        errors(a.heights, a.receivers, a.truth_height, a.quadrature)
    if not a.skip_speed:
        speed(a.runs)
        preview(a.runs)


if __name__ == "__main__":
    main()
