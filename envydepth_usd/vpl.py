"""Virtual point lights and their radiometry (docs/formats/output-stage.md, "VPL radiometry").

Each VPL is an oriented one-sided Lambertian point emitter: toward a direction
at angle theta from its normal it emits ``I cos(theta)``. A receiver at
distance d whose normal makes angle theta_x with the direction to the VPL gets
irradiance ``I max(0, cos theta) max(0, cos theta_x) / d^2``.

Notes
-----
Energy compensation, made exact. A pixel of radiance L and solid angle dOmega
seen from the probe centre along unit direction w gives a receiver at the
centre with normal n the irradiance ``L dOmega max(0, w . n)``. Its VPL sits
at ``y = d w`` with normal n_v; the direction from the VPL back to the probe
is ``-w`` and makes angle theta with n_v, and the direction from the centre to
the VPL is w, so the VPL gives ``I cos(theta) max(0, w . n) / d^2``. Equal for
every n exactly when

    I = L dOmega d^2 / cos(theta),

which is the paper's phi_i = ||x_o - y_i||^2 (eq. 12) with the pixel's exact
solid angle (the area equalisation of section 4) and the tilt of the surface
(``cos theta``) that the paper's single-normal derivation leaves out. ``I`` is
also the patch's radiance times its area (``A = dOmega d^2 / cos theta``): the
VPL is the pixel's footprint on the surface, shrunk to a point.

======================  ============================  ==================
quantity                symbol                        unit
======================  ============================  ==================
radiance                L                             probe units
solid angle             dOmega                        sr
hit distance            d                             m
radiant intensity       I = L dOmega d^2 / cos theta  probe units x m^2
irradiance              E                             probe units x sr
======================  ============================  ==================
"""

from __future__ import annotations

import numpy as np

from .reconstruction import VPLSet

__all__ = ["make_vpls", "vpl_irradiance", "envmap_irradiance", "receivers", "point_light_factors",
           "lobe_emission", "LOBES"]

#: Emission lobes of a point light (:func:`lobe_emission`).
LOBES = ("cosine", "hemisphere", "isotropic")


def make_vpls(directions, t, normals, radiance, solid_angle, pixels) -> VPLSet:
    """VPLs for rays that hit their primitive.

    Parameters
    ----------
    directions : (N, 3) ndarray
        Unit ray directions from the probe centre.
    t : (N,) ndarray
        Hit distances (finite, > 0).
    normals : (N, 3) ndarray
        Unit surface normals at the hits, facing the probe.
    radiance : (N, 3) ndarray
        Pixel radiance L.
    solid_angle : (N,) ndarray
        Exact pixel solid angles.
    pixels : (N, 2) ndarray of int
        Source pixel (row, column).
    """
    d = np.asarray(directions, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    L = np.asarray(radiance, dtype=np.float64)
    dw = np.asarray(solid_angle, dtype=np.float64)
    # The dot product term by term: the sum's own order, without an (N, 3)
    # temporary and its short-axis reduction.
    cos = -(d[:, 0] * n[:, 0] + d[:, 1] * n[:, 1] + d[:, 2] * n[:, 2])
    intensity = L * (dw * t * t / cos)[:, None]
    return VPLSet(positions=d * t[:, None], normals=n, intensity=intensity,
                  radiance=L, solid_angle=dw, distance=t,
                  pixels=np.asarray(pixels, dtype=np.int64).reshape(-1, 2))


def receivers(points, normals):
    """Receiver positions and normals as matching (M, 3) float64 arrays, and
    a zeroed (M, 3) irradiance to accumulate into."""
    x = np.atleast_2d(np.asarray(points, dtype=np.float64))
    nx = np.atleast_2d(np.asarray(normals, dtype=np.float64))
    x, nx = np.broadcast_arrays(x, nx)
    return x, nx, np.zeros((x.shape[0], 3))


def vpl_irradiance(vpls: VPLSet, points, normals, chunk: int = 2048) -> np.ndarray:
    """Irradiance from a VPL set at receivers (no occlusion).

    Parameters
    ----------
    points, normals : (M, 3) array_like
        Receiver positions and unit normals.

    Returns
    -------
    (M, 3) ndarray
    """
    x, nx, out = receivers(points, normals)
    if len(vpls) == 0:
        return out
    y = vpls.positions
    ny = vpls.normals
    I = vpls.intensity
    for s in range(0, len(y), chunk):
        out += point_light_factors(x, nx, y[s:s + chunk], ny[s:s + chunk]) @ I[s:s + chunk]
    return out


def lobe_emission(cos_emit, lobe: str = "cosine"):
    """What a point light emits toward a direction at cosine ``cos_emit``
    from its axis, per unit intensity: ``cosine``, ``max(0, cos)`` (a
    one-sided Lambertian emitter, the VPLs' and the stage's lights' model);
    ``hemisphere``, 1 in front and 0 behind (a SphereLight whose ShapingAPI
    focus a renderer ignores); ``isotropic``, 1 everywhere. The result has
    ``cos_emit``'s dtype."""
    cos_emit = np.asarray(cos_emit)
    if lobe == "cosine":
        return np.maximum(cos_emit, 0.0)
    if lobe == "hemisphere":
        return (cos_emit > 0).astype(cos_emit.dtype)
    if lobe == "isotropic":
        return np.ones_like(cos_emit)
    raise ValueError(f"unknown lobe {lobe!r}; expected one of {', '.join(LOBES)}")


def point_light_factors(x, nx, y, axes, lobe: str = "cosine") -> np.ndarray:
    """Irradiance per unit intensity from point lights at receivers (no
    occlusion): ``(M, S)`` ``g``, so that ``E = g @ I``.

    ``g = max(0, cos theta_x) lobe(cos theta_y) / d^2``, with ``d`` the
    distance from receiver ``x`` (normal ``nx``, ``(M, 3)``) to light ``y``
    (axis ``axes``, ``(S, 3)``), ``theta_x`` the angle at the receiver
    between its normal and the light, ``theta_y`` the angle at the light
    between its axis and the receiver (:func:`lobe_emission`).
    """
    v = y[None, :, :] - x[:, None, :]                    # receiver -> light
    d2 = (v * v).sum(-1)
    inv = 1.0 / np.sqrt(d2)
    cos_x = np.maximum((v * nx[:, None, :]).sum(-1) * inv, 0.0)
    cos_y = -(v * axes[None, :, :]).sum(-1) * inv
    return cos_x * lobe_emission(cos_y, lobe) / d2


def envmap_irradiance(radiance, normals, solid_angle=None, directions=None) -> np.ndarray:
    """Irradiance of a distant lat-long environment for receiver normals:
    ``sum_pixels L dOmega max(0, w . n)``; independent of position.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
    normals : (M, 3) array_like

    Returns
    -------
    (M, 3) ndarray
    """
    from .latlong import pixel_directions, pixel_solid_angles

    L = np.asarray(radiance, dtype=np.float64)
    h, w = L.shape[:2]
    if directions is None:
        directions = pixel_directions(h, w)
    if solid_angle is None:
        solid_angle = pixel_solid_angles(h, w)
    dirs = directions.reshape(-1, 3)
    Lw = (L.reshape(-1, 3) * solid_angle.reshape(-1)[:, None])
    n = np.atleast_2d(np.asarray(normals, dtype=np.float64))
    cos = np.maximum(n @ dirs.T, 0.0)
    return cos @ Lw
