"""The geometry of a layer in the output stage: ``Proxy`` and ``VPLs``.

:func:`author_proxy` writes the layer's proxy mesh, :func:`author_vpls` its
VPL points (docs/formats/output-stage.md; the layout is in
:mod:`.author`). Both fill the writer's finite checks
(:class:`~.finite.FiniteChecks`) from the arrays they author.

Proxy mesh
----------
The vertices are the VPL positions (pixel centres projected onto the
primitive). Each 2 x 2 block of neighbouring pixels that all belong to the
layer's VPL set becomes one quad (:func:`proxy_faces`); columns wrap across
the u seam (column ``W - 1`` neighbours column 0). Every quad is wound so
that its right-handed normal points toward the probe centre (the origin),
which is the side the VPLs emit to. ``subdivisionScheme`` is ``none``: it is
a faceted proxy.

The per-VPL loops (the quads, the points' widths, the extents) are compiled
in :mod:`envydepth_usd.stage_kernels`, imported when a stage is written.
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, UsdGeom, Vt

from ..reconstruction import VPLSet

__all__ = ["GUIDE_PURPOSE", "vec3f", "extent", "bounds", "proxy_faces", "author_proxy",
           "author_vpls"]

#: Purpose of the Proxy and VPLs prims: viewers and renderers leave them out.
GUIDE_PURPOSE = UsdGeom.Tokens.guide



def vec3f(a: np.ndarray) -> Vt.Vec3fArray:
    a = np.asarray(a)       # Vt rounds float64 to float32 as numpy does, in one pass less
    f64 = a.dtype == np.float64
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, np.float64 if f64 else np.float32).reshape(-1, 3))


def extent(lo: np.ndarray, hi: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def bounds(positions: np.ndarray, pad=None) -> Vt.Vec3fArray:
    """The extent of (N, 3) ``positions`` grown by ``pad`` (N,): numpy's
    ``(x - pad).min()`` and ``(x + pad).max()`` per axis, in one compiled pass."""
    from ..stage_kernels import padded_bounds   # numba: only where a stage is written

    return extent(*padded_bounds(positions, pad))


def proxy_faces(pixels: np.ndarray, positions: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Quads of the proxy mesh over a layer's pixels.

    Parameters
    ----------
    pixels : (N, 2) array_like of int
        (row, column) of each VPL's pixel; no pixel twice.
    positions : (N, 3) array_like
        The VPL positions (the mesh vertices), metres.
    shape : (int, int)
        ``(H, W)`` of the probe at the extraction resolution.

    Returns
    -------
    (F, 4) ndarray of int32
        Vertex indices (into the VPL arrays) of one quad per 2 x 2 block of
        neighbouring pixels all in the set: rows ``r, r + 1``, columns
        ``c, (c + 1) mod W`` (the u seam wraps when ``W > 2``). Each quad is
        wound so its right-handed normal points toward the origin.
    """
    from ..stage_kernels import proxy_quads   # numba: only where a stage is written

    return proxy_quads(pixels, positions, shape)


def author_proxy(stage, path, vpls: VPLSet, shape, positions, points, checks) -> None:
    mesh = UsdGeom.Mesh.Define(stage, path)
    quads = proxy_faces(vpls.pixels, positions, shape)
    checks.attr(mesh.CreatePointsAttr(points), points)
    mesh.CreateFaceVertexCountsAttr(
        Vt.IntArray.FromNumpy(np.full(len(quads), 4, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(
        Vt.IntArray.FromNumpy(np.ascontiguousarray(quads.ravel(), dtype=np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    mesh.CreatePurposeAttr(GUIDE_PURPOSE)
    color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    radiance = vec3f(np.asarray(vpls.radiance).reshape(-1, 3))
    color.Set(radiance)
    checks.attr(color.GetAttr(), radiance)
    if len(positions):
        extent = bounds(positions)
        checks.attr(mesh.CreateExtentAttr(extent), extent)


def author_vpls(stage, path, vpls: VPLSet, positions, normals, points_array, checks) -> None:
    points = UsdGeom.Points.Define(stage, path)
    from ..stage_kernels import vpl_widths

    solid_angle = np.asarray(vpls.solid_angle, dtype=np.float64).ravel()
    # the disc of each VPL's surface area (dOmega d^2 / cos theta, cos theta between
    # its normal and the direction back to the probe); the dot product is numpy's
    widths = vpl_widths(np.ascontiguousarray(positions), np.einsum("ij,ij->i", normals, positions),
                        np.ascontiguousarray(solid_angle))

    points.CreatePurposeAttr(GUIDE_PURPOSE)
    checks.attr(points.CreatePointsAttr(points_array), points_array)
    value = vec3f(normals)
    checks.attr(points.CreateNormalsAttr(value), value)
    points.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    value = Vt.FloatArray.FromNumpy(widths.astype(np.float32))
    checks.attr(points.CreateWidthsAttr(value), value)
    points.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    pv = UsdGeom.PrimvarsAPI(points.GetPrim())
    for name, type_name, value in (
            ("envydepth:radiantIntensity", Sdf.ValueTypeNames.Color3fArray,
             vec3f(np.asarray(vpls.intensity).reshape(-1, 3))),
            ("envydepth:solidAngle", Sdf.ValueTypeNames.FloatArray,
             Vt.FloatArray.FromNumpy(solid_angle.astype(np.float32))),
            ("envydepth:pixel", Sdf.ValueTypeNames.Int2Array,
             Vt.Vec2iArray.FromNumpy(np.ascontiguousarray(
                 np.asarray(vpls.pixels).reshape(-1, 2), dtype=np.int32)))):
        primvar = pv.CreatePrimvar(name, type_name, UsdGeom.Tokens.vertex)
        primvar.Set(value)
        checks.attr(primvar.GetAttr(), value)
    if len(positions):
        extent = bounds(positions, widths / 2.0)
        checks.attr(points.CreateExtentAttr(extent), extent)
