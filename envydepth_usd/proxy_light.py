"""Light from the emissive representation: textured proxies that occlude.

The emissive representation (:mod:`.emissive`) lights a point x from
direction w with the radiance of the first proxy surface the ray ``x + t w``
meets -- its layer's texture at the hit's interpolated ``st`` -- or, if it
meets none, the filled dome at w. This module traces that against a
:class:`ProxyScene` (the surfaces' triangles in a BVH, :mod:`.bvh`):

* :func:`trace_radiance`: the radiance along rays (what a mirror sees);
* :func:`proxy_irradiance`: the irradiance at receivers by quadrature over
  a lat-long grid of directions, each weighted by its exact solid angle
  (``sum L dOmega max(0, n . w)``, as :meth:`.synthetic.Room.irradiance`
  measures the truth), plus the distant sources (the sun) with the proxies'
  shadows. At the probe centre with the grid of the probe's own resolution
  every ray passes a pixel centre and meets that pixel's face or the dome
  there: the probe's irradiance;
* :func:`sampled_irradiance`: the preview renderer's estimate at many
  receivers with test spheres as occluders (below).

Texture filtering: ``bilinear`` (default: what Storm and Cycles do with a
UsdUVTexture) or ``nearest``; the texture is lat-long, ``s = u``, ``t = 1 -
v``, columns wrap across ``s = 0/1``, rows clamp at the poles. The dome is
looked up at the pixel holding the direction. Faces are two-sided: a proxy
emits and occludes from both sides.

The sampled estimate
--------------------
A receiver's integral splits by surface point, so two estimators each take
a part, and none is counted twice:

* *bright* triangles (a lamp, a window: radiance above
  :data:`BRIGHT` times the probe's mean) by **emitter sampling**: ``emitters``
  points drawn by power (radiance x area, stratified, deterministic) at the
  triangles' centroids, each a Lambertian patch ``L A cos`` seen through a
  shadow ray (the proxies and the test spheres occlude it);
* everything else by **direction sampling**: ``samples`` directions shared
  by every receiver, half over the sphere uniformly (a Fibonacci lattice),
  half by the probe's luminance clipped at the bright threshold (stratified),
  weighted by the balance heuristic; each ray is traced: a test sphere first
  gives nothing, a bright triangle nothing (its light is the emitters'), a
  proxy its texture, nothing the dome.

Shared samples make the error smooth across an image (no per-pixel noise),
as the IBL panel's are.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from .bvh import STACK, BVH, build_bvh, occluded_pairs, ray_closest, ray_occluded
from .latlong import direction_to_uv, pixel_directions, pixel_solid_angles
from .light_samples import distant_samples
from .lights import LUMINANCE, fibonacci_directions

__all__ = ["BRIGHT", "ProxyScene", "proxy_scene", "triangulate", "trace_radiance",
           "proxy_irradiance", "sampled_irradiance", "direction_samples", "centre_probe"]

#: Triangles brighter than this many times the probe's mean luminance are
#: emitter-sampled by :func:`sampled_irradiance`.
BRIGHT = 8.0


@dataclass
class ProxyScene:
    """The emissive representation ready to trace.

    Attributes
    ----------
    bvh : BVH
        Every surface's triangles.
    st : (T, 3, 2) float64 ndarray
        Texture coordinates of each triangle's corners.
    surface : (T,) int64 ndarray
        Each triangle's surface (index into ``textures``).
    textures : (S, H, W, 3) float32 ndarray
        The surfaces' radiance textures.
    dome : (H, W, 3) float32 ndarray
        The filled dome.
    bilinear : bool
        Texture filtering (bilinear or nearest).
    probe : (H, W, 3) ndarray or None
        What the probe centre sees (:func:`centre_probe`), for
        :func:`sampled_irradiance`'s densities.
    samplers : dict
        :func:`sampled_irradiance`'s samples, kept per (probe, samples,
        emitters): a render asks for them once per test object.
    """

    bvh: BVH
    st: np.ndarray
    surface: np.ndarray
    textures: np.ndarray
    dome: np.ndarray
    bilinear: bool = True
    probe: np.ndarray | None = None
    samplers: dict = field(default_factory=dict)


def triangulate(counts, indices) -> np.ndarray:
    """``(F', 3)`` corner indices of a mesh's faces split into triangles (a
    fan from each face's first corner: quads and triangles keep their
    winding)."""
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    if len(counts) and counts.min() < 3:
        raise ValueError("a face has fewer than 3 corners")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = []
    for k in range(3, int(counts.max(initial=3)) + 1):
        sel = start[counts >= k]
        # triangle (0, k-2, k-1) of every face with at least k corners
        out.append(np.stack([indices[sel], indices[sel + k - 2], indices[sel + k - 1]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)


def proxy_scene(rep, *, filtering: str = "bilinear") -> ProxyScene:
    """A :class:`ProxyScene` of an :class:`~.emissive.EmissiveRepresentation`."""
    if filtering not in ("bilinear", "nearest"):
        raise ValueError(f"unknown filtering {filtering!r}")
    tris, sts, surf, tex = [], [], [], []
    dome = np.asarray(rep.dome, dtype=np.float32)
    for k, s in enumerate(rep.surfaces):
        f = triangulate(s.face_vertex_counts, s.face_vertex_indices)
        pts = np.asarray(s.points, dtype=np.float64)
        tris.append(pts[f])
        sts.append(np.asarray(s.st, dtype=np.float64)[f])
        surf.append(np.full(len(f), k, dtype=np.int64))
        tex.append(np.asarray(s.texture, dtype=np.float32))
    h, w = dome.shape[:2]
    textures = np.stack(tex) if tex else np.zeros((0, h, w, 3), np.float32)
    tri = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
    return ProxyScene(build_bvh(tri), np.concatenate(sts) if sts else np.zeros((0, 3, 2)),
                      np.concatenate(surf) if surf else np.zeros(0, np.int64), textures, dome,
                      filtering == "bilinear", centre_probe(rep))


def centre_probe(rep) -> np.ndarray:
    """What the probe centre sees: each surface's texture at its pixels,
    the dome elsewhere, ``(H, W, 3)`` float64."""
    out = np.array(rep.dome, dtype=np.float64)
    for s in rep.surfaces:
        out[s.pixels] = np.asarray(s.texture, dtype=np.float64)[s.pixels]
    return out


# --------------------------------------------------------------------------
# compiled per-ray helpers

@numba.njit(cache=True)
def _texel(textures, k, s, t, bilinear, out):
    h, w = textures.shape[1], textures.shape[2]
    if bilinear:
        x = s * w - 0.5
        y = (1.0 - t) * h - 0.5
        c0 = int(np.floor(x))
        r0 = int(np.floor(y))
        fx, fy = x - c0, y - r0
        c1 = (c0 + 1) % w
        c0 = c0 % w
        r1 = min(max(r0 + 1, 0), h - 1)
        r0 = min(max(r0, 0), h - 1)
        for a in range(3):
            out[a] = ((1 - fy) * ((1 - fx) * textures[k, r0, c0, a] + fx * textures[k, r0, c1, a])
                      + fy * ((1 - fx) * textures[k, r1, c0, a] + fx * textures[k, r1, c1, a]))
    else:
        c = int(np.floor(s * w)) % w
        r = min(max(int(np.floor((1.0 - t) * h)), 0), h - 1)
        for a in range(3):
            out[a] = textures[k, r, c, a]


@numba.njit(cache=True)
def _dome_at(dome, dx, dy, dz, out):
    h, w = dome.shape[0], dome.shape[1]
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    u = (0.5 - np.arctan2(dx, dz) / (2.0 * np.pi)) % 1.0
    v = np.arccos(min(max(dy / n, -1.0), 1.0)) / np.pi
    c = min(int(u * w), w - 1)
    r = min(int(v * h), h - 1)
    for a in range(3):
        out[a] = dome[r, c, a]


@numba.njit(cache=True)
def _hit_radiance(j, b1, b2, index, st, surface, textures, bilinear, out):
    """Radiance of the leaf-order triangle j at barycentrics (b1, b2)."""
    k = index[j]
    b0 = 1.0 - b1 - b2
    s = b0 * st[k, 0, 0] + b1 * st[k, 1, 0] + b2 * st[k, 2, 0]
    t = b0 * st[k, 0, 1] + b1 * st[k, 1, 1] + b2 * st[k, 2, 1]
    _texel(textures, surface[k], s, t, bilinear, out)


@numba.njit(cache=True, parallel=True)
def _trace_many(lo, hi, child, first, count, v0, e1, e2, index, st, surface, textures,
                bilinear, dome, o, d):
    n = len(d)
    out = np.zeros((n, 3))
    for i in numba.prange(n):
        stack = np.empty(STACK, dtype=np.int64)
        buf = np.zeros(3)
        _, j, b1, b2 = ray_closest(lo, hi, child, first, count, v0, e1, e2, o[i, 0], o[i, 1],
                                   o[i, 2], d[i, 0], d[i, 1], d[i, 2], 1e-7, np.inf, stack)
        if j >= 0:
            _hit_radiance(j, b1, b2, index, st, surface, textures, bilinear, buf)
        else:
            _dome_at(dome, d[i, 0], d[i, 1], d[i, 2], buf)
        out[i, 0], out[i, 1], out[i, 2] = buf[0], buf[1], buf[2]
    return out


@numba.njit(cache=True, parallel=True)
def _quadrature(lo, hi, child, first, count, v0, e1, e2, index, st, surface, textures,
                bilinear, dome, x, dirs, dw):
    """Per receiver point: sum over the grid of L dOmega (a (P, D, 3) array
    would not fit; the cosines are applied by the caller per normal)."""
    p, nd = len(x), len(dirs)
    out = np.zeros((p, nd, 3), dtype=np.float32)
    for i in numba.prange(p):
        stack = np.empty(STACK, dtype=np.int64)
        buf = np.zeros(3)
        for k in range(nd):
            _, j, b1, b2 = ray_closest(lo, hi, child, first, count, v0, e1, e2, x[i, 0], x[i, 1],
                                       x[i, 2], dirs[k, 0], dirs[k, 1], dirs[k, 2], 1e-7, np.inf,
                                       stack)
            if j >= 0:
                _hit_radiance(j, b1, b2, index, st, surface, textures, bilinear, buf)
            else:
                _dome_at(dome, dirs[k, 0], dirs[k, 1], dirs[k, 2], buf)
            for a in range(3):
                out[i, k, a] = buf[a] * dw[k]
    return out


def _args(scene: ProxyScene):
    b = scene.bvh
    return (b.lo, b.hi, b.child, b.first, b.count, b.v0, b.e1, b.e2, b.index, scene.st,
            scene.surface, scene.textures, scene.bilinear)


def trace_radiance(scene: ProxyScene, origins, dirs, *, dome=None) -> np.ndarray:
    """Radiance along rays: the first proxy's texture, else ``dome`` (default
    the scene's filled dome) in the ray's direction. ``(N, 3)``."""
    d = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    o = np.ascontiguousarray(np.broadcast_to(np.asarray(origins, dtype=np.float64), d.shape))
    env = np.ascontiguousarray(scene.dome if dome is None else dome, dtype=np.float32)
    return _trace_many(*_args(scene), env, o, d)


def _sun_visible(scene, x, dirs):
    return ~occluded_pairs(scene.bvh, x, dirs)


def proxy_irradiance(scene: ProxyScene, points, normals, *, suns=(), height: int = 128,
                     sun_samples: int = 16, chunk: int = 8) -> np.ndarray:
    """Irradiance of the emissive representation at receivers.

    Parameters
    ----------
    scene : ProxyScene
    points : (P, 3) array_like
        Receiver positions.
    normals : (P, 3) or (P, M, 3) array_like
        One normal per point, or M per point.
    suns : sequence of DistantSource
        Distant sources (the stage's DistantLights), shadowed by the proxies.
    height : int
        Rows of the lat-long grid of directions (``2 height`` columns).

    Returns
    -------
    (P, 3) or (P, M, 3) ndarray
    """
    x = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64)
    single = nrm.ndim == 2
    nrm = nrm.reshape(len(x), -1, 3)
    dirs = np.ascontiguousarray(pixel_directions(height, 2 * height).reshape(-1, 3))
    dw = np.ascontiguousarray(pixel_solid_angles(height, 2 * height).reshape(-1))
    dome = np.ascontiguousarray(scene.dome, dtype=np.float32)
    out = np.zeros(nrm.shape)
    for s in range(0, len(x), chunk):
        Lw = _quadrature(*_args(scene), dome, x[s:s + chunk], dirs, dw)
        for i in range(len(Lw)):
            out[s + i] = np.maximum(nrm[s + i] @ dirs.T, 0.0).astype(np.float32) @ Lw[i]
    if len(suns):
        sd, sw = distant_samples(suns, sun_samples)
        vis = _sun_visible(scene, x, sd)                         # (P, S)
        cos = np.maximum(np.einsum("pmc,sc->pms", nrm, sd), 0.0)
        out += np.einsum("pms,ps,sc->pmc", cos, vis, sw)
    return out[:, 0] if single else out


# --------------------------------------------------------------------------
# the preview renderer's estimate

@numba.njit(cache=True, inline="always")
def _sphere_t(cx, cy, cz, r, ox, oy, oz, dx, dy, dz):
    """Entry distance of a unit-direction ray into a sphere (inf if none
    in front)."""
    lx, ly, lz = cx - ox, cy - oy, cz - oz
    b = lx * dx + ly * dy + lz * dz
    c2 = lx * lx + ly * ly + lz * lz - r * r
    disc = b * b - c2
    if disc <= 0.0 or b <= 0.0:
        return np.inf
    return b - np.sqrt(disc)


@numba.njit(cache=True, parallel=True)
def _sampled(lo, hi, child, first, count, v0, e1, e2, index, st, surface, textures, bilinear,
             dome, bright, x, n, centres, radii, skip, ddirs, dwts, sdirs, swts, epos, enrm, eint):
    p = len(x)
    E = np.zeros((p, 3))
    E0 = np.zeros((p, 3))
    for i in numba.prange(p):
        stack = np.empty(STACK, dtype=np.int64)
        buf = np.zeros(3)
        ox, oy, oz = x[i, 0], x[i, 1], x[i, 2]
        for k in range(len(ddirs) + len(sdirs) + len(epos)):
            if k < len(ddirs) + len(sdirs):
                if k < len(ddirs):
                    dx, dy, dz = ddirs[k, 0], ddirs[k, 1], ddirs[k, 2]
                else:
                    q = k - len(ddirs)
                    dx, dy, dz = sdirs[q, 0], sdirs[q, 1], sdirs[q, 2]
                tmax = np.inf
            else:
                q = k - len(ddirs) - len(sdirs)
                vx, vy, vz = epos[q, 0] - ox, epos[q, 1] - oy, epos[q, 2] - oz
                tmax = np.sqrt(vx * vx + vy * vy + vz * vz)
                if tmax <= 1e-9:
                    continue
                dx, dy, dz = vx / tmax, vy / tmax, vz / tmax
            cos = n[i, 0] * dx + n[i, 1] * dy + n[i, 2] * dz
            if cos <= 0.0:
                continue
            ts = np.inf
            for m in range(len(radii)):
                if m != skip[i]:
                    ts = min(ts, _sphere_t(centres[m, 0], centres[m, 1], centres[m, 2], radii[m],
                                           ox, oy, oz, dx, dy, dz))
            if k < len(ddirs):
                tm, j, b1, b2 = ray_closest(lo, hi, child, first, count, v0, e1, e2, ox, oy, oz,
                                            dx, dy, dz, 1e-7, np.inf, stack)
                if j >= 0:
                    if bright[index[j]]:
                        continue
                    _hit_radiance(j, b1, b2, index, st, surface, textures, bilinear, buf)
                else:
                    _dome_at(dome, dx, dy, dz, buf)
                for a in range(3):
                    E0[i, a] += buf[a] * cos * dwts[k]
                    if ts >= tm:
                        E[i, a] += buf[a] * cos * dwts[k]
                continue
            if k < len(ddirs) + len(sdirs):
                q = k - len(ddirs)
                if ray_occluded(lo, hi, child, first, count, v0, e1, e2, ox, oy, oz, dx, dy, dz,
                                1e-7, np.inf, stack):
                    continue
                for a in range(3):
                    E0[i, a] += swts[q, a] * cos
                    if ts == np.inf:
                        E[i, a] += swts[q, a] * cos
                continue
            cy = abs(enrm[q, 0] * dx + enrm[q, 1] * dy + enrm[q, 2] * dz)
            if ray_occluded(lo, hi, child, first, count, v0, e1, e2, ox, oy, oz, dx, dy, dz,
                            1e-7, tmax * (1.0 - 1e-5), stack):
                continue
            g = cos * cy / (tmax * tmax)
            for a in range(3):
                E0[i, a] += eint[q, a] * g
                if ts >= tmax:
                    E[i, a] += eint[q, a] * g
    return E, E0


def _triangle_geometry(scene):
    b = scene.bvh
    inv = np.empty_like(b.index)
    inv[b.index] = np.arange(len(b.index))
    v0, e1, e2 = b.v0[inv], b.e1[inv], b.e2[inv]
    cr = np.cross(e1, e2)
    area2 = np.linalg.norm(cr, axis=1)
    normal = cr / np.maximum(area2, 1e-300)[:, None]
    centroid = v0 + (e1 + e2) / 3.0
    return centroid, normal, 0.5 * area2


def direction_samples(probe, samples: int, clip: float):
    """The shared directions of :func:`sampled_irradiance` and their weights
    ``1 / (K/2 p_uniform + K/2 p_luminance)`` (balance heuristic)."""
    h, w = probe.shape[:2]
    dw = pixel_solid_angles(h, w)
    lum = np.minimum(np.maximum(probe @ LUMINANCE, 0.0), clip)
    pl = lum * dw
    total = pl.sum()
    half = max(samples // 2, 1)
    dirs = [fibonacci_directions(half)]
    if total > 0:
        cdf = np.cumsum(pl.reshape(-1)) / total
        u = (np.arange(half) + 0.5) / half
        idx = np.minimum(np.searchsorted(cdf, u), h * w - 1)
        dirs.append(pixel_directions(h, w).reshape(-1, 3)[idx])
    d = np.concatenate(dirs)
    u, v = direction_to_uv(d)
    r = np.minimum((v * h).astype(np.int64), h - 1)
    c = np.minimum((u * w).astype(np.int64), w - 1)
    dens = lum[r, c] / total if total > 0 else np.zeros(len(d))
    n_l = half if total > 0 else 0
    return d, 1.0 / (half / (4 * np.pi) + n_l * dens)


def _samples(scene, probe, samples, emitters):
    """The bright triangles, the shared directions and the emitter samples."""
    dwp = pixel_solid_angles(*probe.shape[:2])
    mean = float(((probe @ LUMINANCE) * dwp).sum() / dwp.sum())
    clip = BRIGHT * mean
    centroid, normal, area = _triangle_geometry(scene)
    # the triangles' radiance at their centroids (the texture at the st centroid)
    rad = np.zeros((len(area), 3))
    if len(area):
        rad = _lookup_st(scene, scene.st.mean(axis=1))
    lum = rad @ LUMINANCE
    bright = lum > clip
    epos, enrm, eint = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
    if bright.any() and emitters > 0:
        ids = np.nonzero(bright)[0]
        pw = lum[ids] * area[ids]
        cdf = np.cumsum(pw) / pw.sum()
        u = (np.arange(emitters) + 0.5) / emitters
        pick = ids[np.minimum(np.searchsorted(cdf, u), len(ids) - 1)]
        prob = (lum[pick] * area[pick]) / pw.sum()
        epos, enrm = centroid[pick], normal[pick]
        eint = rad[pick] * (area[pick] / (prob * emitters))[:, None]
    ddirs, dwts = direction_samples(probe, samples, clip)
    c = np.ascontiguousarray
    return bright, c(ddirs), c(dwts), c(epos), c(enrm), c(eint)


def sampled_irradiance(scene: ProxyScene, probe, points, normals, *, spheres=(), skip=None,
                       suns=(), sun_samples: int = 16, samples: int = 1024,
                       emitters: int = 1024):
    """The preview renderer's irradiance from a :class:`ProxyScene` at
    receivers, with test spheres as further occluders (module docstring).

    Parameters
    ----------
    probe : (H, W, 3) ndarray
        What the probe centre sees (:func:`centre_probe`): the directions'
        density and the bright threshold.
    spheres : sequence of TestSphere
    skip : int or (P,) array_like, optional
        Each receiver's own sphere (not tested), -1 or None for none.

    Returns
    -------
    E, E_open : (P, 3) ndarray
        Irradiance with and without the test spheres' shadows (both with
        the proxies').
    """
    x = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    n = np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3)
    key = (id(probe), int(samples), int(emitters))
    if key not in scene.samplers or scene.samplers[key][0] is not probe:
        scene.samplers[key] = (probe,) + _samples(scene, np.asarray(probe, dtype=np.float64),
                                                  samples, emitters)
    _, bright, ddirs, dwts, epos, enrm, eint = scene.samplers[key]
    sdirs, swts = distant_samples(suns, sun_samples)
    centres = np.array([s.centre for s in spheres], dtype=np.float64).reshape(-1, 3)
    radii = np.array([s.radius for s in spheres], dtype=np.float64)
    sk = np.full(len(x), -1, dtype=np.int64) if skip is None else \
        np.ascontiguousarray(np.broadcast_to(np.asarray(skip, dtype=np.int64), (len(x),)))
    dome = np.ascontiguousarray(scene.dome, dtype=np.float32)
    return _sampled(*_args(scene), dome, bright, x, n, centres, radii, sk, ddirs, dwts,
                    np.ascontiguousarray(sdirs), np.ascontiguousarray(swts), epos, enrm, eint)


@numba.njit(cache=True, parallel=True)
def _lookup_many(textures, surface, st, bilinear):
    out = np.zeros((len(st), 3))
    for i in numba.prange(len(st)):
        buf = np.zeros(3)
        _texel(textures, surface[i], st[i, 0], st[i, 1], bilinear, buf)
        out[i, 0], out[i, 1], out[i, 2] = buf[0], buf[1], buf[2]
    return out


def _lookup_st(scene, st):
    """Texture radiance of each triangle at ``st`` (T, 2)."""
    return _lookup_many(scene.textures, scene.surface, np.ascontiguousarray(st, np.float64),
                        scene.bilinear)
