"""The top-down split of the light-budget reduction, compiled (numba).

:func:`~envydepth_usd.lights.reduce_vpls` splits a layer's VPL set into
clusters, the costliest cluster first (the rule: that module's docstring).
Written with numpy, each split cost a dozen small array calls: the 8,000
splits of the default budget took 1.1 s of a 1024x512 room's 1.6 s
reduction (benchmarks/README.md). :func:`split_clusters` runs the same loop
compiled: the clusters are segments of one permutation of the VPLs, each in
increasing VPL order (as numpy's boolean indexing kept them), the queue a
binary heap on ``(-cost, cluster)``, the order Python's ``heapq`` popped
its tuples in.

Same clusters, to the bit
-------------------------
The compiled statistics sum in a fixed order where numpy summed through
BLAS, so a cost or a split threshold may differ from numpy's in its last
bits, and the probes' mirror-symmetric clusters tie to within that. Each
compiled statistic therefore carries a bound on that difference (the
rounding error of an n-term sum, either way, times four); where a decision
falls within it -- which cluster pops first, which feature is the most
spread, which side of the threshold a VPL is on, whether a cluster can
split at all -- the loop hands the clusters concerned back and
:func:`exact_stats` computes their statistics with numpy's very calls. So
the clusters, their numbering and the lights are numpy's
(``tests/reference_lights.py`` is that first version, compared on the
bundled samples and on large synthetic sets).

The passes over every VPL around the split -- the features, and the
per-cluster sums of the lights (a dozen ``np.bincount`` passes) -- are
compiled too, as the same operations in the same order: numpy's bits. The
sums numpy does through BLAS or einsum (the weights, the normals' dot
products) stay numpy's. Compiled once per install (``cache=True``;
:mod:`envydepth_usd.selection.warmup`), without the GIL (``nogil``): layers
reduce side by side (:func:`~envydepth_usd.lights.reduce_layers`) or beside
other work on another thread; only :func:`exact_stats` (numpy, a few
hundred calls a stage) holds it.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["split_clusters", "exact_stats", "stats_with_bounds", "features", "cluster_sums",
           "centre_terms"]

_EPS = float(np.finfo(np.float64).eps)


def _numpy_stats(f, w, d):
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


def exact_stats(f, w, d, members, sample):
    """A cluster's (cost, axis, threshold) with numpy, from an even stride
    of at most about ``sample`` of its ``members`` (the cost scaled back by
    the stride); cost <= 0 when it cannot split."""
    step = max(1, len(members) // sample)
    sub = members[::step]
    cost, axis, thr = _numpy_stats(f[sub], w[sub], d[sub])
    return cost * step, axis, thr


@numba.njit(cache=True, nogil=True)
def stats_with_bounds(f, w, d, order, start, length, sample, mean, var, err, a1):
    """Compiled :func:`exact_stats` with error bounds.

    Returns ``(cost, axis, threshold, cost_error, threshold_error, sure)``;
    ``sure`` is False where the axis, or whether the cluster can split,
    is within rounding of going the other way. ``mean``, ``var``, ``err``,
    ``a1`` are scratch of one entry per feature.
    """
    step = max(1, length // sample)
    n = (length + step - 1) // step
    if n < 2:
        return -1.0, 0, 0.0, 0.0, 0.0, True
    nf = f.shape[1]
    wt = 0.0
    for q in range(n):
        wt += w[order[start + q * step]]
    uniform = not (wt > 0.0)       # every weight 0 (a sum of w >= 0 is 0 only then)
    if uniform:
        wt = float(n)
    for c in range(nf):
        mean[c] = 0.0
        var[c] = 0.0
        a1[c] = 0.0
    dsum = 0.0
    for q in range(n):
        i = order[start + q * step]
        wi = 1.0 if uniform else w[i]
        for c in range(nf):
            x = f[i, c]
            mean[c] += wi * x
            a1[c] += wi * abs(x)
            var[c] += wi * (x * x)
        dsum += wi * d[i]
    # either order's n-term sum is within n eps of the sum of |terms|
    gamma = 4.0 * (n + 16) * _EPS
    dm = max(dsum / wt, 1e-3)
    dm2 = dm * dm
    vsum = 0.0
    esum = 0.0
    for c in range(nf):
        m = mean[c] / wt
        e2 = var[c] / wt
        v = max(e2 - m * m, 0.0)
        e = gamma * (3.0 * e2 + 3.0 * abs(m) * (a1[c] / wt + abs(m)) + 5.0 * v)
        if c < 3:
            v = v / dm2
            e = e / dm2
        mean[c] = m
        var[c] = v
        err[c] = e
        a1[c] = a1[c] / wt
        vsum += v
        esum += e
    axis = 0
    for c in range(1, nf):
        if var[c] > var[axis]:
            axis = c
    sure = var[axis] > err[axis]
    for c in range(nf):
        if c != axis and var[c] >= var[axis] - err[axis] - err[c]:
            sure = False
    lo = np.inf
    hi = -np.inf
    big = 1.0
    for q in range(n):
        x = f[order[start + q * step], axis]
        lo = min(lo, x)
        hi = max(hi, x)
        big = max(big, abs(x))
    if hi - lo <= 1e-12 * big:      # exact given the axis: the same numbers
        return -1.0, 0, 0.0, 0.0, 0.0, sure
    if nf >= 8:                     # numpy's pairwise sum of nine
        total = (((var[0] + var[1]) + (var[2] + var[3]))
                 + ((var[4] + var[5]) + (var[6] + var[7])))
        for c in range(8, nf):
            total += var[c]
    else:
        total = vsum
    cost = wt * total * step
    cost_err = step * wt * (esum + gamma * vsum)
    thr_err = 2.0 * gamma * (a1[axis] + abs(mean[axis]))
    return cost, axis, mean[axis], cost_err, thr_err, sure


@numba.njit(cache=True, nogil=True)
def _heap_push(hc, hj, ha, ht, he, hte, hx, size, cost, j, axis, thr, cerr, terr, exact):
    """Push onto the max-heap on ``(cost, -j)``; returns the new size."""
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if not (cost > hc[parent] or (cost == hc[parent] and j < hj[parent])):
            break
        hc[pos], hj[pos], ha[pos], ht[pos] = hc[parent], hj[parent], ha[parent], ht[parent]
        he[pos], hte[pos], hx[pos] = he[parent], hte[parent], hx[parent]
        pos = parent
    hc[pos], hj[pos], ha[pos], ht[pos] = cost, j, axis, thr
    he[pos], hte[pos], hx[pos] = cerr, terr, exact
    return size + 1


@numba.njit(cache=True, nogil=True)
def _heap_pop(hc, hj, ha, ht, he, hte, hx, size):
    """Remove the first entry; returns the new size."""
    size -= 1
    cost, j, axis, thr = hc[size], hj[size], ha[size], ht[size]
    cerr, terr, exact = he[size], hte[size], hx[size]
    pos = 0
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        if child + 1 < size and (hc[child + 1] > hc[child] or (
                hc[child + 1] == hc[child] and hj[child + 1] < hj[child])):
            child += 1
        if not (hc[child] > cost or (hc[child] == cost and hj[child] < j)):
            break
        hc[pos], hj[pos], ha[pos], ht[pos] = hc[child], hj[child], ha[child], ht[child]
        he[pos], hte[pos], hx[pos] = he[child], hte[child], hx[child]
        pos = child
    if size > 0:
        hc[pos], hj[pos], ha[pos], ht[pos] = cost, j, axis, thr
        he[pos], hte[pos], hx[pos] = cerr, terr, exact
    return size


@numba.njit(cache=True, nogil=True)
def _hand_back(hc, hj, ha, ht, he, hte, hx, size, drop, pending):
    """Take the entries flagged in ``drop`` out of the heap (their cluster
    numbers into ``pending``); returns (new size, how many)."""
    npend = 0
    keep = 0
    for q in range(size):
        if drop[q]:
            pending[npend] = hj[q]
            npend += 1
        else:
            hc[keep], hj[keep], ha[keep], ht[keep] = hc[q], hj[q], ha[q], ht[q]
            he[keep], hte[keep], hx[keep] = he[q], hte[q], hx[q]
            keep += 1
    # rebuild the heap from the survivors (rare: a near tie)
    cc, jj, aa, tt = hc[:keep].copy(), hj[:keep].copy(), ha[:keep].copy(), ht[:keep].copy()
    ee, te, xx = he[:keep].copy(), hte[:keep].copy(), hx[:keep].copy()
    size = 0
    for q in range(keep):
        size = _heap_push(hc, hj, ha, ht, he, hte, hx, size, cc[q], jj[q], aa[q], tt[q],
                          ee[q], te[q], xx[q])
    return size, npend


@numba.njit(cache=True, nogil=True)
def _run(f, w, d, budget, sample, order, scratch, start, length,
         hc, hj, ha, ht, he, hte, hx, state, rel, pending, drop):
    """Split until the budget is spent, the heap is empty (returns 0) or a
    decision needs numpy's statistics (returns how many clusters, in
    ``pending``, out of the heap). ``state`` = [clusters, heap size];
    ``rel[0]``: the largest relative cost error in the heap so far."""
    nf = f.shape[1]
    mean = np.empty(nf)
    var = np.empty(nf)
    err = np.empty(nf)
    a1 = np.empty(nf)
    k, size = state[0], state[1]
    while k < budget and size > 0:
        # Could another entry's cost, within rounding, come before the top's?
        c1 = hc[0] - he[0]
        second = -np.inf
        if size > 1:
            second = hc[1] if size == 2 else max(hc[1], hc[2])
        if second * (1.0 + rel[0]) >= c1:
            near = False
            for q in range(size):
                drop[q] = False
            for q in range(1, size):
                if hc[q] * (1.0 + rel[0]) >= c1 and not (hx[q] and hx[0]):
                    near = True
                    drop[q] = not hx[q]
            if near:
                drop[0] = not hx[0]
                size, npend = _hand_back(hc, hj, ha, ht, he, hte, hx, size, drop, pending)
                state[0], state[1] = k, size
                return npend
        j, axis, thr, terr, exact = hj[0], ha[0], ht[0], hte[0], hx[0]
        s, m = start[j], length[j]
        size = _heap_pop(hc, hj, ha, ht, he, hte, hx, size)
        # stable partition: members at or below the threshold first
        nl = 0
        nr = 0
        near = False
        for q in range(s, s + m):
            # branch-free: a VPL's side is a coin toss to the branch predictor
            i = order[q]
            x = f[i, axis]
            near |= abs(x - thr) <= terr
            left = x <= thr
            order[s + nl] = i
            scratch[nr] = i
            nl += left
            nr += not left
        near = near and not exact
        for q in range(nr):
            order[s + nl + q] = scratch[q]
        if near:
            # a VPL within rounding of the threshold: back to increasing
            # order (merge the two runs) and to numpy for this cluster
            for q in range(nl):
                scratch[q] = order[s + q]
            a, b, o = 0, s + nl, s
            while a < nl:
                if b < s + m and order[b] < scratch[a]:
                    order[o] = order[b]
                    b += 1
                else:
                    order[o] = scratch[a]
                    a += 1
                o += 1
            pending[0] = j
            state[0], state[1] = k, size
            return 1
        if nl == 0 or nr == 0:
            continue
        length[j] = nl
        start[k] = s + nl
        length[k] = nr
        k += 1
        npend = 0
        for c in (j, k - 1):
            cost, axis, thr, cerr, terr, sure = stats_with_bounds(f, w, d, order, start[c], length[c],
                                                       sample, mean, var, err, a1)
            if not sure:
                pending[npend] = c
                npend += 1
            elif cost > 0:
                rel[0] = max(rel[0], cerr / cost)
                size = _heap_push(hc, hj, ha, ht, he, hte, hx, size, cost, c, axis, thr,
                                  cerr, terr, False)
        if npend:
            state[0], state[1] = k, size
            return npend
    state[0], state[1] = k, size
    return 0


@numba.njit(cache=True, nogil=True)
def _labels(order, start, length, k):
    labels = np.empty(order.shape[0], dtype=np.int64)
    for c in range(k):
        for q in range(start[c], start[c] + length[c]):
            labels[order[q]] = c
    return labels


def split_clusters(f, w, d, budget: int, sample: int):
    """Top-down split of ``N`` VPLs into at most ``budget`` clusters.

    Parameters
    ----------
    f : (N, F) float64 ndarray, C-contiguous
        The VPLs' scaled features (positions first: their spread is divided
        by the cluster's squared mean distance).
    w : (N,) float64 ndarray
        Their weights (>= 0: luminance irradiance toward the probe centre).
    d : (N,) float64 ndarray
        Their distances to the probe centre.
    budget : int
        Most clusters (>= 1).
    sample : int
        Most members a cluster's statistics are computed from (an even
        stride of them).

    Returns
    -------
    labels : (N,) int64 ndarray
        Cluster of each VPL, numbered in the order the clusters were made.
    k : int
        Number of clusters.
    """
    f = np.ascontiguousarray(f, dtype=np.float64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    d = np.ascontiguousarray(d, dtype=np.float64)
    n = f.shape[0]
    # no more clusters than VPLs: the arrays below are the budget's size
    budget = max(1, min(int(budget), n))
    order = np.arange(n, dtype=np.int64)
    scratch = np.empty(n, dtype=np.int64)
    start = np.zeros(budget, dtype=np.int64)
    length = np.zeros(budget, dtype=np.int64)
    length[0] = n
    cap = budget + 1
    heap = (np.empty(cap), np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap),
            np.empty(cap), np.empty(cap), np.zeros(cap, np.bool_))
    state = np.array([1, 0], dtype=np.int64)
    rel = np.zeros(1)
    pending = np.zeros(cap, dtype=np.int64)
    drop = np.zeros(cap, dtype=np.bool_)
    pending[0] = 0                  # the whole set: numpy's statistics
    npend = 1
    while npend:
        for c in pending[:npend].tolist():
            cost, axis, thr = exact_stats(f, w, d, order[start[c]:start[c] + length[c]], sample)
            if cost > 0:
                state[1] = _heap_push(*heap, state[1], cost, c, axis, thr, 0.0, 0.0, True)
        npend = _run(f, w, d, budget, sample, order, scratch, start, length, *heap, state, rel,
                     pending, drop)
    k = int(state[0])
    return _labels(order, start, length, k), k


# --------------------------------------------------------------------------
# the passes over every VPL before and after the split, numpy's sums to the bit

@numba.njit(cache=True, nogil=True, error_model="numpy")
def features(positions, normals, intensity, w_normal, w_colour):
    """``[position, normal sqrt(W_NORMAL), chromaticity sqrt(W_COLOUR)]``
    per VPL, as :mod:`..lights` wrote it with numpy (the same operations in
    the same order: the same bits). ``w_normal``, ``w_colour``: the square
    roots."""
    n = positions.shape[0]
    f = np.empty((n, 9))
    for i in range(n):
        s = (intensity[i, 0] + intensity[i, 1]) + intensity[i, 2]
        if not (s >= 1e-30):            # np.maximum: NaN stays NaN
            s = s if s != s else 1e-30
        for c in range(3):
            f[i, c] = positions[i, c]
            f[i, 3 + c] = normals[i, c] * w_normal
            f[i, 6 + c] = (intensity[i, c] / s) * w_colour
    return f


@numba.njit(cache=True, nogil=True)
def cluster_sums(labels, k, p, nrm, intensity, e_rgb, lum, cos_i, area):
    """The per-cluster sums of :func:`~envydepth_usd.lights.reduce_vpls`'s
    lights in two passes over the VPLs, each a sequential sum in VPL order
    (as ``np.bincount`` sums: the same bits).

    Returns
    -------
    counts : (k,) int64
    norm : (k,) float64
        The luminance sum, or the count where it is not positive (``flat``).
    centre_sum, axis_sum : (k, 3)
        Positions and normals times the weight (luminance; 1 where flat).
    e_c, power : (k, 3)
        Irradiance at the centre and intensity, summed.
    cos_sum : (k,)
        ``weight * cos_i`` summed.
    area_sum : (k,)
    """
    n = labels.shape[0]
    wsum = np.zeros(k)
    counts = np.zeros(k, dtype=np.int64)
    e_c = np.zeros((k, 3))
    power = np.zeros((k, 3))
    area_sum = np.zeros(k)
    for i in range(n):
        lab = labels[i]
        wsum[lab] += lum[i]
        counts[lab] += 1
        for c in range(3):
            e_c[lab, c] += e_rgb[i, c]
            power[lab, c] += intensity[i, c]
        area_sum[lab] += area[i]
    flat = wsum <= 0
    centre_sum = np.zeros((k, 3))
    axis_sum = np.zeros((k, 3))
    cos_sum = np.zeros(k)
    for i in range(n):
        lab = labels[i]
        wt = 1.0 if flat[lab] else lum[i]
        for c in range(3):
            centre_sum[lab, c] += p[i, c] * wt
            axis_sum[lab, c] += nrm[i, c] * wt
        cos_sum[lab] += wt * cos_i[i]
    norm = np.empty(k)
    for c in range(k):
        norm[c] = float(counts[c]) if flat[c] else wsum[c]
    return counts, norm, centre_sum, axis_sum, e_c, power, cos_sum, area_sum


@numba.njit(cache=True, nogil=True, error_model="numpy")
def centre_terms(p, nrm, intensity, dot, solid_angle):
    """Per VPL, numpy's elementwise terms of the reduction, to the bit.

    ``dot`` is ``einsum("ij,ij->i", nrm, p)`` (numpy's: its sums are not
    sequential). Returns ``d = |p|``; ``e_rgb = I max(cos, 0) / d^2`` with
    ``cos = -dot / d`` (NaN and +inf as 0, as ``np.nan_to_num``); the
    surface area ``dOmega d^2 / max(cos, 1e-3)`` (a NaN cos as 1); and
    ``cos_i = max(-dot / max(d, 1e-12), 0)``. ``solid_angle`` may be empty
    (no area then).
    """
    n = p.shape[0]
    d = np.empty(n)
    e = np.empty((n, 3))
    with_area = solid_angle.shape[0] == n
    area = np.empty(n if with_area else 0)
    cos_i = np.empty(n)
    big = np.finfo(np.float64).max
    for i in range(n):
        di = np.sqrt((p[i, 0] * p[i, 0] + p[i, 1] * p[i, 1]) + p[i, 2] * p[i, 2])
        d[i] = di
        cos = -dot[i] / di
        # np.maximum(cos, 0.0): NaN stays NaN, and -0.0 becomes 0.0
        q = cos if (cos > 0.0 or cos != cos) else 0.0
        q = q / (di * di)
        for c in range(3):
            x = intensity[i, c] * q
            if x != x or x == np.inf:
                x = 0.0
            elif x == -np.inf:
                x = -big
            e[i, c] = x
        if with_area:
            cc = cos
            if cc != cc:
                cc = 1.0
            elif cc == np.inf:
                cc = big
            elif cc == -np.inf:
                cc = -big
            if not (cc >= 1e-3):
                cc = 1e-3
            area[i] = solid_angle[i] * di * di / cc
        dd = di if di >= 1e-12 else (di if di != di else 1e-12)
        ci = -dot[i] / dd
        cos_i[i] = ci if (ci > 0.0 or ci != ci) else 0.0
    return d, e, area, cos_i
