"""The emissive proxies' lattice: size and cost against geometric and
irradiance error.

Usage::

    .venv/bin/python benchmarks/bench_emissive_mesh.py [--size 800] [--small 128] [--lattices 1 2 4 8]

On the synthetic box room (window, lamp, floor, ceiling, walls; every pixel
a surface's), for each lattice (pixels per mesh cell side):

* at ``--size`` rows (``2 size x size``): faces and vertices over all
  layers, the meshes' build time (median of 3), the share of the layers'
  VPL pixels the meshes cover (a partly local cell stays in the dome), and
  the size of the meshes alone written as a USD crate file (points float3,
  st float2, counts, indices: what the stage's ``Emissive`` meshes hold,
  without textures, which the lattice does not change);
* at ``--small`` rows (the brute-force tracer of ``tests/emissive_trace.py``
  is slow): the largest relative error of the centre irradiance over 512
  normals against the probe's (nearest and bilinear texture reads, 4 x 4
  rays a pixel, the dome's invented pixels black), the share of pixel-
  centre rays whose hit reads another texel than their own (the
  interpolated st off the true lat-long coordinate), and the walls' hit
  distance against their VPLs' (median and largest relative difference).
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
sys.path.insert(0, str(ROOT / "tests"))

from emissive_trace import Tracer, centre_irradiance  # noqa: E402

from envydepth_usd import synthetic  # noqa: E402
from envydepth_usd.annotations import parse_annotations  # noqa: E402
from envydepth_usd.emissive import EmissiveRepresentation, emissive_representation  # noqa: E402
from envydepth_usd.latlong import pixel_directions, uv_to_pixel  # noqa: E402
from envydepth_usd.pipeline import extract  # noqa: E402
from envydepth_usd.probe import probe_from_array  # noqa: E402


def room(h):
    scene = synthetic.box_room()
    rad, _, _ = scene.render(h, 2 * h, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return extract(parse_annotations(synthetic.room_annotation(scene, window_distance=3.0)),
                       probe=probe_from_array(rad))


def crate_bytes(rep):
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: F401

    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "meshes.usdc")
        stage = Usd.Stage.CreateNew(path)
        for k, s in enumerate(rep.surfaces):
            m = UsdGeom.Mesh.Define(stage, f"/M{k}")
            m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(s.points.astype(np.float32)))
            m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(s.face_vertex_counts))
            m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(s.face_vertex_indices))
            pv = UsdGeom.PrimvarsAPI(m).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                       UsdGeom.Tokens.vertex)
            pv.Set(Vt.Vec2fArray.FromNumpy(s.st))
        stage.GetRootLayer().Save()
        return Path(path).stat().st_size


def large(rec, lattices):
    h, w = rec.radiance.shape[:2]
    local = np.zeros((h, w), bool)
    for lr in rec.local_layers:
        local |= lr.local
    print(f"| lattice ({w}x{h}) | faces | vertices | build (meshes + textures + fill) "
          "| VPL pixels covered | meshes as .usdc |")
    print("| --- | --- | --- | --- | --- | --- |")
    for L in lattices:
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            rep = emissive_representation(rec, lattice=L)
            ts.append(time.perf_counter() - t0)
        faces = sum(s.face_vertex_counts.size for s in rep.surfaces)
        verts = sum(len(s.points) for s in rep.surfaces)
        print(f"| {L} | {faces:,} | {verts:,} | {statistics.median(ts):.2f} s "
              f"| {rep.filled.sum() / local.sum():.2%} | {crate_bytes(rep) / 1e6:.1f} MB |",
              flush=True)


def small(rec, lattices):
    h, w = rec.radiance.shape[:2]
    v = np.random.default_rng(0).normal(size=(512, 3))
    normals = v / np.linalg.norm(v, axis=1)[:, None]
    d = pixel_directions(h, w)
    print(f"| lattice ({w}x{h}) | centre irradiance, nearest | bilinear | pixel-centre rays "
          "reading another texel | walls: hit vs VPL distance (median, max) |")
    print("| --- | --- | --- | --- | --- |")
    for L in lattices:
        rep = emissive_representation(rec, lattice=L)
        dome = rep.dome.copy()
        dome[rep.filled] = 0.0
        holed = EmissiveRepresentation(rep.surfaces, dome, rep.filled)
        errs = []
        for f in ("nearest", "bilinear"):
            E, E0 = centre_irradiance((holed, rec.radiance), normals, n=4, filtering=f)
            errs.append(np.max(np.abs(E - E0) / E0))
        wrong = total = 0
        for s in rep.surfaces:
            r, c = np.nonzero(s.pixels)
            hit, _, st = Tracer([s], h, w).trace(d[r, c])
            rr, cc = uv_to_pixel(st[:, 0], 1.0 - st[:, 1], h, w)
            wrong += int(((rr != r) | (cc != c) | (hit < 0)).sum())
            total += r.size
        walls = next(lr for lr in rec.layers if lr.name == "walls")
        s = next(s for s in rep.surfaces if s.name == "walls")
        r, c = walls.vpls.pixels.T
        inside = s.pixels[r, c]
        _, t, _ = Tracer([s], h, w).trace(d[r[inside], c[inside]])
        e = np.abs(t - walls.vpls.distance[inside]) / walls.vpls.distance[inside]
        print(f"| {L} | {errs[0]:.1e} | {errs[1]:.1e} | {wrong / total:.2%} "
              f"| {np.median(e):.1e}, {e.max():.1e} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=800)
    ap.add_argument("--small", type=int, default=128)
    ap.add_argument("--lattices", type=int, nargs="*", default=[1, 2, 4, 8])
    args = ap.parse_args(argv)
    if args.small:
        small(room(args.small), args.lattices)
    if args.size:
        large(room(args.size), args.lattices)


if __name__ == "__main__":
    main()
