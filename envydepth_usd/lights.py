"""Light-budget reduction: a layer's VPLs become a few thousand cluster lights.

Renderers cannot take a million lights (docs/formats/output-stage.md, "Renderer-facing
lights"), so each layer's VPL set is reduced to a budget of *cluster lights*.
Pure numpy; :mod:`envydepth_usd.usd.author` turns a :class:`LightSet` into
the ``lightRepresentation`` variants.

Emission model
--------------
A cluster light is, like a VPL, a one-sided Lambertian point emitter: toward a
direction at angle theta from its axis ``a`` it emits ``I cos(theta)`` (zero
behind). What it must reproduce is the light reaching the space *in front* of
the surfaces, not the total power.

Clustering (lightcuts-style, top-down)
--------------------------------------
Every VPL has a weight ``e_i = Y(I_i) max(0, cos theta_i) / d_i^2``, its
luminance irradiance toward the probe centre. Starting from one cluster per
layer, the cluster with the largest cost ::

    cost = sum(e) * (var(position) / d_mean^2 + W_NORMAL var(normal)
                     + W_COLOUR var(chromaticity))

(weighted variances; positions in units of the cluster's mean distance to the
probe, i.e. the angular size seen from the centre) is split in two at the
weighted mean of its most spread feature, until the budget is spent or no
cluster can be split (statistics of clusters above :data:`STATS_SAMPLE`
members come from an even stride of them). The result depends only on the
input (no random seeds). The split runs compiled (:mod:`.lightcuts`), with
numpy's very arithmetic wherever rounding could change a decision.
Lightcuts (Walter et al. 2005) bounds the error of a cluster by its
intensity times its geometric spread; this cost is that bound's shape for
receivers near the probe.

Cluster light
-------------
Position: the luminance-weighted centroid ``c``. Axis: the normalised
luminance-weighted mean normal. Intensity, per channel, chosen so that a
receiver at the probe centre facing the light gets exactly the cluster's
irradiance::

    I_c = (sum_i I_i cos theta_i / d_i^2) |c|^2 / cos theta_c

with ``cos theta_c`` the angle between ``a`` and the direction back to the
probe (at least half its VPLs' mean ``cos theta``, against clusters bent
round a corner). Away from the centre and
for other normals the match is approximate; the error shrinks with the
cluster size and is measured (``benchmarks/bench_lights.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .defaults import DEFAULT_BUDGET
from .reconstruction import VPLSet
from .timing import step
from .vpl import point_light_factors, receivers

__all__ = ["DEFAULT_BUDGET", "W_NORMAL", "W_COLOUR", "LightSet", "reduce_vpls", "reduce_layers",
           "allocate_budget", "light_irradiance", "fibonacci_directions",
           "receivers_in_front", "relative_errors", "LUMINANCE", "PALETTE_SIZE",
           "LEVEL_RATIO", "Palette", "palette"]

#: Weight of the normal spread (unit vectors) against the angular spread.
W_NORMAL = 0.25
#: Weight of the chromaticity spread (r, g, b / sum) against the angular spread.
W_COLOUR = 1.0
#: Rec.709 luminance weights (the working space's Y).
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: Most members a cluster's split statistics are computed from.
STATS_SAMPLE = 2048
#: Smallest cos(theta_c), relative to its VPLs' mean cos(theta), used to
#: calibrate a cluster's intensity.
MIN_COS_RATIO = 0.5


@dataclass
class LightSet:
    """Cluster lights of one layer, struct of arrays.

    Attributes
    ----------
    positions : (K, 3) ndarray
        Metres, probe frame.
    axes : (K, 3) ndarray
        Unit emission axes (the light emits into ``axes . w > 0``).
    intensity : (K, 3) ndarray
        On-axis radiant intensity (probe radiance units x m^2), RGB.
    counts : (K,) ndarray of int
        VPLs per cluster.
    labels : (N,) ndarray of int
        Cluster of each input VPL (empty when not kept).
    radii : (K,) ndarray or None
        Radius of the disc with the cluster's surface area (sum of its
        pixels' footprints ``dOmega d^2 / cos theta``), m; None if unknown.
    """

    positions: np.ndarray
    axes: np.ndarray
    intensity: np.ndarray
    counts: np.ndarray
    labels: np.ndarray
    radii: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @classmethod
    def empty(cls) -> LightSet:
        z = np.zeros((0, 3))
        return cls(z, z.copy(), z.copy(), np.zeros(0, np.int64), np.zeros(0, np.int64))

    @classmethod
    def concatenate(cls, sets) -> LightSet:
        sets = [s for s in sets if len(s)]
        if not sets:
            return cls.empty()
        radii = (np.concatenate([s.radii for s in sets])
                 if all(s.radii is not None for s in sets) else None)
        return cls(np.concatenate([s.positions for s in sets]),
                   np.concatenate([s.axes for s in sets]),
                   np.concatenate([s.intensity for s in sets]),
                   np.concatenate([s.counts for s in sets]), np.zeros(0, np.int64), radii)


def _centre_irradiance(vpls) -> float:
    """A layer's luminance irradiance toward the probe centre (> 0): the sum
    of its VPLs' weights ``e`` (module docstring), as the reduction weighs them."""
    from .lightcuts import centre_terms

    p = np.ascontiguousarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
    nrm = np.ascontiguousarray(vpls.normals, dtype=np.float64).reshape(-1, 3)
    I = np.maximum(np.asarray(vpls.intensity, dtype=np.float64).reshape(-1, 3), 0.0)
    dot = np.einsum("ij,ij->i", nrm, p)
    _, e, _, _ = centre_terms(p, nrm, I, dot, np.zeros(0))
    return max(float((e @ LUMINANCE).sum()), 1e-30)


def reduce_vpls(vpls: VPLSet, budget: int) -> LightSet:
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
    with step("reduction"):
        return _reduce(vpls, budget)


def reduce_layers(layer_vpls, budgets, threads: int | None = None) -> list[LightSet]:
    """:func:`reduce_vpls` of each layer, the layers on ``threads`` threads
    (default: the CPUs, at most 4); the same lights as one after the other.

    The compiled loops release the GIL, so layers reduce side by side; a
    stage's large layers (floor, ceiling, walls) are each about a third.

    Parameters
    ----------
    layer_vpls : sequence of VPLSet
    budgets : sequence of int
        Each layer's budget (:func:`allocate_budget`).
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    jobs = list(zip(layer_vpls, budgets))
    threads = min(4, os.cpu_count() or 1) if threads is None else max(1, int(threads))
    with step("reduction"):
        if threads == 1 or sum(len(v) > 10_000 for v, _ in jobs) < 2:
            return [_reduce(v, b) for v, b in jobs]
        # largest first, so that the last to start is a small one
        order = sorted(range(len(jobs)), key=lambda i: -len(jobs[i][0]))
        out: list = [None] * len(jobs)
        with ThreadPoolExecutor(max_workers=threads) as pool:
            done = {i: pool.submit(_reduce, *jobs[i]) for i in order}
            for i, fut in done.items():
                out[i] = fut.result()
        return out


def _reduce(vpls, budget):
    # numba: only where a reduction runs (not for ``envydepth info``)
    from .lightcuts import centre_terms, features, split_clusters

    p = np.ascontiguousarray(vpls.positions, dtype=np.float64).reshape(-1, 3)
    n_vpl = len(p)
    if n_vpl == 0:
        return LightSet.empty()
    nrm = np.ascontiguousarray(vpls.normals, dtype=np.float64).reshape(-1, 3)
    I = np.maximum(np.asarray(vpls.intensity, dtype=np.float64).reshape(-1, 3), 0.0)
    dot = np.einsum("ij,ij->i", nrm, p)
    # the weights' terms, the lights' areas and cosines, in one pass
    dw = np.ascontiguousarray(vpls.solid_angle, dtype=np.float64).reshape(-1)
    d, e_rgb, area, cos_i = centre_terms(p, nrm, I, dot, dw)
    w = e_rgb @ LUMINANCE
    f = features(p, nrm, I, float(np.sqrt(W_NORMAL)), float(np.sqrt(W_COLOUR)))
    budget = max(1, int(budget))
    labels, k = split_clusters(f, w, d, budget, STATS_SAMPLE)
    return _cluster_lights(p, nrm, I, e_rgb, cos_i, labels, k, area)


def _cluster_lights(p, nrm, I, e_rgb, cos_i, labels, k, area) -> LightSet:
    from .lightcuts import cluster_sums

    lum = I @ LUMINANCE
    counts, norm, centre, axis, e_c, power, cos_sum, area_sum = cluster_sums(
        labels, k, p, nrm, I, e_rgb, np.ascontiguousarray(lum), cos_i, area)
    centre /= norm[:, None]
    axis /= norm[:, None]
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    dc = np.linalg.norm(centre, axis=1)
    cos_c = -np.einsum("ij,ij->i", axis, centre) / np.maximum(dc, 1e-12)
    # On a plane cos_c is the clusters' own (small far away, legitimately);
    # only a cluster bent round a corner has a mean normal much more grazing
    # than its members: limit the gain there to 1 / MIN_COS_RATIO.
    cos_mean = cos_sum / np.maximum(norm, 1e-300)
    intensity = e_c * (dc * dc / np.maximum(cos_c, MIN_COS_RATIO * cos_mean))[:, None]
    # a cluster facing away from the probe sends nothing there: keep its power
    away = e_c.sum(axis=1) <= 0
    intensity[away] = power[away]
    radii = np.sqrt(area_sum / np.pi)
    return LightSet(centre, axis, intensity, counts, labels, radii)


def allocate_budget(layer_vpls, total: int) -> list[int]:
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
            weight[i] = _centre_irradiance(v)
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


def light_irradiance(lights: LightSet, points, normals, *, lobe: str = "cosine",
                     chunk: int = 4096) -> np.ndarray:
    """Irradiance from cluster lights at receivers (no occlusion).

    Parameters
    ----------
    lights : LightSet
    points, normals : (M, 3) array_like
        Receiver positions and unit normals.
    lobe : {"cosine", "hemisphere"}
        ``cosine``: the light emits ``I cos(theta)`` in front of its axis (the
        model the stage's lights are authored for). ``hemisphere``: it emits
        ``I`` uniformly in front and nothing behind (a SphereLight whose
        ShapingAPI focus a renderer ignores; for measuring that case).

    Returns
    -------
    (M, 3) ndarray
    """
    if lobe not in ("cosine", "hemisphere"):
        raise ValueError(f"unknown lobe {lobe!r}")
    x, nx, out = receivers(points, normals)
    for s in range(0, len(lights), chunk):
        g = point_light_factors(x, nx, lights.positions[s:s + chunk], lights.axes[s:s + chunk],
                                lobe)
        out += g @ lights.intensity[s:s + chunk]
    return out


# --------------------------------------------------------------------------
# measurement helpers (benchmark and tests)

def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors (spherical Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    y = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - y * y))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1)


def receivers_in_front(vpl_sets, n: int = 256, r_min: float = 0.3, r_max: float = 1.5,
                       clearance: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic receivers ``r_min``..``r_max`` from the probe centre,
    in the space in front of the surfaces.

    A candidate is kept when it lies at least ``clearance`` in front of the
    nearest VPL's surface (``n . (x - y) > clearance``): inside the room,
    not in or behind a wall. Normals are a second Fibonacci lattice.

    Returns
    -------
    points, normals : (M, 3) ndarray, M <= n
    """
    y = np.concatenate([np.asarray(v.positions).reshape(-1, 3) for v in vpl_sets])
    ny = np.concatenate([np.asarray(v.normals).reshape(-1, 3) for v in vpl_sets])
    k = 4 * n
    dirs = fibonacci_directions(k)
    radii = r_min + (r_max - r_min) * ((np.arange(k) * 0.6180339887498949) % 1.0)
    cand = dirs * radii[:, None]
    keep = np.ones(k, dtype=bool)
    if len(y):
        step = max(1, len(y) // 20000)
        ys, ns = y[::step], ny[::step]
        for s in range(0, k, 256):
            c = cand[s:s + 256]
            d2 = ((c[:, None, :] - ys[None, :, :]) ** 2).sum(-1)
            j = np.argmin(d2, axis=1)
            front = np.einsum("ij,ij->i", ns[j], c - ys[j])
            keep[s:s + 256] = front > clearance
    pts = cand[keep][:n]
    nrm = fibonacci_directions(len(pts))[::-1].copy()
    return pts, nrm


def relative_errors(got, want, floor: float = 0.05) -> tuple[float, float]:
    """(max, RMS) relative luminance error of ``got`` against ``want``.

    Receivers whose true luminance irradiance is below ``floor`` times the
    largest are left out (their relative error says nothing about what a
    render shows).
    """
    g = np.asarray(got) @ LUMINANCE
    w = np.asarray(want) @ LUMINANCE
    ok = w > floor * w.max() if len(w) and w.max() > 0 else np.zeros(len(w), bool)
    if not ok.any():
        return 0.0, 0.0
    r = (g[ok] - w[ok]) / w[ok]
    return float(np.abs(r).max()), float(np.sqrt(np.mean(r * r)))


# --------------------------------------------------------------------------
# instancing: colours from a palette, intensity from the instance scale

#: Colours in the palette of the ``instanced`` variant.
PALETTE_SIZE = 16
#: Intensity ratio between neighbouring prototypes of one colour.
LEVEL_RATIO = 1.25


@dataclass
class Palette:
    """How the ``instanced`` variant represents a :class:`LightSet`.

    USD cannot vary a light's colour or intensity per instance, only its
    transform. So each light takes the prototype of
    the nearest of a few colours at the nearest of a ladder of intensities,
    and the instance's uniform scale ``s`` makes up the rest: an
    unnormalized SphereLight keeps its radiance while its world-space radius
    ``s r`` grows, so its intensity is ``pi (s r)^2 L`` (UsdLux
    ``normalize = false``).

    Attributes
    ----------
    colours : (P, 3) ndarray
        Prototype colours, largest channel 1 (several prototypes share one).
    radiance : (P,) ndarray
        Prototype surface radiance (``inputs:intensity``): its level.
    labels : (K,) ndarray of int
        Prototype of each light.
    scales : (K,) ndarray
        Instance scale of each light, within ``LEVEL_RATIO ** +-0.5``.
    """

    colours: np.ndarray
    radiance: np.ndarray
    labels: np.ndarray
    scales: np.ndarray

    def intensity(self, radius: float) -> np.ndarray:
        """(K, 3) on-axis intensity the instances give for prototype ``radius``."""
        r = self.scales * radius
        return (np.pi * r * r * self.radiance[self.labels])[:, None] * self.colours[self.labels]


def _kmeans(x, w, k, iterations=30):
    """Deterministic weighted k-means: farthest-point start from the heaviest."""
    first = int(np.argmax(w))
    centres = [x[first]]
    dmin = ((x - x[first]) ** 2).sum(1)
    for _ in range(1, k):
        j = int(np.argmax(dmin * np.maximum(w, 1e-30)))
        if dmin[j] <= 0:
            break
        centres.append(x[j])
        dmin = np.minimum(dmin, ((x - x[j]) ** 2).sum(1))
    c = np.array(centres)
    for _ in range(iterations):
        lab = np.argmin(((x[:, None, :] - c[None]) ** 2).sum(-1), axis=1)
        ws = np.bincount(lab, weights=w, minlength=len(c))
        new = np.stack([np.bincount(lab, weights=w * x[:, a], minlength=len(c))
                        for a in range(x.shape[1])], 1)
        new = np.where(ws[:, None] > 0, new / np.maximum(ws, 1e-300)[:, None], c)
        if np.allclose(new, c, atol=1e-12, rtol=0):
            break
        c = new
    lab = np.argmin(((x[:, None, :] - c[None]) ** 2).sum(-1), axis=1)
    return c, lab


def palette(lights: LightSet, radius: float, size: int = PALETTE_SIZE) -> Palette:
    """Prototypes for the ``instanced`` variant: ``size`` colours
    (luminance-weighted k-means on chromaticity) times intensity levels
    :data:`LEVEL_RATIO` apart; each instance's scale (within
    ``LEVEL_RATIO ** +-0.5``) makes its luminance intensity exact, so under
    UsdLux only the chromaticity is approximated, and a renderer that ignores
    instance scale for a light's power (Blender/Cycles) is off by at most a
    factor ``LEVEL_RATIO ** +-1`` per light, by about nothing on average.

    Parameters
    ----------
    lights : LightSet
        Lights with positive luminance intensity.
    radius : float
        Prototype SphereLight radius (m).
    size : int
        Most prototypes.
    """
    I = np.maximum(lights.intensity, 0.0)
    y = I @ LUMINANCE
    if len(lights) == 0:
        return Palette(np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0))
    chroma = I / np.maximum(I.sum(1, keepdims=True), 1e-30)
    centres, lab = _kmeans(chroma, y, max(1, min(size, len(lights))))
    used, lab = np.unique(lab, return_inverse=True)
    col = centres[used]
    col = col / np.maximum(col.max(1, keepdims=True), 1e-30)
    # intensity levels LEVEL_RATIO apart below each colour's brightest light
    top = np.zeros(len(col))
    np.maximum.at(top, lab, y)
    with np.errstate(divide="ignore"):
        level = np.rint(np.log(top[lab] / np.maximum(y, 1e-300)) / np.log(LEVEL_RATIO))
    level = np.clip(level, 0, 10 ** 6).astype(np.int64)
    keys, proto = np.unique(np.stack([lab, level], axis=1), axis=0, return_inverse=True)
    proto = proto.ravel()
    pcol = col[keys[:, 0]]
    ylev = top[keys[:, 0]] * LEVEL_RATIO ** (-keys[:, 1].astype(np.float64))
    rad = ylev / (np.pi * radius * radius * np.maximum(pcol @ LUMINANCE, 1e-30))
    s = np.sqrt(y / np.maximum(ylev[proto], 1e-300))
    return Palette(pcol, rad, proto.astype(np.int64), s)
