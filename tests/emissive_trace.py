"""A brute-force tracer of the emissive representation from the probe centre.

Independent of :mod:`envydepth_usd.emissive.mesh`'s lattice logic: the
surfaces are taken as plain triangle soups (quads split as a renderer splits
them), every ray is intersected (Moller-Trumbore) with the triangles whose
centroid lies in its pixel or near it (a bucketing only: a triangle spans
about a lattice cell), and a hit reads the texture at the barycentric ``st``
as a renderer does. Rays that hit nothing read the dome.
"""

from __future__ import annotations

import numpy as np

from envydepth_usd.emissive.texture import bilinear_lookup
from envydepth_usd.latlong import direction_to_uv, uv_to_direction, uv_to_pixel


def triangles(surface):
    """``(T, 3)`` vertex indices of a surface's faces, fans from each face's
    first vertex."""
    counts = surface.face_vertex_counts
    idx = surface.face_vertex_indices
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    out = []
    for k in range(1, counts.max() - 1):
        f = counts > k + 1
        s = starts[f]
        out.append(np.stack([idx[s], idx[s + k], idx[s + k + 1]], axis=1))
    return np.concatenate(out)


def sample_directions(h, w, n):
    """``n x n`` stratified directions a pixel (cell centres in ``(u, v)``)
    and each sub-cell's exact solid angle: ``(h * n, w * n, 3)``, ``(h * n,)``."""
    u = (np.arange(w * n) + 0.5) / (w * n)
    v = (np.arange(h * n) + 0.5) / (h * n)
    uu, vv = np.meshgrid(u, v)
    edges = np.cos(np.pi * np.arange(h * n + 1) / (h * n))
    dom = (2 * np.pi / (w * n)) * (edges[:-1] - edges[1:])
    return uv_to_direction(uu, vv), dom


class Tracer:
    """Nearest hits of rays from the origin against a representation's
    surfaces (the representation's probe size ``(h, w)`` for bucketing; a
    ray is tested against the triangles whose centroid is within ``reach``
    pixels of its own, by default the surfaces' largest lattice)."""

    def __init__(self, surfaces, h, w, reach=None):
        self.h, self.w = h, w
        self.reach = reach if reach is not None else max([getattr(s, "lattice", 1)
                                                          for s in surfaces] + [1])
        self.surfaces = surfaces
        tris, owner = [], []
        for k, s in enumerate(surfaces):
            t = triangles(s)
            tris.append(t)
            owner.append(np.full(len(t), k))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, np.int64)
        self.p = [s.points for s in surfaces]
        self.tri = tris
        # global triangle arrays: vertex positions and st
        self.a = np.concatenate([s.points[t[:, 0]] for s, t in zip(surfaces, tris)])
        self.b = np.concatenate([s.points[t[:, 1]] for s, t in zip(surfaces, tris)])
        self.c = np.concatenate([s.points[t[:, 2]] for s, t in zip(surfaces, tris)])
        self.sa = np.concatenate([s.st[t[:, 0]] for s, t in zip(surfaces, tris)]).astype(np.float64)
        self.sb = np.concatenate([s.st[t[:, 1]] for s, t in zip(surfaces, tris)]).astype(np.float64)
        self.sc = np.concatenate([s.st[t[:, 2]] for s, t in zip(surfaces, tris)]).astype(np.float64)
        u, v = direction_to_uv((self.a + self.b + self.c) / 3.0)
        r, c = uv_to_pixel(u, v, h, w)
        key = r * w + c
        order = np.argsort(key, kind="stable")
        self.order = order
        self.start = np.searchsorted(key[order], np.arange(h * w))
        self.stop = np.searchsorted(key[order], np.arange(h * w), side="right")

    def trace(self, d):
        """``(N,)`` triangle index (-1: none), ``(N,)`` distance, ``(N, 2)`` st."""
        d = np.asarray(d, dtype=np.float64).reshape(-1, 3)
        n = d.shape[0]
        best_t = np.full(n, np.inf)
        best = -np.ones(n, dtype=np.int64)
        best_st = np.zeros((n, 2))
        u, v = direction_to_uv(d)
        r, c = uv_to_pixel(u, v, self.h, self.w)
        span = range(-self.reach, self.reach + 1)
        for dr in span:
            for dc in span:
                rr = r + dr
                cc = (c + dc) % self.w
                over = (rr < 0) | (rr >= self.h)
                cc = np.where(over, (cc + self.w // 2) % self.w, cc)
                rr = np.clip(rr, 0, self.h - 1)
                key = rr * self.w + cc
                lo, hi = self.start[key], self.stop[key]
                for slot in range(int((hi - lo).max(initial=0))):
                    has = lo + slot < hi
                    rays = np.nonzero(has)[0]
                    tri = self.order[lo[rays] + slot]
                    self._hit(d[rays], rays, tri, best_t, best, best_st)
        return best, best_t, best_st

    def _hit(self, d, rays, tri, best_t, best, best_st):
        a, b, c = self.a[tri], self.b[tri], self.c[tri]
        e1, e2 = b - a, c - a
        pv = np.cross(d, e2)
        det = (e1 * pv).sum(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = -a
            bu = (tv * pv).sum(1) * inv
            qv = np.cross(tv, e1)
            bv = (d * qv).sum(1) * inv
            t = (e2 * qv).sum(1) * inv
        eps = 1e-9
        ok = ((np.abs(det) > 1e-300) & (bu >= -eps) & (bv >= -eps) & (bu + bv <= 1 + eps)
              & (t > 0) & (t < best_t[rays]))
        rays, tri, bu, bv, t = rays[ok], tri[ok], bu[ok], bv[ok], t[ok]
        best_t[rays] = t
        best[rays] = tri
        best_st[rays] = ((1 - bu - bv)[:, None] * self.sa[tri] + bu[:, None] * self.sb[tri]
                         + bv[:, None] * self.sc[tri])

    def radiance(self, d, dome, filtering="nearest"):
        """Radiance seen along ``d`` (``(N, 3)``): a hit surface's texture at
        the hit's st (``nearest`` texel or ``bilinear``), else the dome's
        pixel."""
        hit, _, st = self.trace(d)
        d = np.asarray(d).reshape(-1, 3)
        h, w = dome.shape[:2]
        u, v = direction_to_uv(d)
        r, c = uv_to_pixel(u, v, h, w)
        out = np.asarray(dome, dtype=np.float64)[r, c].copy()
        got = hit >= 0
        for k, s in enumerate(self.surfaces):
            m = got & (self.owner[np.maximum(hit, 0)] == k)
            if not m.any():
                continue
            if filtering == "nearest":
                tr, tc = uv_to_pixel(st[m, 0], 1.0 - st[m, 1], h, w)
                out[m] = s.texture[tr, tc]
            else:
                out[m] = bilinear_lookup(s.texture, st[m, 0], st[m, 1])
        return out, hit


def centre_irradiance(rep, normals, n=6, filtering="nearest"):
    """Irradiance at the probe centre of a representation (surfaces + dome)
    for ``normals`` (``(M, 3)``), from ``n x n`` rays a pixel; and the same
    quadrature of the lat-long ``radiance`` alone, as the second value when
    ``rep`` is a (representation, radiance) pair."""
    rep, radiance = rep
    h, w = radiance.shape[:2]
    d, dom = sample_directions(h, w, n)
    tr = Tracer(rep.surfaces, h, w)
    L, _ = tr.radiance(d.reshape(-1, 3), rep.dome, filtering)
    u, v = direction_to_uv(d.reshape(-1, 3))
    r, c = uv_to_pixel(u, v, h, w)
    L0 = np.asarray(radiance, dtype=np.float64)[r, c]
    wgt = np.repeat(dom, w * n)
    cos = np.maximum(np.asarray(normals, dtype=np.float64) @ d.reshape(-1, 3).T, 0.0) * wgt
    return cos @ L, cos @ L0
