"""Rays against triangle meshes: a bounding volume hierarchy, compiled (numba).

The emissive representation's proxies are meshes on the layers'
primitives, a vertex at every pixel corner by default: a 1600x800 floor is
over a million triangles. The preview renderer and the measurements trace
millions of rays against them (:mod:`.proxy_light`), so the triangles go
into a binary BVH of axis-aligned boxes:

* **build**: top down, each node split where a binned surface-area
  heuristic (16 bins of the centroids per axis) puts it, a median split when
  that leaves one side empty, leaves of at most ``leaf_size`` triangles. A
  room's proxies are a closed shell around every ray's origin: splitting at
  the middle of the longest axis kept boxes the height of the room for many
  levels and ran 4x slower than separating the floor, the walls and the
  ceiling first as the heuristic does (benchmarks/bench_emissive.py);
* **traversal**: a stack per ray, the nearer child first, slab tests
  against the boxes and Moller-Trumbore against the triangles, both faces
  (a proxy occludes from either side). ``closest_hit`` returns the nearest
  hit's distance, triangle and barycentric coordinates; ``occluded`` stops at
  the first hit before ``tmax`` (shadow rays).

The per-ray functions :func:`ray_closest` and :func:`ray_occluded` are
public so that other compiled loops (:mod:`.proxy_light`) call them
directly. Compiled once per install (``cache=True``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["BVH", "build_bvh", "closest_hit", "occluded", "occluded_pairs", "ray_closest",
           "ray_occluded"]

#: Deepest traversal stack: a median split bounds the depth by log2(T) + 1
#: levels; 128 covers any mesh that fits in memory.
STACK = 128


@dataclass(frozen=True)
class BVH:
    """A BVH over triangles, arrays ready for the compiled traversals.

    Attributes
    ----------
    lo, hi : (N, 3) float64 ndarray
        Node bounds.
    child : (N,) int64 ndarray
        First child of an inner node (the second is ``child + 1``), -1 for a
        leaf.
    first, count : (N,) int64 ndarray
        A leaf's triangles: ``first .. first + count - 1`` in leaf order.
    v0, e1, e2 : (T, 3) float64 ndarray
        Each triangle's first vertex and its two edges, in leaf order.
    index : (T,) int64 ndarray
        Each leaf-order triangle's index in the triangles given to
        :func:`build_bvh`.
    """

    lo: np.ndarray
    hi: np.ndarray
    child: np.ndarray
    first: np.ndarray
    count: np.ndarray
    v0: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(len(self.index))


BINS = 16


@numba.njit(cache=True)
def _sah_split(tlo, thi, cen, order, s, e, cmin, cmax):
    """The binned surface-area split of triangles ``order[s:e]``: (axis,
    position), axis -1 when the centroids do not spread."""
    best, best_axis, best_pos = np.inf, -1, 0.0
    cnt = np.zeros(BINS, dtype=np.int64)
    blo = np.empty((BINS, 3))
    bhi = np.empty((BINS, 3))
    right = np.zeros(BINS)
    for a in range(3):
        ext = cmax[a] - cmin[a]
        if ext <= 0.0:
            continue
        cnt[:] = 0
        blo[:] = np.inf
        bhi[:] = -np.inf
        scale = BINS / ext
        for i in range(s, e):
            j = order[i]
            k = min(int((cen[j, a] - cmin[a]) * scale), BINS - 1)
            cnt[k] += 1
            for q in range(3):
                blo[k, q] = min(blo[k, q], tlo[j, q])
                bhi[k, q] = max(bhi[k, q], thi[j, q])
        # sweep from the right: area x count of bins k.. end
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        n = 0
        for k in range(BINS - 1, 0, -1):
            n += cnt[k]
            for q in range(3):
                lo[q] = min(lo[q], blo[k, q])
                hi[q] = max(hi[q], bhi[k, q])
            right[k] = _area(lo, hi) * n
        lo[:] = np.inf
        hi[:] = -np.inf
        n = 0
        for k in range(BINS - 1):
            n += cnt[k]
            for q in range(3):
                lo[q] = min(lo[q], blo[k, q])
                hi[q] = max(hi[q], bhi[k, q])
            if n == 0 or n == e - s:
                continue
            cost = _area(lo, hi) * n + right[k + 1]
            if cost < best:
                best, best_axis, best_pos = cost, a, cmin[a] + (k + 1) / scale
    return best_axis, best_pos


@numba.njit(cache=True, inline="always")
def _area(lo, hi):
    dx, dy, dz = max(hi[0] - lo[0], 0.0), max(hi[1] - lo[1], 0.0), max(hi[2] - lo[2], 0.0)
    return dx * dy + dy * dz + dz * dx


@numba.njit(cache=True)
def _build(tlo, thi, cen, leaf_size):
    T = len(cen)
    order = np.arange(T)
    cap = max(2 * T, 1)
    lo = np.empty((cap, 3))
    hi = np.empty((cap, 3))
    child = np.full(cap, -1, dtype=np.int64)
    first = np.zeros(cap, dtype=np.int64)
    count = np.zeros(cap, dtype=np.int64)
    stack = np.empty((STACK, 3), dtype=np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, 0, T
    top = 1
    n_nodes = 1
    while top > 0:
        top -= 1
        node, s, e = stack[top, 0], stack[top, 1], stack[top, 2]
        cmin = np.full(3, np.inf)
        cmax = np.full(3, -np.inf)
        for a in range(3):
            lo[node, a] = np.inf
            hi[node, a] = -np.inf
        for i in range(s, e):
            j = order[i]
            for a in range(3):
                lo[node, a] = min(lo[node, a], tlo[j, a])
                hi[node, a] = max(hi[node, a], thi[j, a])
                cmin[a] = min(cmin[a], cen[j, a])
                cmax[a] = max(cmax[a], cen[j, a])
        first[node], count[node] = s, e - s
        if e - s <= leaf_size or top + 2 > STACK:
            continue
        axis, split = _sah_split(tlo, thi, cen, order, s, e, cmin, cmax)
        if axis < 0:                       # the centroids coincide: a median split
            axis, split = 0, np.inf
        m = s
        for i in range(s, e):              # partition: centroids below the split first
            if cen[order[i], axis] < split:
                order[i], order[m] = order[m], order[i]
                m += 1
        if m == s or m == e:               # all on one side (equal centroids): median split
            seg = order[s:e].copy()
            keys = np.empty(e - s)
            for i in range(e - s):
                keys[i] = cen[seg[i], axis]
            srt = np.argsort(keys, kind="mergesort")
            for i in range(e - s):
                order[s + i] = seg[srt[i]]
            m = (s + e) // 2
        child[node] = n_nodes
        stack[top, 0], stack[top, 1], stack[top, 2] = n_nodes, s, m
        stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2] = n_nodes + 1, m, e
        top += 2
        n_nodes += 2
    return lo[:n_nodes].copy(), hi[:n_nodes].copy(), child[:n_nodes].copy(), \
        first[:n_nodes].copy(), count[:n_nodes].copy(), order


def build_bvh(triangles, leaf_size: int = 4) -> BVH:
    """A BVH over ``triangles``, ``(T, 3, 3)`` (T triangles, 3 corners, xyz)."""
    tri = np.ascontiguousarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    lo, hi, child, first, count, order = _build(tri.min(axis=1), tri.max(axis=1),
                                                tri.mean(axis=1), int(leaf_size))
    t = tri[order]
    return BVH(lo, hi, child, first, count, np.ascontiguousarray(t[:, 0]),
               np.ascontiguousarray(t[:, 1] - t[:, 0]), np.ascontiguousarray(t[:, 2] - t[:, 0]),
               order.astype(np.int64))


@numba.njit(cache=True, inline="always")
def _box_entry(lo, hi, k, ox, oy, oz, ix, iy, iz, tmax):
    """Entry distance of the ray into box k, or inf if it misses it before tmax."""
    t0 = (lo[k, 0] - ox) * ix
    t1 = (hi[k, 0] - ox) * ix
    tn, tf = min(t0, t1), max(t0, t1)
    t0 = (lo[k, 1] - oy) * iy
    t1 = (hi[k, 1] - oy) * iy
    tn, tf = max(tn, min(t0, t1)), min(tf, max(t0, t1))
    t0 = (lo[k, 2] - oz) * iz
    t1 = (hi[k, 2] - oz) * iz
    tn, tf = max(tn, min(t0, t1)), min(tf, max(t0, t1))
    if tf >= max(tn, 0.0) and tn <= tmax:
        return max(tn, 0.0)
    return np.inf


@numba.njit(cache=True, inline="always")
def _triangle(v0, e1, e2, j, ox, oy, oz, dx, dy, dz):
    """Moller-Trumbore, both faces: (t, b1, b2), t = inf for a miss."""
    px = dy * e2[j, 2] - dz * e2[j, 1]
    py = dz * e2[j, 0] - dx * e2[j, 2]
    pz = dx * e2[j, 1] - dy * e2[j, 0]
    det = e1[j, 0] * px + e1[j, 1] * py + e1[j, 2] * pz
    if det == 0.0:
        return np.inf, 0.0, 0.0
    inv = 1.0 / det
    sx, sy, sz = ox - v0[j, 0], oy - v0[j, 1], oz - v0[j, 2]
    b1 = (sx * px + sy * py + sz * pz) * inv
    if b1 < 0.0 or b1 > 1.0:
        return np.inf, 0.0, 0.0
    qx = sy * e1[j, 2] - sz * e1[j, 1]
    qy = sz * e1[j, 0] - sx * e1[j, 2]
    qz = sx * e1[j, 1] - sy * e1[j, 0]
    b2 = (dx * qx + dy * qy + dz * qz) * inv
    if b2 < 0.0 or b1 + b2 > 1.0:
        return np.inf, 0.0, 0.0
    t = (e2[j, 0] * qx + e2[j, 1] * qy + e2[j, 2] * qz) * inv
    return t, b1, b2


@numba.njit(cache=True)
def _inverse(d):
    if d != 0.0:
        return 1.0 / d
    return 1e300


@numba.njit(cache=True)
def ray_closest(lo, hi, child, first, count, v0, e1, e2, ox, oy, oz, dx, dy, dz, tmin, tmax,
                stack):
    """Nearest hit in ``(tmin, tmax)``: ``(t, leaf-order triangle, b1, b2)``,
    triangle -1 for none. ``stack``: a scratch int64 array of :data:`STACK`."""
    best, tri, bb1, bb2 = tmax, -1, 0.0, 0.0
    if len(v0) == 0:
        return np.inf, -1, 0.0, 0.0
    ix, iy, iz = _inverse(dx), _inverse(dy), _inverse(dz)
    if _box_entry(lo, hi, 0, ox, oy, oz, ix, iy, iz, best) == np.inf:
        return np.inf, -1, 0.0, 0.0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        k = stack[top]
        if k != 0 and _box_entry(lo, hi, k, ox, oy, oz, ix, iy, iz, best) == np.inf:
            continue                       # a nearer hit since it was pushed
        if child[k] < 0:
            for j in range(first[k], first[k] + count[k]):
                t, b1, b2 = _triangle(v0, e1, e2, j, ox, oy, oz, dx, dy, dz)
                if tmin < t < best:
                    best, tri, bb1, bb2 = t, j, b1, b2
            continue
        a, b = child[k], child[k] + 1
        ta = _box_entry(lo, hi, a, ox, oy, oz, ix, iy, iz, best)
        tb = _box_entry(lo, hi, b, ox, oy, oz, ix, iy, iz, best)
        if ta > tb:
            a, b, ta, tb = b, a, tb, ta
        if tb < np.inf:                    # the farther child below, the nearer on top
            stack[top] = b
            top += 1
        if ta < np.inf:
            stack[top] = a
            top += 1
    if tri < 0:
        return np.inf, -1, 0.0, 0.0
    return best, tri, bb1, bb2


@numba.njit(cache=True)
def ray_occluded(lo, hi, child, first, count, v0, e1, e2, ox, oy, oz, dx, dy, dz, tmin, tmax,
                 stack):
    """Whether any triangle lies on the ray within ``(tmin, tmax)``."""
    if len(v0) == 0:
        return False
    ix, iy, iz = _inverse(dx), _inverse(dy), _inverse(dz)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        k = stack[top]
        if _box_entry(lo, hi, k, ox, oy, oz, ix, iy, iz, tmax) == np.inf:
            continue
        if child[k] < 0:
            for j in range(first[k], first[k] + count[k]):
                t, _, _ = _triangle(v0, e1, e2, j, ox, oy, oz, dx, dy, dz)
                if tmin < t < tmax:
                    return True
            continue
        stack[top] = child[k]
        stack[top + 1] = child[k] + 1
        top += 2
    return False


@numba.njit(cache=True, parallel=True)
def _closest_many(lo, hi, child, first, count, v0, e1, e2, index, o, d, tmin, tmax):
    n = len(d)
    t = np.full(n, np.inf)
    tri = np.full(n, -1, dtype=np.int64)
    b = np.zeros((n, 2))
    for i in numba.prange(n):
        stack = np.empty(STACK, dtype=np.int64)
        ti, j, b1, b2 = ray_closest(lo, hi, child, first, count, v0, e1, e2, o[i, 0], o[i, 1],
                                    o[i, 2], d[i, 0], d[i, 1], d[i, 2], tmin, tmax[i], stack)
        if j >= 0:
            t[i], tri[i], b[i, 0], b[i, 1] = ti, index[j], b1, b2
    return t, tri, b


@numba.njit(cache=True, parallel=True)
def _occluded_many(lo, hi, child, first, count, v0, e1, e2, o, d, tmin, tmax):
    n = len(d)
    out = np.zeros(n, dtype=np.bool_)
    for i in numba.prange(n):
        stack = np.empty(STACK, dtype=np.int64)
        out[i] = ray_occluded(lo, hi, child, first, count, v0, e1, e2, o[i, 0], o[i, 1], o[i, 2],
                              d[i, 0], d[i, 1], d[i, 2], tmin, tmax[i], stack)
    return out


@numba.njit(cache=True, parallel=True)
def _occluded_pairs(lo, hi, child, first, count, v0, e1, e2, o, d, tmin, tmax):
    p, k = len(o), len(d)
    out = np.zeros((p, k), dtype=np.bool_)
    for i in numba.prange(p):
        stack = np.empty(STACK, dtype=np.int64)
        for j in range(k):
            out[i, j] = ray_occluded(lo, hi, child, first, count, v0, e1, e2, o[i, 0], o[i, 1],
                                     o[i, 2], d[j, 0], d[j, 1], d[j, 2], tmin, tmax, stack)
    return out


def _rays(origins, dirs, tmax):
    d = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    o = np.ascontiguousarray(np.broadcast_to(np.asarray(origins, dtype=np.float64), d.shape))
    tm = np.ascontiguousarray(np.broadcast_to(np.asarray(tmax, dtype=np.float64), d.shape[:1]))
    return o, d, tm


def closest_hit(bvh: BVH, origins, dirs, *, tmin: float = 1e-7, tmax=np.inf):
    """Nearest hit of each ray ``origins + t dirs``, ``tmin < t < tmax``.

    Parameters
    ----------
    origins : (3,) or (N, 3) array_like
    dirs : (N, 3) array_like
        Directions (any length: ``t`` is in its units).
    tmax : float or (N,) array_like

    Returns
    -------
    t : (N,) ndarray
        inf for a miss.
    triangle : (N,) int64 ndarray
        Index into the triangles given to :func:`build_bvh`, -1 for a miss.
    bary : (N, 2) ndarray
        The hit's barycentric weights of the triangle's corners 1 and 2
        (corner 0's is ``1 - b1 - b2``).
    """
    o, d, tm = _rays(origins, dirs, tmax)
    return _closest_many(bvh.lo, bvh.hi, bvh.child, bvh.first, bvh.count, bvh.v0, bvh.e1,
                         bvh.e2, bvh.index, o, d, float(tmin), tm)


def occluded(bvh: BVH, origins, dirs, *, tmin: float = 1e-7, tmax=np.inf) -> np.ndarray:
    """Whether each ray meets a triangle within ``(tmin, tmax)``: (N,) bool."""
    o, d, tm = _rays(origins, dirs, tmax)
    return _occluded_many(bvh.lo, bvh.hi, bvh.child, bvh.first, bvh.count, bvh.v0, bvh.e1,
                          bvh.e2, o, d, float(tmin), tm)


def occluded_pairs(bvh: BVH, origins, dirs, *, tmin: float = 1e-7) -> np.ndarray:
    """Whether the ray from each origin along each direction meets a
    triangle (unbounded shadow rays toward distant light): ``(P, K)`` bool."""
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    return _occluded_pairs(bvh.lo, bvh.hi, bvh.child, bvh.first, bvh.count, bvh.v0, bvh.e1,
                           bvh.e2, o, d, float(tmin), np.inf)
