"""Reference implementations of the selection engine's parts, for the tests.

Each is the plain statement of something the engine computes another way:
the point sub-sampling on the regular grid with its held shares (what
:func:`envydepth_usd.selection.nodes.cell_nodes` and the interactive
session keep stroke by stroke), the joint bilateral upsampling whose
weights the session keeps (:mod:`envydepth_usd.selection.upsampling`), and
the numpy statement of the pair weights the compiled loops evaluate
(:mod:`envydepth_usd.selection.kernels`).
"""

from __future__ import annotations

import numpy as np

from envydepth_usd.selection.nodes import representatives
from envydepth_usd.selection.upsampling import RESEMBLE, straddles, tap_offsets


def log_expected_range_weight(d2, var_sum, sigma_r, channels):
    """Log of ``E[exp(-||x - y||^2 / sigma_r)]`` for ``x ~ N(a, v_a I)``,
    ``y ~ N(b, v_b I)`` in ``channels`` dimensions, ``d2 = ||a - b||^2``,
    ``var_sum = v_a + v_b``: ``(C/2) log(sigma_r / D) - d2 / D`` with
    ``D = sigma_r + 2 var_sum`` (a Gaussian convolved with a Gaussian)."""
    den = sigma_r + 2.0 * np.asarray(var_sum)
    return 0.5 * channels * np.log(sigma_r / den) - np.asarray(d2) / den


def log_grey_two_point_weight(d2, along, sd_a, sd_b, var_across_sum, sigma_r, channels):
    """Log of ``E[exp(-||x - y||^2 / sigma_r)]`` between a pixel ``x`` of one
    node and a pixel ``y`` of another, each node's texture split along the
    grey axis ``u = (1, ..., 1) / sqrt(C)`` and across it.

    Along ``u`` a node's pixels are two equal halves at its mean plus and
    minus ``sd`` (the standard deviation of their grey coordinate); across
    it they spread normally, ``var_across_sum`` the two nodes' variances per
    channel together. ``d2 = ||a - b||^2``, ``along = (a - b) . u``.

    Why: a grey edge's anti-aliased pixels vary along ``u`` only, and in
    the paper's filter they are a bridge (two small steps weigh far more
    than one large one). A variance averaged over the channels understates
    that spread about threefold, and the edge lets through several times
    too little selection (``benchmarks/edge_leak.py``); a Gaussian along
    ``u`` has tails no cell's pixels have, and lets through several times
    too much. Two points keep the mean and the variance and stay within
    the cell's own range of colours.
    """
    f32 = np.float32
    shape = np.broadcast(d2, along, sd_a, sd_b, var_across_sum).shape
    # (read-only views: the inputs are a million pairs and more, and are not written)
    d2, along, sd_a, sd_b, var_across_sum = (
        np.atleast_1d(np.broadcast_to(np.asarray(x, f32), shape))
        for x in (d2, along, sd_a, sd_b, var_across_sum))
    dc = f32(sigma_r) + f32(2.0) * var_across_sum
    out = np.log(f32(sigma_r) / dc)
    out *= f32(0.5 * (channels - 1))
    across = d2 - along * along
    np.maximum(across, f32(0.0), out=across)
    across /= dc
    out -= across
    del across, dc
    a = np.abs(along)
    # the four grey differences: |along| +- (sd_a + sd_b), |along| +- |sd_a - sd_b|
    terms = []
    for x in (sd_a + sd_b, np.abs(sd_a - sd_b)):
        for sign in (1.0, -1.0):
            t = a + f32(sign) * x
            t *= t
            terms.append(t)
    low = np.minimum(np.minimum(terms[0], terms[1]), np.minimum(terms[2], terms[3]))
    acc = np.zeros_like(low)
    inv = f32(-1.0 / sigma_r)
    for t in terms:
        t -= low
        t *= inv
        acc += np.exp(t, out=t)
    acc *= f32(0.25)
    out += np.log(acc, out=acc)
    low *= inv
    out += low
    return out.reshape(shape)


def subsample_rows_cols(h, w, hc, wc):
    """Fine pixel nearest to each coarse pixel centre."""
    r = np.minimum(((np.arange(hc) + 0.5) * h / hc).astype(np.int64), h - 1)
    c = np.minimum(((np.arange(wc) + 0.5) * w / wc).astype(np.int64), w - 1)
    return r, c


def cell_pixel_counts(h, w, hc, wc):
    """Number of fine pixels in each work-grid cell, (hc * wc,) float64."""
    rows_per = np.bincount(np.arange(h) * hc // h, minlength=hc)
    cols_per = np.bincount(np.arange(w) * wc // w, minlength=wc)
    return np.outer(rows_per, cols_per).ravel().astype(np.float64)


def coarse_samples(S0, hc, wc):
    """Point sub-sampling of the probe onto the work grid, with its seeds.

    Each coarse cell is represented by one fine pixel: the seeded pixel
    nearest the cell's centre if the cell holds any seed (of any layer),
    else the pixel at its centre, so a held cell's colour is a colour that
    was painted on.

    A cell stands for all its fine pixels, so for each layer it is held in
    proportion to the share of them that layer's strokes cover: after every
    pass its value is ``(1 - f) * filtered + f * seed`` (:func:`envydepth_usd.selection.passes.iterate`),
    the mean over its pixels of what the paper's filter does to them (the
    seeded ones pinned, the others filtered). Why not hold the whole cell
    at its representative's seed: a stroke one cell wide then pins two or
    three rows of cells and its selection reaches too far; and a layer
    whose stroke shares a cell with another layer's stroke lost its seed
    there whenever the other layer's pixel was the representative (a small
    stroke inside another layer's could vanish from the work grid).

    Returns
    -------
    rep : (hc * wc,) int
        Flat fine index of each cell's representative pixel.
    free, pinned : (hc * wc, K) float64
        The cell's unseeded share of pixels, and the sum of its seeds over
        its pixel count, per layer.
    """
    k, h, w = S0.shape
    rep, seeded, cell = representatives(S0, hc, wc)
    free = np.ones((hc * wc, k))
    pinned = np.zeros((hc * wc, k))
    if seeded.size:
        flat = S0.reshape(k, -1)
        count = cell_pixel_counts(h, w, hc, wc)
        for j in range(k):
            v = flat[j, seeded].astype(np.float64)
            on = v != 0
            free[:, j] -= np.bincount(cell[on], minlength=hc * wc) / count
            pinned[:, j] = np.bincount(cell, weights=v, minlength=hc * wc) / count
    return rep, free, pinned


def jbu(S_c, guide_c, guide, hc, wc, sigma_r, taps=2, wide_taps=4, resemble=RESEMBLE,
        epsilon=None, binary=False, second=None):
    """Joint bilateral upsampling of coarse soft selections (Nc, K) to the
    fine grid of ``guide`` (the session's preview; the engine takes its last
    pass at full resolution instead, :mod:`envydepth_usd.selection.final_pass`).

    Each fine pixel blends the ``taps x taps`` coarse samples around it
    (columns wrap across the seam, rows clamp at the poles) with weights
    ``exp(-r^2 / 2) * exp(-||g_fine - g_coarse||^2 / sigma_r)``, ``r`` the
    distance in coarse pixels: the range term keeps a fine pixel with the
    coarse samples of its own side of an edge.

    A fine pixel that none of those samples resembles (best range weight
    below ``resemble``, i.e. more than two range deviations away) lies on a
    feature smaller than a cell whose samples fell on its other side: the
    edge pixels of a small lamp, a thin window frame. Those pixels look
    again in a ``wide_taps x wide_taps`` window, where the feature's own
    samples are; only if none resembles them there either do the spatial
    weights alone decide. With ``epsilon`` given, the second look is taken
    only where it can change the binary selection ``S > epsilon``: where
    the wide window's samples lie on both sides of it for some layer (any
    blend of values on one side stays on that side). At 4096x2048 on real
    texture that skips most of the pass.

    ``binary=True`` (with ``epsilon``) returns the selections ``S > epsilon``
    as bool instead, by the same argument applied to the whole upsampling:
    a pixel whose wide window lies on one side of ``epsilon`` for every
    layer is on that side whatever the blend, so only the pixels near a
    selection's boundary are upsampled at all.

    ``second``: ``(index, S2, g2)``, the second nodes of :func:`~envydepth_usd.selection.nodes.cell_nodes`
    (each cell's node index, their selections and samples). A fine pixel
    then blends both nodes of each of its cells, each by its own range
    weight, so a pixel takes the selection of the node it resembles.
    """
    h, w = guide.shape[:2]
    k = S_c.shape[1]
    Sc = S_c[:hc * wc].reshape(hc, wc, k).astype(np.float32)
    gc = guide_c[:hc * wc].reshape(hc, wc, -1).astype(np.float32)
    S2 = g2 = m2 = None
    if second is not None:
        index, s2, gg2 = second
        has = index >= 0
        S2 = Sc.copy().reshape(-1, k)
        S2[has] = s2[index[has] - hc * wc]
        S2 = S2.reshape(hc, wc, k)
        g2 = gc.copy().reshape(-1, gc.shape[2])
        g2[has] = gg2[index[has] - hc * wc]
        g2 = g2.reshape(gc.shape)
        m2 = has.reshape(hc, wc).astype(np.float32)
    if binary and epsilon is None:
        raise ValueError("binary upsampling needs the threshold epsilon")
    out = np.empty((k, h, w), dtype=bool if binary else np.float32)
    x = (np.arange(w) + 0.5) * wc / w - 0.5
    x0 = np.floor(x).astype(np.int64)
    inv_r = np.float32(1.0 / sigma_r)

    offsets = tap_offsets
    offs = offsets(taps)
    straddle = side = None
    if epsilon is not None:
        above = Sc > epsilon
        below = ~above
        if S2 is not None:
            above, below = above | (S2 > epsilon), below | ~(S2 > epsilon)
        straddle, side = straddles(above, below, offsets(wide_taps))
    max_d2 = np.float32(-np.log(resemble) * sigma_r)      # best weight < resemble
    # Spatial weights factor into a row part and a column part.
    wx = [np.exp(-0.5 * (x - (x0 + d)) ** 2).astype(np.float32) for d in offs]
    cx = [(x0 + d) % wc for d in offs]
    gcx = [gc[:, c] for c in cx]                            # (hc, w, C) per column tap
    scx = [Sc[:, c] for c in cx]                            # (hc, w, K)
    if S2 is not None:
        g2x = [g2[:, c] for c in cx]
        s2x = [S2[:, c] for c in cx]
        m2x = [m2[:, c] for c in cx]
        row_has2 = m2.any(axis=1)
    xw = x0 % wc
    y_all = (np.arange(h) + 0.5) * hc / h - 0.5
    y0_all = np.floor(y_all).astype(np.int64)
    # Fine rows in bands of equal anchor row: within a band every tap's
    # coarse row is one row, broadcast over the band instead of gathered.
    edges = np.r_[0, np.flatnonzero(np.diff(y0_all)) + 1, h]
    every = slice(None)
    for r0, r1 in zip(edges[:-1], edges[1:]):
        y = y_all[r0:r1]
        y0 = int(y0_all[r0])
        cols = every
        if binary:
            out[:, r0:r1] = side[y0 + 1][xw].T[:, None, :]
            cols = np.flatnonzero(straddle[y0 + 1][xw])
            if cols.size == 0:
                continue
        fg = guide[r0:r1, cols].astype(np.float32, copy=False)
        n = fg.shape[1]
        num = np.zeros((r1 - r0, n, k), np.float32)
        den = np.zeros((r1 - r0, n), np.float32)
        dmin = np.full((r1 - r0, n), np.inf, np.float32)
        for dy in offs:
            cy = min(max(y0 + dy, 0), hc - 1)
            wy = np.exp(-0.5 * (y - (y0 + dy)) ** 2).astype(np.float32)[:, None]
            for i, (wxi, g_c, s_c) in enumerate(zip(wx, gcx, scx)):
                slots = [(g_c, s_c, None)]
                if S2 is not None and row_has2[cy]:
                    slots.append((g2x[i], s2x[i], m2x[i]))
                for g_s, s_s, m_s in slots:
                    # the second slot only where the tap's cell has a second node
                    sub = every if m_s is None else np.flatnonzero(m_s[cy, cols])
                    if m_s is not None and sub.size == 0:
                        continue
                    c_s = cols if m_s is None else (sub if cols is every else cols[sub])
                    diff = fg[:, sub] - g_s[cy, c_s]
                    d2 = np.einsum("rwc,rwc->rw", diff, diff)
                    dmin[:, sub] = np.minimum(dmin[:, sub], d2)
                    d2 *= -inv_r
                    # e^-80 floor: below it float32 goes subnormal, and
                    # arithmetic on subnormals is many times slower
                    np.maximum(d2, np.float32(-80.0), out=d2)
                    wgt = np.exp(d2, out=d2)
                    wgt *= wy
                    wgt *= wxi[c_s]
                    num[:, sub] += wgt[..., None] * s_s[cy, c_s]
                    den[:, sub] += wgt
        res = num / np.maximum(den, 1e-30)[..., None]
        lost = dmin > max_d2
        if straddle is not None:
            # (where every range weight underflowed, the blend above is no
            # blend at all: those pixels take the second look regardless)
            lost &= straddle[y0 + 1][xw[cols]][None, :] | (den < 1e-30)
        lost = np.nonzero(lost)
        if lost[0].size:
            xs, x0s = x[cols], x0[cols]
            res[lost] = jbu_wide(Sc, gc, fg[lost], y[lost[0]], np.full(lost[0].size, y0),
                                  xs[lost[1]], x0s[lost[1]], hc, wc, inv_r, offsets(wide_taps),
                                  resemble)
        if binary:
            out[:, r0:r1, cols] = np.moveaxis(res > epsilon, 2, 0)
        else:
            out[:, r0:r1] = np.moveaxis(res, 2, 0)
    return out


def jbu_wide(Sc, gc, fg, y, y0, x, x0, hc, wc, inv_r, offs, resemble):
    """Joint bilateral upsampling of a few fine pixels (guide ``fg``, coarse
    coordinates ``y``, ``x``) over a wide window; the pixels no sample in it
    resembles get the spatial weights alone."""
    n, k = fg.shape[0], Sc.shape[2]
    num = np.zeros((n, k), np.float32)
    den = np.zeros(n, np.float32)
    num_s = np.zeros((n, k), np.float32)
    den_s = np.zeros(n, np.float32)
    best = np.zeros(n, np.float32)
    for dy in offs:
        cy = np.clip(y0 + dy, 0, hc - 1)
        wy = np.exp(-0.5 * (y - (y0 + dy)) ** 2)
        for dx in offs:
            cxi = (x0 + dx) % wc
            ws = (wy * np.exp(-0.5 * (x - (x0 + dx)) ** 2)).astype(np.float32)
            diff = fg - gc[cy, cxi]
            wr = np.exp(-np.einsum("nc,nc->n", diff, diff) * inv_r)
            np.maximum(best, wr, out=best)
            s = Sc[cy, cxi]
            num += (ws * wr)[:, None] * s
            den += ws * wr
            num_s += ws[:, None] * s
            den_s += ws
    res = num / np.maximum(den, 1e-30)[:, None]
    alone = best < resemble
    res[alone] = num_s[alone] / den_s[alone][:, None]
    return res
