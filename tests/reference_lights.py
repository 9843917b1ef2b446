"""The light-budget reduction as it was first written (numpy, a Python heap),
frozen as the reference of :func:`envydepth_usd.lights.reduce_vpls`, and the
budget's split over layers (:func:`~envydepth_usd.lights.allocate_budget`).

The product's reduction runs the same top-down split compiled
(:mod:`envydepth_usd.lightcuts`); the tests check that it gives the same
clusters and the same light values as this statement of it. Do not edit
this copy to follow the product: it is the yardstick.
"""

from __future__ import annotations

import heapq

import numpy as np

from envydepth_usd.lights import LightSet
from envydepth_usd.reconstruction import VPLSet

__all__ = ["reference_reduce_vpls", "reference_allocate_budget"]

# the constants as they were (envydepth_usd.lights)
W_NORMAL = 0.25
W_COLOUR = 1.0
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
STATS_SAMPLE = 2048
MIN_COS_RATIO = 0.5


def _centre_weights(positions, normals, intensity):
    d = np.linalg.norm(positions, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = -np.einsum("ij,ij->i", normals, positions) / d
        e_rgb = intensity * (np.maximum(cos, 0.0) / (d * d))[:, None]
    return d, np.nan_to_num(e_rgb, nan=0.0, posinf=0.0)


def _features(positions, normals, intensity):
    """Per-VPL features scaled so that a unit of variance costs the same."""
    s = np.maximum(intensity.sum(axis=1, keepdims=True), 1e-30)
    chroma = intensity / s
    return np.concatenate([positions, normals * np.sqrt(W_NORMAL),
                           chroma * np.sqrt(W_COLOUR)], axis=1)


def _stats(f, w, d):
    """(cost, axis, threshold) of a cluster; cost -1 when it cannot split."""
    n = len(w)
    if n < 2:
        return -1.0, 0, 0.0
    wt = w.sum()
    if wt <= 0:
        w = np.ones(n)
        wt = float(n)
    mean = (w @ f) / wt
    var = (w @ (f * f)) / wt - mean * mean
    var = np.maximum(var, 0.0)
    dm = max(float((w @ d) / wt), 1e-3)
    var[:3] /= dm * dm
    axis = int(np.argmax(var))
    col = f[:, axis]
    if col.max() - col.min() <= 1e-12 * max(1.0, abs(col).max()):
        return -1.0, 0, 0.0
    return float(wt * var.sum()), axis, float(mean[axis])


def reference_reduce_vpls(vpls: VPLSet, budget: int) -> LightSet:
    """Reduce one layer's VPLs to at most ``budget`` cluster lights.

    Parameters
    ----------
    vpls : VPLSet
        The layer's VPLs.
    budget : int
        Most lights (>= 1). A set with fewer VPLs keeps one light per VPL.

    Returns
    -------
    LightSet
        Deterministic for a given input (module docstring).
    """
    p = np.asarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
    n_vpl = len(p)
    if n_vpl == 0:
        return LightSet.empty()
    nrm = np.asarray(vpls.normals, dtype=np.float64).reshape(-1, 3)
    I = np.maximum(np.asarray(vpls.intensity, dtype=np.float64).reshape(-1, 3), 0.0)
    d, e_rgb = _centre_weights(p, nrm, I)
    w = e_rgb @ LUMINANCE
    f = _features(p, nrm, I)
    budget = max(1, int(budget))

    clusters: list[np.ndarray] = [np.arange(n_vpl)]
    heap: list[tuple] = []

    def push(j):
        idx = clusters[j]
        # Large clusters: statistics from an even stride of STATS_SAMPLE
        # members (the split itself still sees every member): O(N log K).
        step = max(1, len(idx) // STATS_SAMPLE)
        sub = idx[::step]
        cost, axis, thr = _stats(f[sub], w[sub], d[sub])
        cost *= step
        if cost > 0:
            heapq.heappush(heap, (-cost, j, axis, thr))

    push(0)
    while len(clusters) < budget and heap:
        _, j, axis, thr = heapq.heappop(heap)
        idx = clusters[j]
        left = f[idx, axis] <= thr
        if left.all() or not left.any():
            continue
        clusters[j] = idx[left]
        clusters.append(idx[~left])
        push(j)
        push(len(clusters) - 1)

    labels = np.empty(n_vpl, dtype=np.int64)
    for j, idx in enumerate(clusters):
        labels[idx] = j
    dw = np.asarray(vpls.solid_angle, dtype=np.float64).reshape(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = -np.einsum("ij,ij->i", nrm, p) / d
    area = dw * d * d / np.maximum(np.nan_to_num(cos, nan=1.0), 1e-3)
    return _cluster_lights(p, nrm, I, e_rgb, labels, len(clusters), area)


def _cluster_lights(p, nrm, I, e_rgb, labels, k, area) -> LightSet:
    lum = I @ LUMINANCE
    wsum = np.bincount(labels, weights=lum, minlength=k)
    counts = np.bincount(labels, minlength=k)

    def wmean(x, weights, norm):
        return np.stack([np.bincount(labels, weights=x[:, a] * weights, minlength=k)
                         for a in range(x.shape[1])], axis=1) / norm[:, None]

    flat = wsum <= 0
    wt = np.where(flat[labels], 1.0, lum)
    norm = np.where(flat, counts, wsum).astype(np.float64)
    centre = wmean(p, wt, norm)
    axis = wmean(nrm, wt, norm)
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    e_c = np.stack([np.bincount(labels, weights=e_rgb[:, a], minlength=k) for a in range(3)],
                   axis=1)
    dc = np.linalg.norm(centre, axis=1)
    cos_c = -np.einsum("ij,ij->i", axis, centre) / np.maximum(dc, 1e-12)
    # On a plane cos_c is the clusters' own (small far away, legitimately);
    # only a cluster bent round a corner has a mean normal much more grazing
    # than its members: limit the gain there to 1 / MIN_COS_RATIO.
    cos_i = np.maximum(-np.einsum("ij,ij->i", nrm, p) / np.maximum(np.linalg.norm(p, axis=1),
                                                                   1e-12), 0.0)
    cos_mean = np.bincount(labels, weights=wt * cos_i, minlength=k) / np.maximum(norm, 1e-300)
    intensity = e_c * (dc * dc / np.maximum(cos_c, MIN_COS_RATIO * cos_mean))[:, None]
    # a cluster facing away from the probe sends nothing there: keep its power
    power = np.stack([np.bincount(labels, weights=I[:, a], minlength=k) for a in range(3)],
                     axis=1)
    away = e_c.sum(axis=1) <= 0
    intensity[away] = power[away]
    radii = np.sqrt(np.bincount(labels, weights=area, minlength=k) / np.pi)
    return LightSet(centre, axis, intensity, counts.astype(np.int64), labels, radii)


def reference_allocate_budget(layer_vpls, total: int) -> list[int]:
    """Split a stage's light budget over its layers.

    Each non-empty layer gets at least one light and at most one per VPL; the
    rest goes in proportion to the layer's luminance irradiance at the probe
    centre (largest remainders first, then to layers still below their VPL
    count).

    Parameters
    ----------
    layer_vpls : sequence of VPLSet
    total : int
        The stage's budget (>= 1).

    Returns
    -------
    list of int
    """
    sizes = np.array([len(v) for v in layer_vpls], dtype=np.int64)
    out = np.zeros(len(sizes), dtype=np.int64)
    live = sizes > 0
    if not live.any():
        return out.tolist()
    weight = np.zeros(len(sizes))
    for i, v in enumerate(layer_vpls):
        if sizes[i]:
            p = np.asarray(v.positions, dtype=np.float64).reshape(-1, 3)
            _, e = _centre_weights(p, np.asarray(v.normals, dtype=np.float64).reshape(-1, 3),
                                   np.maximum(np.asarray(v.intensity, dtype=np.float64), 0))
            weight[i] = max(float((e @ LUMINANCE).sum()), 1e-30)
    out[live] = 1
    left = int(total) - int(live.sum())
    while left > 0:
        room = sizes - out
        open_ = room > 0
        if not open_.any():
            break
        share = np.where(open_, weight, 0.0)
        share = share / share.sum() * left
        add = np.minimum(np.floor(share).astype(np.int64), room)
        if add.sum() == 0:
            order = np.argsort(-(share - np.floor(share)), kind="stable")
            for i in order:
                if left == 0:
                    break
                if room[i] > 0:
                    out[i] += 1
                    left -= 1
            continue
        out += add
        left -= int(add.sum())
    return out.tolist()
