"""The work grid's filter matrix: eq. 7-8 between nodes, as one sparse
row-normalised operator shared by every layer.

:func:`work_operator` links every node of a cell to every node of each cell
within the truncated kernel's reach (:func:`.workgrid.cell_neighbourhood`),
weighs each pair by the spatial kernel (its ``sigma_s`` calibrated to the
continuous kernel's second moment, :func:`calibrated_sigma_s`) times the
*expected* range weight between the two nodes' pixels, and drops the pairs
that carry nothing. An :class:`OperatorBuild` keeps the weights before
pruning, so that the interactive session's matrix is updated where a stroke
moved a few cells' samples (:func:`update_work_operator`). The per-pair
arithmetic is compiled (:mod:`.kernels`), its rows split over the pass
pool's threads (:func:`.passes.run_parts`).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import scipy.sparse as sp

from . import kernels
from .passes import run_parts, workers
from .workgrid import cell_neighbourhood, grid_neighbourhood, regular_neighbourhood

__all__ = ["work_operator", "work_operator_build", "update_work_operator", "OperatorBuild",
           "calibrated_sigma_s", "nodes_by_rank", "TRUNCATION", "PRUNE", "PAIR_CHUNK"]

#: The kernel is truncated at this many spatial standard deviations.
TRUNCATION = 3.0
#: Filter weights (row-normalised) below this are dropped (work_operator).
PRUNE = 1e-9


@functools.lru_cache(maxsize=32)
def calibrated_sigma_s(hc, wc, radius, sigma_s):
    """The sigma_s that gives the truncated kernel on the work grid the
    second moment of the full continuous one (E[Delta^2] = sigma_s).

    Truncation and a coarse grid both shrink the kernel's variance, and 200
    passes compound it: the selection's reach falls short where no edge stops
    it. Matching the second moment (on the equator row, where the grid is
    closest to uniform) restores the reach of the paper's filter.
    """
    indptr, _, dist = regular_neighbourhood(hc, wc, radius)
    a = (hc // 2) * wc
    return _calibrate(np.asarray(dist[indptr[a]:indptr[a + 1]]) ** 2, sigma_s)


def _grid_sigma_s(grid, radius, sigma_s):
    """:func:`calibrated_sigma_s` for any :class:`~.workgrid.WorkGrid` (its
    equator row is the regular grid's)."""
    if grid.regular:
        return calibrated_sigma_s(grid.hc, grid.wc, radius, sigma_s)
    indptr, _, dist = grid_neighbourhood(grid, radius)
    a = int(grid.offsets[grid.hc // 2])
    return _calibrate(np.asarray(dist[indptr[a]:indptr[a + 1]]) ** 2, sigma_s)


def _calibrate(d2, sigma_s):
    s = sigma_s
    for _ in range(50):
        w = np.exp(-d2 / s)
        m2 = float((w * d2).sum() / w.sum())
        if abs(m2 - sigma_s) < 1e-6 * sigma_s:
            break
        s *= sigma_s / max(m2, 1e-30)
    return s


def work_operator(gc, hc, wc, sigma_r, sigma_s, variance=None, mass=None, extra=None,
                  prune=PRUNE, with_measure=False, grid=None):
    """Row-normalised sparse filter matrix of eq. 7-8 on the work grid.

    Parameters
    ----------
    gc : (hc * wc, C) ndarray
        Range encoding of each work-grid pixel.
    variance : (hc * wc,) or (hc * wc, 2) ndarray, optional
        Texture variance of each cell (see :func:`.nodes.cell_modes`); two columns:
        along the grey axis and across it (:func:`.nodes.cell_nodes` with
        ``grey_axis``; the weight is then the two-point one of
        :class:`.nodes.NodeModel`). With
        it, the range weight between two cells is the *expected* weight
        between a pixel of one and a pixel of the other, each spread
        normally about its sample: ``(sigma_r / D)^(C/2) exp(-||g_a -
        g_b||^2 / D)`` with ``D = sigma_r + 2 (v_a + v_b)``.
    mass : (hc * wc,) ndarray, optional
        Number of fine pixels each cell stands for: the paper's filter sums
        over pixels, so a cell weighs as much as its pixels together (on a
        grid sub-sampled by a non-integer factor, cells of 2 and 3 rows
        alternate).
    extra : (R, hc * wc) int ndarray, optional
        Node index of each cell's further nodes, -1 where it has none (see
        :func:`.nodes.cell_nodes`); ``gc``, ``variance`` and ``mass`` then have one
        row per node, cells first. Every node of a cell is linked to every
        node of each neighbouring cell (and to the other nodes of its own).

    prune : float
        Pairs whose two row-normalised weights have a geometric mean below
        this are dropped (both directions, so the pattern stays symmetric).
    with_measure : bool
        Also return the measure under which the operator is self-adjoint.
    grid : WorkGrid, optional
        The cells (default: the regular ``hc x wc`` grid; a reduced one has
        fewer cells toward the poles, :mod:`.workgrid`).

    Returns
    -------
    P : scipy.sparse.csr_matrix, shape (N, N)
        N = hc * wc, plus the further nodes. ``P = D^-1 W M``: ``W`` the
        symmetric pair weights, ``M`` the masses, ``D`` the row sums of
        ``W M``.
    measure : (N,) ndarray
        Only with ``with_measure``: ``D M``, so that ``measure * P`` is
        symmetric (see :func:`.passes.run_passes`).
    """
    return work_operator_build(gc, hc, wc, sigma_r, sigma_s, variance, mass, extra,
                               prune, grid).operator(with_measure)


@dataclasses.dataclass
class OperatorBuild:
    """What :func:`work_operator` computes before pruning: every node pair's
    weight and each row's sum, kept so that :func:`update_work_operator`
    recomputes only the rows a changed node enters (the interactive
    session's matrix after a stroke moved a few cells' samples)."""

    n_cells: int
    cell_ptr: np.ndarray
    cell_idx: np.ndarray
    cell_of_node: np.ndarray
    nodes_of_cell: np.ndarray
    cell_row_ptr: np.ndarray
    cell_cols: np.ndarray
    cell_spatial: np.ndarray
    row_ptr: np.ndarray
    kind: int
    g: np.ndarray
    var: np.ndarray
    node_mass: np.ndarray
    sigma_r: float
    prune: float
    cols: np.ndarray
    raw: np.ndarray
    rowsum: np.ndarray

    def pair_args(self):
        return (self.cell_of_node, self.cell_row_ptr, self.cell_cols, self.cell_spatial,
                self.row_ptr, self.kind, self.g, self.var, self.node_mass, self.sigma_r,
                self.cols, self.raw, self.rowsum)

    def operator(self, with_measure=False):
        """The pruned, row-normalised operator of the kept pair weights."""
        # Pairs across strong edges weigh next to nothing; 200 passes through a
        # weight under PRUNE carry less than 1e-6 of a seed, far below the
        # threshold's 1e-4, and dropping them saves a sixth to a quarter of every
        # pass on real probes. (Not higher: at 1e-4 the pairs that carry a
        # selection through an anti-aliased edge go too, benchmarks/edge_leak.py.)
        # The test is on the geometric mean of the pair's two row-normalised
        # weights, the same both ways, so the kept weights stay symmetric and the
        # operator self-adjoint (what run_passes's Krylov method needs).
        n = len(self.g)
        parts = kernels.split_rows(self.row_ptr, workers())
        kept = np.empty(n, dtype=np.int64)
        kept_sum = np.empty(n)
        run_parts(kernels.prune_counts, parts, self.row_ptr, self.cols, self.raw,
                   self.node_mass, self.rowsum, float(self.prune), kept, kept_sum)
        indptr = np.r_[0, np.cumsum(kept)].astype(np.int32 if kept.sum() < 2**31 else np.int64)
        indices = np.empty(int(indptr[-1]), dtype=np.int32)
        data = np.empty(int(indptr[-1]))
        run_parts(kernels.prune_write, parts, self.row_ptr, self.cols, self.raw,
                   self.node_mass, self.rowsum, float(self.prune), kept_sum, indptr,
                   indices, data)
        P = sp.csr_matrix((data, indices, indptr), shape=(n, n))
        if with_measure:
            return P, kept_sum * self.node_mass
        return P


def _operator_build(gc, hc, wc, sigma_r, sigma_s, variance, mass, extra, prune, grid=None):
    """An :class:`OperatorBuild` with its pattern laid out, weights not yet
    computed."""
    std = np.sqrt(sigma_s / 2.0)
    radius = float(TRUNCATION * std)
    if grid is None:
        cell_ptr, cell_idx, cell_dist = regular_neighbourhood(hc, wc, radius)
        s_eff = calibrated_sigma_s(hc, wc, radius, float(sigma_s))
        n_cells = hc * wc
    else:
        cell_ptr, cell_idx, cell_dist = cell_neighbourhood(grid, radius)
        s_eff = _grid_sigma_s(grid, radius, float(sigma_s))
        n_cells = grid.n
    g = np.array(gc, dtype=np.float64)           # a copy: the build keeps it
    n = len(g)
    nodes_of_cell = np.ascontiguousarray(nodes_by_rank(n_cells, extra).T)
    cell_of_node = np.empty(n, dtype=np.int64)
    for col in nodes_of_cell.T:
        has = col >= 0
        cell_of_node[col[has]] = np.flatnonzero(has)
    # every node of a cell has its cell's row: all nodes of the neighbouring cells
    per_cell = (nodes_of_cell >= 0).sum(axis=1)
    cell_len = np.add.reduceat(per_cell[cell_idx], cell_ptr[:-1])
    row_ptr = np.r_[0, np.cumsum(cell_len[cell_of_node])].astype(np.int64)
    kind, var = _range_model(variance, n)
    node_mass = np.ones(n) if mass is None else np.ascontiguousarray(mass, dtype=np.float64)
    pairs = int(row_ptr[-1])
    cell_row_ptr = np.r_[0, np.cumsum(cell_len)].astype(np.int64)
    cell_cols = np.empty(int(cell_row_ptr[-1]), dtype=np.int32)
    cell_spatial = np.empty(int(cell_row_ptr[-1]))
    run_parts(kernels.cell_rows, kernels.split_rows(cell_row_ptr, workers()), nodes_of_cell,
               cell_ptr, cell_idx, np.asarray(cell_dist, dtype=np.float64), float(s_eff),
               cell_row_ptr, cell_cols, cell_spatial)
    return OperatorBuild(n_cells, cell_ptr, cell_idx, cell_of_node, nodes_of_cell, cell_row_ptr,
                         cell_cols, cell_spatial, row_ptr, kind, g, var, node_mass,
                         float(sigma_r), float(prune), np.empty(pairs, dtype=np.int32),
                         np.empty(pairs), np.empty(n))


def _range_model(variance, n):
    """The pair kernel's range model and its per-node variance columns."""
    if variance is None:
        return kernels.RANGE_PLAIN, np.zeros((n, 1))
    var = np.asarray(variance, dtype=np.float64)
    kind = kernels.RANGE_GREY_TWO_POINT if var.ndim == 2 else kernels.RANGE_EXPECTED
    var = var.reshape(n, -1)
    if kind == kernels.RANGE_GREY_TWO_POINT:
        var = np.c_[var, np.sqrt(var[:, 0])]            # the deviation along the axis
    return kind, np.array(var, order="C")                # a copy: a build keeps it


def work_operator_build(gc, hc, wc, sigma_r, sigma_s, variance=None, mass=None, extra=None,
                        prune=PRUNE, grid=None):
    """:func:`work_operator`'s :class:`OperatorBuild`, weights computed (its
    ``operator(with_measure)`` is ``work_operator``'s result)."""
    build = _operator_build(gc, hc, wc, sigma_r, sigma_s, variance, mass, extra, prune, grid)
    run_parts(_pair_weights, kernels.split_rows(build.row_ptr, workers()), *build.pair_args())
    return build


def update_work_operator(build, gc, variance=None):
    """Bring ``build`` (in place) to new node samples ``gc`` and
    ``variance`` (same nodes, masses and grid) and return its operator and
    measure: bit for bit :func:`work_operator` on them, recomputing only
    the rows of the nodes whose sample or variance changed and of their
    neighbours (the pairs of the other rows are unchanged; the pruning,
    which depends on both rows' sums, is redone everywhere)."""
    g = np.array(gc, dtype=np.float64)
    kind, var = _range_model(variance, len(g))
    if kind != build.kind or g.shape != build.g.shape or var.shape != build.var.shape:
        raise ValueError("update_work_operator needs the same nodes and range model")
    changed = np.flatnonzero((g != build.g).any(axis=1) | (var != build.var).any(axis=1))
    build.g, build.var = g, var
    if changed.size:
        cells = np.zeros(build.n_cells, bool)
        for c in np.unique(build.cell_of_node[changed]):
            cells[build.cell_idx[build.cell_ptr[c]:build.cell_ptr[c + 1]]] = True
        nodes = build.nodes_of_cell[cells].ravel()
        rows = np.zeros(len(g), bool)
        rows[nodes[nodes >= 0]] = True
        # runs of consecutive rows, each a range for the compiled loop
        edges = np.flatnonzero(np.diff(np.r_[False, rows, False].astype(np.int8)))
        for lo, hi in zip(edges[::2], edges[1::2]):
            _pair_weights(int(lo), int(hi), *build.pair_args())
    return build.operator(with_measure=True)


#: Node pairs evaluated at a time (their exponents stay in the cache).
PAIR_CHUNK = 16384


def _pair_weights(lo, hi, cell_of_node, cell_row_ptr, cell_cols, cell_spatial, row_ptr, kind,
                  g, var, mass, sigma_r, cols, raw, rowsum):
    """Rows ``lo:hi`` of the operator's pair weights, a chunk of rows at a
    time: the compiled loop writes the exponents, numpy exponentiates them."""
    n_exp = kernels.EXPONENTS[kind]
    buf = np.empty((PAIR_CHUNK, n_exp))
    factor = np.empty(PAIR_CHUNK)
    r0 = lo
    while r0 < hi:
        r1 = int(np.searchsorted(row_ptr, row_ptr[r0] + PAIR_CHUNK, side="right")) - 1
        r1 = min(hi, max(r1, r0 + 1))
        size = int(row_ptr[r1] - row_ptr[r0])
        if size > len(buf):                        # (a row longer than a chunk)
            buf = np.empty((size, n_exp))
            factor = np.empty(size)
        kernels.pair_exponents(r0, r1, cell_of_node, cell_row_ptr, cell_cols, cell_spatial,
                               row_ptr, kind, g, var, sigma_r, cols, buf, factor)
        np.exp(buf[:size], out=buf[:size])
        kernels.pair_weights(r0, r1, row_ptr, cols, buf, factor, mass, raw, rowsum)
        r0 = r1


def nodes_by_rank(n_cells, extra):
    """``(R + 1, n_cells)`` int64: row ``r`` holds each cell's node of rank
    ``r`` (row 0: the cell itself, node ``c``), -1 where it has none."""
    rows = [np.arange(n_cells)] + ([] if extra is None else list(np.atleast_2d(extra)))
    return np.stack(rows).astype(np.int64, copy=False)
