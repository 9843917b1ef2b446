"""Selection by edit propagation on the sphere (paper, section 4.1).

The soft selection starts from the seeds (eq. 6: +1 include, -1 exclude, 0
elsewhere) and is filtered repeatedly with the joint bilateral filter of eq. 7

    S_i^k = sum_j S_j^(k-1) z_ij / sum_j z_ij,
    z_ij  = exp(-||L_i - L_j||^2 / sigma_r) * exp(-Delta(w_i, w_j)^2 / sigma_s)   (eq. 8)

with Delta the great-circle distance in radians; the binary selection is
``S > epsilon``. ``sigma_r`` and ``sigma_s`` divide the squared distances
exactly as eq. 8 writes them, so the spatial kernel is a Gaussian of standard
deviation ``sqrt(sigma_s / 2)`` radians (0.1 rad, about 5.7 degrees, for the
default 0.02).

Decisions the paper leaves open (documented in ARCHITECTURE.md):

* **Range encoding.** ``L`` is the per-channel log10 of the linear radiance,
  ``log10(rgb + delta)`` with ``delta`` = 1e-3 of the probe's mean radiance:
  equal ratios are equal steps (Weber's law), so a dim floor/wall edge
  separates as well as a bright one, and the selection does not change with
  exposure. A tone-mapped encoding squeezes dark interiors to a few code
  values and loses those edges.
* **Seeds are held fixed** after every iteration (Dirichlet constraints). A
  painted include pixel is always selected and an exclude pixel never is;
  without holding, a thin include stroke beside a broad exclude stroke is
  averaged away in a few iterations (``tests/test_selection.py`` shows both).
* **The area equalisation** of the paper (pre-multiplying by the vertical
  cosine) is done where energy is concerned, with exact pixel solid angles
  in :mod:`.vpl`; the guide is the unweighted radiance, since the cosine
  ramp would itself look like an edge toward the poles.

Two engines share this interface:

``propagate_exact``
    the filter as written, with the full N x N kernel; only for small maps
    (it is the reference the tests compare with).
``propagate`` (engines "fine", the default, and "fast")
    the same filter on a sub-sampled grid whose pitch is two thirds of the spatial
    standard deviation, with fewer cells toward the poles (a reduced grid,
    :mod:`~envydepth_usd.workgrid`; point sub-sampling, as in Banterle et al. 2012's
    subsampled bilateral filter, so no blended "bridge" pixels appear across
    edges), with a second node in each cell whose pixels do not all
    resemble its sample (:func:`cell_nodes`), each cell held per layer in
    proportion to its seeded pixels, the kernel truncated at three standard
    deviations and stored as one sparse matrix shared by every layer, for
    all passes but the last; the last is taken at the probe's own pixels
    near the selections' boundaries, each blending the nodes with the
    filter's own weights (:func:`_final_pass`), and the full-resolution
    seeds are held. The grid's passes are evaluated in a Krylov space
    (:func:`_passes`: the same result in about a third of the sparse
    products).
``propagate(..., nodes="fine")`` (engine "fine", the default)
    the same, with up to four nodes a cell of narrower modes and their
    texture along the grey axis kept apart from across it
    (:data:`NODE_MODELS`): closer to the paper's filter where a selection
    ends at an anti-aliased edge; "fast" (two nodes of wide modes) takes
    about half its time.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import os

import numpy as np
import scipy.sparse as sp

from . import kernels
from .latlong import pixel_directions, pixel_directions_at, row_solid_angles
from .workgrid import grid_neighbourhood, work_grid

__all__ = ["range_guide", "propagate", "propagate_exact", "threshold",
           "select", "partition", "ENGINES", "DEFAULT_ENGINE", "work_shape", "work_operator",
           "cell_modes", "cell_nodes", "cell_pixel_counts", "NodeModel", "NODE_MODELS",
           "log_grey_two_point_weight"]

ENGINES = ("fast", "fine", "exact")
#: What extract, the CLI and the panel's export use unless told otherwise
#: (session 6: with the passes in a Krylov space, the fine node model meets
#: the interactive targets; benchmarks/README.md).
DEFAULT_ENGINE = "fine"

#: Work-grid pitch of the fast engine is the spatial standard deviation
#: divided by this; its kernel is truncated at TRUNCATION deviations.
PITCH_RATIO = 1.5
TRUNCATION = 3.0
#: Squared range distance, in units of sigma_r, within which a fine pixel
#: counts as the same mode as its cell's sample (cell_modes).
MODE_WINDOW = 3.0
#: Filter weights (row-normalised) below this are dropped (work_operator).
PRUNE = 1e-9
#: A cell gets a further node when at least this share of its pixels lies
#: outside the modes of its nodes so far (cell_nodes), up to
#: MAX_NODES_PER_CELL nodes.
SECOND_NODE_SHARE = 0.1
#: The fast node model's limit. With its wide modes a third node helps the
#: courtyard's fronts (band0 0.957 -> 0.965 against the paper's filter at
#: 256x128) and costs the interior's window (0.944 -> 0.878); more nodes pay
#: only with narrower modes (the fine model, NODE_MODELS).
MAX_NODES_PER_CELL = 2


@dataclasses.dataclass(frozen=True)
class NodeModel:
    """How the fast engine stands for the fine pixels of a work-grid cell.

    Attributes
    ----------
    max_nodes : int
        Nodes a cell may have (:func:`cell_nodes`).
    mode_window : float
        Squared range distance, in units of sigma_r, within which a pixel
        belongs to a node's mode; pixels outside every mode of a cell make
        a further node.
    grey_axis : bool
        Model a node's texture along the grey axis ``(1, ..., 1) / sqrt(C)``
        apart from across it: two points at the mean plus and minus the
        standard deviation along it (:func:`log_grey_two_point_weight`),
        instead of one variance averaged over the channels.
    prune : float
        Row-normalised weights below this are dropped (:func:`work_operator`).
    texture_window : float, optional
        Squared range distance, in units of sigma_r, within which a node's
        pixels give its mean and variance (default: ``mode_window``). A
        pixel beyond the mode but within this window is the node's texture,
        not another mode; beyond it (a cell that ran out of nodes) it is
        left out, so an edge is not mistaken for texture.
    """

    max_nodes: int = MAX_NODES_PER_CELL
    mode_window: float = MODE_WINDOW
    grey_axis: bool = False
    prune: float = PRUNE
    texture_window: float | None = None


#: The sub-sampled engine's node models. ``fast``: two nodes a cell, wide
#: modes. ``fine`` (the default, :data:`DEFAULT_ENGINE`): up to four nodes
#: of narrow modes with their texture along the grey axis; against the
#: paper's filter at 256x128 every benchmark layer but one reaches IoU 0.97
#: (the fast model: 14 of 18), at 1.1-1.6x the fast model's time
#: (benchmarks/README.md). Its nodes' texture is read over the fast model's
#: wider window (session 7: the interior's 12-pixel lamps 0.692 -> 0.923).
NODE_MODELS = {"fast": NodeModel(), "fine": NodeModel(4, 1.0, True, texture_window=MODE_WINDOW)}

#: The sub-sampled engine's cells: fewer toward the poles (a reduced grid,
#: :mod:`~envydepth_usd.workgrid`), so a polar cell has about the equator's
#: neighbours instead of up to six times as many.
REDUCED_GRID = True

#: Largest map the exact engine accepts (its kernel is N x N float64).
EXACT_MAX_PIXELS = 8192


def range_guide(radiance: np.ndarray) -> np.ndarray:
    """Range encoding ``L`` of eq. 8: per-channel log10 of the radiance.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        Linear radiance.

    Returns
    -------
    (H, W, 3) ndarray of float32
        ``log10(rgb + delta)``, ``delta`` = 1e-3 of the solid-angle weighted
        mean radiance (channel average), so a change of exposure only shifts
        the encoding and leaves its differences alone.
    """
    rgb = np.asarray(radiance, dtype=np.float32)
    h, w = rgb.shape[:2]
    wts = row_solid_angles(h, w)
    # float32 pixels, float64 sums: fast on 8 Mpx probes, exact enough for delta
    row_sums = rgb.sum(axis=(1, 2), dtype=np.float64)
    mean_y = float(np.dot(row_sums, wts) / (3.0 * wts.sum() * w))
    delta = np.float32(max(1e-3 * max(mean_y, 0.0), 1e-12))
    out = np.maximum(rgb, 0.0)
    out += delta
    return np.log10(out, out=out)


def _as_stack(seeds, dtype=np.float32):
    s = np.asarray(seeds, dtype=dtype)
    single = s.ndim == 2
    return (s[None] if single else s), single


def _check(guide, seeds, sigma_r, sigma_s, iterations):
    if guide.ndim != 3 or guide.shape[2] < 1:
        raise ValueError(f"guide must be (H, W, C), got shape {guide.shape}")
    if seeds.shape[1:] != guide.shape[:2]:
        raise ValueError(f"seeds shape {seeds.shape[1:]} does not match guide {guide.shape[:2]}")
    if not (sigma_r > 0 and sigma_s > 0):
        raise ValueError(f"sigma_r and sigma_s must be > 0, got {sigma_r}, {sigma_s}")
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")


def _iterate(P, S, free, pinned, iterations, progress=None):
    """``iterations`` passes of ``S <- free * (P @ S) + pinned``.

    ``free`` is the share of each node not held at a seed and ``pinned`` the
    held share's value: 0 and the seed on a seeded pixel, 1 and 0 on an
    unseeded one, and the fractions in between on a work-grid cell that a
    stroke covers in part (see :func:`_coarse_samples`). ``free=None``: no
    holding. ``progress(fraction)`` is called every twentieth of the way.
    """
    step = max(1, iterations // 20)
    for i in range(iterations):
        S = _product(P, S)
        if free is not None:
            S *= free
            S += pinned
        if progress is not None and ((i + 1) % step == 0 or i + 1 == iterations):
            progress((i + 1) / iterations)
    return S


def _product(P, S):
    """``P @ S``. A large sparse product is split into row blocks run on two
    threads (scipy's sparse product releases the GIL; each row's arithmetic
    is unchanged, so the result is identical)."""
    blocks = _row_blocks(P)
    if blocks is None:
        return P @ S
    out = np.empty((P.shape[0],) + S.shape[1:], dtype=np.result_type(P.dtype, S.dtype))
    jobs = [_pool().submit(_block_product, b, lo, hi, S, out) for b, lo, hi in blocks[1:]]
    _block_product(*blocks[0], S, out)
    for j in jobs:
        j.result()
    return out


#: From this many passes on, :func:`_passes` uses its Krylov method.
KRYLOV_MIN_PASSES = 40
#: The Krylov method stops when its estimate of the result moved by less
#: than this (absolute, per node, times the layer's largest seed) over the
#: last KRYLOV_CHECK steps; the threshold it serves is 1e-4.
KRYLOV_TOL = 1e-9
KRYLOV_CHECK = 4


def _passes(P, S, free, pinned, passes, measure=None, progress=None):
    """The result of ``passes`` passes of :func:`_iterate` from ``S =
    pinned``, in far fewer sparse products when ``measure`` is given.

    After n passes from the seeds, ``S_n = sum_{j<=n} A^j p`` with ``A =
    diag(free) P`` and ``p = pinned``: a fixed polynomial of ``A`` applied
    to ``p``. ``measure`` (from :func:`work_operator`) makes ``P``
    self-adjoint, so ``A`` is self-adjoint under the inner product weighted
    by ``measure / free`` on the nodes not fully held (``A`` maps every
    vector to zero on the others), and Lanczos's method evaluates the
    polynomial on a Krylov space: for 199 passes it agrees to 1e-10 after
    60-70 products on real probes instead of 199 (x^n is close to a
    polynomial of degree ~sqrt(n) on [-1, 1]). Each layer is its own
    Krylov space (its own ``free``), run side by side and stopped on its
    own, so a layer's result does not depend on the others (beyond
    rounding, 1e-14).

    Without ``measure``, with ``free=None`` (no holding) or for fewer than
    :data:`KRYLOV_MIN_PASSES` passes, the passes are run as they are.
    """
    if measure is None or free is None or passes < KRYLOV_MIN_PASSES:
        return _iterate(P, S, free, pinned, passes, progress=progress)
    pinned = np.asarray(pinned, dtype=np.float64)
    free = np.asarray(free, dtype=np.float64)
    k = pinned.shape[1]
    with np.errstate(divide="ignore"):
        G = np.where(free > 0, np.asarray(measure, dtype=np.float64)[:, None] / free, 0.0)
    q = free * _product(P, pinned)                 # A p: zero on the held nodes
    beta0 = np.sqrt(np.einsum("nk,nk->k", G, q * q))
    tol = KRYLOV_TOL * np.maximum(np.abs(pinned).max(axis=0, initial=0.0), 1.0)
    out = pinned.copy()
    todo = beta0 > 0
    budget = passes - 1          # one product went into q; never more than the passes
    # The Lanczos vectors, layer by layer (pages are touched only as far as
    # the method goes). No stopping test before 3 sqrt(passes) steps: the
    # polynomial cannot be matched by a lower degree (measured: 65-75 steps
    # for 199 passes).
    V = np.empty((k, budget + 1, len(q)))
    first_check = int(3 * np.sqrt(passes))
    v = q / np.where(todo, beta0, 1.0)
    v_prev = None
    alpha, beta = [], []
    last = np.zeros((0, k))                        # coefficients at the last check
    # Every layer runs until all have stopped (one product serves them all);
    # each keeps the coefficients of its own stopping step.
    coeff = [None] * k
    steps = 0
    while todo.any():
        V[:, steps] = v.T
        w = free * _product(P, v)
        if v_prev is not None:
            w -= beta[-1] * v_prev
        a = np.einsum("nk,nk->k", G, w * v)
        w -= a * v
        b = np.sqrt(np.einsum("nk,nk->k", G, w * w))
        alpha.append(a)
        beta.append(b)
        steps += 1
        if progress is not None:
            progress(min(3.0 * steps / budget, 1.0))
        # b ~ 0: the Krylov space is invariant, and the result exact
        broke = todo & (b <= 1e-13 * beta0)
        final = steps >= budget
        if (steps >= first_check and steps % KRYLOV_CHECK == 0) or broke.any() or final:
            c = np.zeros((steps, k))                                       # (steps, k)
            c[:, todo] = _lanczos_sum(np.array(alpha)[:, todo], np.array(beta[:-1])[:, todo],
                                      passes)
            dc = c.copy()
            dc[:last.shape[0]] -= last
            # the largest change of a node since the last check
            change = np.array([np.abs(dc[:, i] @ V[i, :steps]).max() if todo[i] else 0.0
                               for i in range(k)]) * beta0
            stop = todo & (broke | final | ((change <= tol) & (last.shape[0] > 0)))
            for i in np.flatnonzero(stop):
                coeff[i] = c[:, i]
            todo &= ~stop
            last = c
        v_prev, v = v, w / np.where(b > 0, b, 1.0)
    for i in range(k):
        if coeff[i] is not None:
            out[:, i] += beta0[i] * (coeff[i] @ V[i, :coeff[i].size])
    return out


def _lanczos_sum(alpha, beta, passes):
    """``sum_{i<passes} T^i e_1`` for the tridiagonal ``T`` of ``alpha``
    (diagonal, ``(m, k)``) and ``beta`` (off-diagonal, ``(m - 1, k)``), one
    ``T`` per column. Returns ``(m, k)``.

    The passes themselves, in the Krylov basis: ``passes`` products with an
    ``m x m`` tridiagonal matrix are a few ten thousand multiply-adds, a
    compiled loop's microseconds (a dense eigendecomposition took a
    millisecond per check; ``T``'s spectrum lies in ``A``'s, ``[-1, 1]``, so
    the powers stay bounded)."""
    alpha = np.ascontiguousarray(alpha, dtype=np.float64)
    beta = np.ascontiguousarray(beta, dtype=np.float64).reshape(-1, alpha.shape[1])
    out = np.empty_like(alpha)
    kernels.tridiagonal_power_sum(alpha, beta, int(passes), out)
    return out


#: Non-zeros from which a pass is split over threads.
THREADED_NNZ = 400_000


def _row_blocks(P):
    if not sp.issparse(P) or P.nnz < THREADED_NNZ or _workers() < 2:
        return None
    blocks = getattr(P, "_envydepth_blocks", None)       # cut once per operator
    if blocks is None:
        cut = int(np.searchsorted(P.indptr, P.nnz // 2))
        blocks = [(_row_view(P, 0, cut), 0, cut), (_row_view(P, cut, P.shape[0]), cut, P.shape[0])]
        P._envydepth_blocks = blocks
    return blocks


def _row_view(P, lo, hi):
    """Rows ``lo:hi`` of a CSR matrix sharing its data and indices (slicing
    copies them: 25 ms for the fine model's operator at 1600x800)."""
    a, b = int(P.indptr[lo]), int(P.indptr[hi])
    # (set after construction: the constructor copies a view of less than
    # half its base)
    block = sp.csr_matrix((hi - lo, P.shape[1]), dtype=P.dtype)
    block.indptr = P.indptr[lo:hi + 1] - P.indptr.dtype.type(a)
    block.indices = P.indices[a:b]
    block.data = P.data[a:b]
    return block


def _block_product(block, lo, hi, S, out):
    out[lo:hi] = block @ S


@functools.lru_cache(maxsize=1)
def _pool():
    return concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="envydepth-pass")


def _pixel_holding(S0):
    """``free`` and ``pinned`` of :func:`_iterate` for seeds held pixel by
    pixel: (N, K) each."""
    flat = S0.reshape(S0.shape[0], -1).T.astype(np.float64)
    return (flat == 0).astype(np.float64), flat


def propagate_exact(guide, seeds, *, sigma_r=0.05, sigma_s=0.02, iterations=200,
                    hold_seeds=True):
    """The paper's iterative joint bilateral filter with the full kernel.

    Parameters
    ----------
    guide : (H, W, C) ndarray
        Range encoding (see :func:`range_guide`).
    seeds : (H, W) or (K, H, W) ndarray
        Seeds per selection: +1 include, -1 exclude, 0 unknown.
    sigma_r, sigma_s : float
        Bandwidths of eq. 8 (dividing the squared distances).
    iterations : int
        Number of filter passes (the paper uses 200).
    hold_seeds : bool
        Reset seeded pixels to their seed after every pass (the project's
        choice, see the module docstring).

    Returns
    -------
    ndarray
        Soft selection(s), the shape of ``seeds``.
    """
    guide = np.asarray(guide, dtype=np.float64)
    S0, single = _as_stack(seeds, np.float64)
    _check(guide, S0, sigma_r, sigma_s, iterations)
    k, h, w = S0.shape
    n = h * w
    if n > EXACT_MAX_PIXELS:
        raise ValueError(f"the exact engine is for small maps (at most {EXACT_MAX_PIXELS} "
                         f"pixels); got {w}x{h}. Use the fast engine or downsample.")
    g = guide.reshape(n, -1)
    d = pixel_directions(h, w).reshape(n, 3)
    # Squared distances through Gram matrices (no N x N x C temporaries);
    # the chord-based angle stays accurate at the small distances that
    # dominate the kernel.
    chord = np.sqrt(np.maximum(2.0 - 2.0 * (d @ d.T), 0.0))
    logw = 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0), out=chord)
    logw **= 2
    logw /= -sigma_s
    gg = (g * g).sum(1)
    rng = gg[:, None] + gg[None, :] - 2.0 * (g @ g.T)
    np.maximum(rng, 0.0, out=rng)
    logw -= rng / sigma_r
    del rng
    P = np.exp(logw, out=logw)
    P /= P.sum(axis=1, keepdims=True)
    S = S0.reshape(k, n).T.copy()
    free, pinned = _pixel_holding(S0) if hold_seeds else (None, None)
    S = _iterate(P, S, free, pinned, iterations)
    out = S.T.reshape(k, h, w)
    return out[0] if single else out


# --------------------------------------------------------------------------
# fast engine

def work_shape(height: int, width: int, sigma_s: float, work_height: int | None = None):
    """Grid the fast engine iterates on: pitch the spatial standard
    deviation over :data:`PITCH_RATIO`, never finer than the probe, at least
    16 rows.

    By default a probe less than twice the grid's height is iterated at its
    own resolution: sub-sampling by less than 2 saves less than 4x of a
    cheap computation and irregular 3-of-4 point sampling costs agreement
    (at 128x64 the courtyard's sky: IoU 0.86 sub-sampled, 0.998 not). An
    explicit ``work_height`` is always honoured.
    """
    if work_height is None:
        std = np.sqrt(sigma_s / 2.0)
        work_height = int(np.ceil(PITCH_RATIO * np.pi / std))
        if height < 2 * work_height:
            work_height = height
    hc = int(min(height, max(16, work_height)))
    wc = int(min(width, 2 * hc))
    return hc, wc


@functools.lru_cache(maxsize=8)
def _neighbourhood(hc, wc, radius):
    """Sparsity pattern of the truncated spatial kernel on an hc x wc
    lat-long grid, in CSR form: ``indptr``, ``indices`` and the great-circle
    distance of each pair, for all pixel pairs whose centres are within
    ``radius`` radians.

    Depends only on the grid (not on the probe), so it is cached. Because
    the grid is symmetric under rotation in longitude, the neighbours of
    pixel (a, c) are those of (a, 0) shifted by c columns: the distances are
    computed once per row, not once per pixel.
    """
    lat = 0.5 * np.pi - np.pi * (np.arange(hc) + 0.5) / hc
    dlon = 2.0 * np.pi / wc
    sa, ca = np.sin(lat), np.cos(lat)
    per_row_b, per_row_off, per_row_d = [], [], []
    for a in range(hc):
        bs = np.nonzero(np.abs(lat - lat[a]) <= radius + 1e-12)[0]
        # longitude half-width of the cap at each other row
        den = ca[a] * ca[bs]
        with np.errstate(divide="ignore", invalid="ignore"):
            cphi = (np.cos(radius) - sa[a] * sa[bs]) / den
        half = np.where(den < 1e-12, np.pi, np.arccos(np.clip(cphi, -1.0, 1.0)))
        m = np.minimum(wc // 2, np.floor(half / dlon).astype(np.int64) + 1)
        cnt = 2 * m + 1
        full = cnt > wc
        cnt = np.where(full, wc, cnt)
        rep = np.repeat(np.arange(bs.size), cnt)
        first = np.cumsum(cnt) - cnt
        off = np.arange(rep.size) - first[rep] - np.where(full, wc // 2, m)[rep]
        b = bs[rep]
        cosd = sa[a] * sa[b] + ca[a] * ca[b] * np.cos(off * dlon)
        # chord-based angle: accurate for the small distances that matter
        chord = np.sqrt(np.maximum(2.0 - 2.0 * cosd, 0.0))
        ang = 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))
        keep = ang <= radius
        per_row_b.append(b[keep]); per_row_off.append(off[keep]); per_row_d.append(ang[keep])
    counts = np.array([x.size for x in per_row_b])
    indptr = np.concatenate([[0], np.cumsum(np.repeat(counts, wc))])
    cols = np.arange(wc, dtype=np.int32)[:, None]
    indices = np.empty(int(indptr[-1]), dtype=np.int32)
    dist = np.empty(int(indptr[-1]))
    pos = 0
    for b, off, d in zip(per_row_b, per_row_off, per_row_d):
        # column c of the row: (off + c) mod wc, with off reduced once
        # (written in place, int32: np.tile and a modulo per pair were most
        # of the time)
        t = indices[pos:pos + wc * off.size].reshape(wc, off.size)
        np.add(cols, np.mod(off, wc).astype(np.int32)[None, :], out=t)
        t -= np.int32(wc) * (t >= wc)
        t += (b * wc).astype(np.int32)[None, :]
        dist[pos:pos + wc * off.size].reshape(wc, off.size)[:] = d
        pos += wc * off.size
    for arr in (indptr, indices, dist):
        arr.setflags(write=False)
    return indptr, indices, dist


@functools.lru_cache(maxsize=32)
def _calibrated_sigma_s(hc, wc, radius, sigma_s):
    """The sigma_s that gives the truncated kernel on the work grid the
    second moment of the full continuous one (E[Delta^2] = sigma_s).

    Truncation and a coarse grid both shrink the kernel's variance, and 200
    passes compound it: the selection's reach falls short where no edge stops
    it. Matching the second moment (on the equator row, where the grid is
    closest to uniform) restores the reach of the paper's filter.
    """
    indptr, _, dist = _neighbourhood(hc, wc, radius)
    a = (hc // 2) * wc
    return _calibrate(np.asarray(dist[indptr[a]:indptr[a + 1]]) ** 2, sigma_s)


def _grid_sigma_s(grid, radius, sigma_s):
    """:func:`_calibrated_sigma_s` for any :class:`~.workgrid.WorkGrid` (its
    equator row is the regular grid's)."""
    if grid.regular:
        return _calibrated_sigma_s(grid.hc, grid.wc, radius, sigma_s)
    indptr, _, dist = grid_neighbourhood(grid, radius)
    a = int(grid.offsets[grid.hc // 2])
    return _calibrate(np.asarray(dist[indptr[a]:indptr[a + 1]]) ** 2, sigma_s)


def _cell_neighbourhood(grid, radius, within=None):
    """The cells within ``radius`` of each cell of ``grid`` (CSR with
    distances); on a reduced grid taken from the pattern of the larger
    radius ``within`` when given (:func:`~.workgrid.grid_neighbourhood`)."""
    if grid.regular:
        return _neighbourhood(grid.hc, grid.wc, radius)
    return grid_neighbourhood(grid, radius, within)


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
        Texture variance of each cell (see :func:`cell_modes`); two columns:
        along the grey axis and across it (:func:`cell_nodes` with
        ``grey_axis``; the weight is then :func:`log_grey_two_point_weight`). With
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
        :func:`cell_nodes`); ``gc``, ``variance`` and ``mass`` then have one
        row per node, cells first. Every node of a cell is linked to every
        node of each neighbouring cell (and to the other nodes of its own).

    prune : float
        Pairs whose two row-normalised weights have a geometric mean below
        this are dropped (both directions, so the pattern stays symmetric).
    with_measure : bool
        Also return the measure under which the operator is self-adjoint.
    grid : WorkGrid, optional
        The cells (default: the regular ``hc x wc`` grid; a reduced one has
        fewer cells toward the poles, :mod:`~envydepth_usd.workgrid`).

    Returns
    -------
    P : scipy.sparse.csr_matrix, shape (N, N)
        N = hc * wc, plus the further nodes. ``P = D^-1 W M``: ``W`` the
        symmetric pair weights, ``M`` the masses, ``D`` the row sums of
        ``W M``.
    measure : (N,) ndarray
        Only with ``with_measure``: ``D M``, so that ``measure * P`` is
        symmetric (see :func:`_passes`).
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
        # operator self-adjoint (what _passes's Krylov method needs).
        n = len(self.g)
        parts = kernels.split_rows(self.row_ptr, _workers())
        kept = np.empty(n, dtype=np.int64)
        kept_sum = np.empty(n)
        _run_parts(kernels.prune_counts, parts, self.row_ptr, self.cols, self.raw,
                   self.node_mass, self.rowsum, float(self.prune), kept, kept_sum)
        indptr = np.r_[0, np.cumsum(kept)].astype(np.int32 if kept.sum() < 2**31 else np.int64)
        indices = np.empty(int(indptr[-1]), dtype=np.int32)
        data = np.empty(int(indptr[-1]))
        _run_parts(kernels.prune_write, parts, self.row_ptr, self.cols, self.raw,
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
        cell_ptr, cell_idx, cell_dist = _neighbourhood(hc, wc, radius)
        s_eff = _calibrated_sigma_s(hc, wc, radius, float(sigma_s))
        n_cells = hc * wc
    else:
        cell_ptr, cell_idx, cell_dist = _cell_neighbourhood(grid, radius)
        s_eff = _grid_sigma_s(grid, radius, float(sigma_s))
        n_cells = grid.n
    g = np.array(gc, dtype=np.float64)           # a copy: the build keeps it
    n = len(g)
    nodes_of_cell = np.ascontiguousarray(_nodes_of_cell(n_cells, extra).T)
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
    _run_parts(kernels.cell_rows, kernels.split_rows(cell_row_ptr, _workers()), nodes_of_cell,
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
    _run_parts(_pair_weights, kernels.split_rows(build.row_ptr, _workers()), *build.pair_args())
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


def _nodes_of_cell(n_cells, extra):
    """``(R + 1, n_cells)`` int64: row ``r`` holds each cell's node of rank
    ``r`` (row 0: the cell itself, node ``c``), -1 where it has none."""
    rows = [np.arange(n_cells)] + ([] if extra is None else list(np.atleast_2d(extra)))
    return np.stack(rows).astype(np.int64, copy=False)


def _workers():
    return min(2, os.cpu_count() or 1)


def _run_parts(kernel, parts, *args):
    """``kernel(lo, hi, *args)`` for each row range, the first on this
    thread and the others on the pass pool (the kernels release the GIL and
    write disjoint rows)."""
    jobs = [_pool().submit(kernel, lo, hi, *args) for lo, hi in parts[1:]]
    kernel(*parts[0], *args)
    for j in jobs:
        j.result()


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


def cell_modes(guide, gc, hc, wc, sigma_r, samples_per_cell=8, cell_rows=None):
    """Colour and texture of each work-grid cell's mode.

    A cell's *mode* is the fine pixels of the cell that resemble the cell's
    sample: within ``MODE_WINDOW * sigma_r`` of it in squared range
    distance. Pixels across an edge are another mode and are left out, so
    an edge cell is not mistaken for a textured one.

    Why: one sample per cell stands for many pixels. On real texture the
    paper's filter links two cells through the *average* range weight of
    all their pixel pairs; a single pair of samples over- or under-states it
    at random (a sample is off its mode's mean by the texture itself). The
    mode's mean and variance let :func:`work_operator` use the expected
    weight instead (``tests/test_selection.py`` checks it against the
    brute-force pixel-pair average). The fine pixels are strided to at most
    ``samples_per_cell`` a side per cell: enough for a mean and a variance,
    and the cost stays flat with the probe's size.

    Parameters
    ----------
    guide : (H, W, C) ndarray
        Full-resolution range encoding.
    gc : (hc * wc, C) ndarray
        Each cell's sample (see :func:`_coarse_samples`).
    cell_rows : (int, int), optional
        Only the cells of rows ``a <= row < b`` (what the whole grid gives
        there, bit for bit: a cell's mode uses its own pixels only).

    Returns
    -------
    modes : (hc * wc, C) ndarray of float64
        Mean range encoding of each cell's mode.
    variance : (hc * wc,) ndarray of float64
        Its variance per channel, averaged over the channels. (With
        ``cell_rows``, ``(b - a) * wc`` of each.)
    """
    h, w, nch = guide.shape
    sr = max(1, (h // hc) // samples_per_cell)
    sc = max(1, (w // wc) // samples_per_cell)
    rows = np.arange(0, h, sr)
    a, b = (0, hc) if cell_rows is None else cell_rows
    rows = rows[(rows * hc // h >= a) & (rows * hc // h < b)]
    cols = np.arange(0, w, sc)
    g = np.asarray(guide, dtype=np.float32)[rows][:, cols]
    rcell = rows * hc // h
    ccell = cols * wc // w
    rstart = np.searchsorted(rcell, np.arange(a, b))
    cstart = np.searchsorted(ccell, np.arange(wc))
    centre = np.asarray(gc, dtype=np.float32).reshape(hc, wc, nch)[rcell][:, ccell]
    d = g - centre
    m = (np.einsum("rwc,rwc->rw", d, d) <= MODE_WINDOW * sigma_r).astype(np.float32)

    def cell_sums(x):
        return np.add.reduceat(np.add.reduceat(x, rstart, axis=0), cstart, axis=1)

    # A cell whose strided pixels all missed its sample's mode counts as
    # untextured (n = 0 there).
    n = np.maximum(cell_sums(m).astype(np.float64), 1.0)
    dm = d * m[..., None]
    mean = cell_sums(dm).astype(np.float64) / n[..., None]
    sq = cell_sums(np.einsum("rwc,rwc->rw", dm, d)).astype(np.float64) / n
    var = (np.maximum(sq - (mean ** 2).sum(-1), 0.0) / nch).ravel()
    return np.asarray(gc, dtype=np.float64)[a * wc:b * wc] + mean.reshape(-1, nch), var


def cell_nodes(guide, S0, rep, hc, wc, sigma_r, samples_per_cell=5, max_nodes=None,
               mode_window=None, grey_axis=False, texture_window=None, grid=None):
    """Up to :data:`MAX_NODES_PER_CELL` nodes per work-grid cell: its
    sample's mode, then, one at a time, the pixels that resemble none of
    the nodes so far.

    A cell that straddles an edge, or holds a feature smaller than itself
    (a lamp, a gap between curtains), has pixels that do not resemble its
    sample. One node per cell drops them from the filter: light cannot leak
    through them to the far side of a thin edge as it does in the paper's
    filter, and nothing carries their own selection. Where at least
    :data:`SECOND_NODE_SHARE` of a cell's pixels lie outside the modes of
    its nodes so far, they become a further node, represented by the one of
    them nearest their mean (a colour that occurs, not a blend). Each pixel
    belongs to the nearest of its cell's samples; each node's pixels within
    ``texture_window * sigma_r`` of its sample (by default its mode, those
    within ``mode_window * sigma_r``) give its mean and variance as in
    :func:`cell_modes`, its mass is its share of the
    cell's pixels, and its held share (:func:`_coarse_samples`) counts the
    seeded pixels that belong to it. Pixels are strided to at most
    ``samples_per_cell`` a side per cell, as in :func:`cell_modes`.

    Parameters
    ----------
    max_nodes : int, optional
        Nodes a cell may have (default :data:`MAX_NODES_PER_CELL`).
    mode_window : float, optional
        Squared range distance, in units of ``sigma_r``, of a node's mode
        (default :data:`MODE_WINDOW`).
    grey_axis : bool
        Return each node's variance along the grey axis and across it
        (see :class:`NodeModel`) instead of one averaged over the channels.
    texture_window : float, optional
        Squared range distance, in units of ``sigma_r``, of the pixels that
        give a node's mean and variance (default ``mode_window``; see
        :class:`NodeModel`).
    grid : WorkGrid, optional
        The cells (default: the regular ``hc x wc`` grid); ``hc * wc``
        below is then its number of cells.

    Returns
    -------
    extra : (R, hc * wc) int
        Node index of each cell's further nodes (row ``r``: its node
        ``r + 2``), -1 where none; the first node of cell ``c`` is node
        ``c``, and the further nodes are numbered from ``hc * wc`` on, row
        by row, in cell order within a row. ``R = max_nodes - 1`` at most
        (rows no cell uses are left out).
    node_rep : (N,) int
        Flat fine index of each node's sample.
    modes, variance, mass : (N, C), (N,), (N,) float64
        ``variance`` is ``(N, 2)`` with ``grey_axis``: the variance of the
        node's grey coordinate (along ``(1, ..., 1) / sqrt(C)``) and its
        variance per channel across that axis.
    free, pinned : (N, K) float64
        The held share of each node and its value, per layer (see :func:`_iterate`).
    """
    h, w, nch = guide.shape
    k = S0.shape[0]
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    n = grid.n
    max_nodes = MAX_NODES_PER_CELL if max_nodes is None else int(max_nodes)
    mode_window = MODE_WINDOW if mode_window is None else float(mode_window)
    flat_guide = guide.reshape(-1, nch)
    sr = max(1, (h // hc) // samples_per_cell)
    sc = max(1, (w // wc) // samples_per_cell)
    rows = np.arange(0, h, sr)
    cols = np.arange(0, w, sc)
    g = np.ascontiguousarray(np.asarray(guide, dtype=np.float32)[::sr, ::sc]).reshape(-1, nch)
    cell = grid.cell_of(rows[:, None], cols[None, :]).ravel()
    pix = (rows[:, None] * w + cols[None, :]).ravel()
    samp1 = flat_guide[rep].astype(np.float32)
    d1 = g - samp1[cell]
    nearest = np.einsum("mc,mc->m", d1, d1)
    del d1
    window = np.float32(mode_window * sigma_r)
    texture = window if texture_window is None else np.float32(float(texture_window) * sigma_r)
    cnt = np.bincount(cell, minlength=n).astype(np.float64)
    extra, reps = [], [rep]
    N = n
    for _ in range(max_nodes - 1):
        outside = nearest > window
        n_out = np.bincount(cell, weights=outside, minlength=n)
        has = (n_out > 0) & (n_out >= SECOND_NODE_SHARE * cnt)
        if not has.any():
            break
        # the new sample: the outside pixel nearest the outside pixels' mean
        cand = np.flatnonzero(outside & has[cell])
        cc = cell[cand]
        mean_out = np.stack([np.bincount(cc, weights=g[cand, c], minlength=n)
                             for c in range(nch)], axis=1) / np.maximum(n_out, 1)[:, None]
        diff = g[cand] - mean_out[cc]
        d_mean = np.einsum("mc,mc->m", diff, diff)
        # per cell the nearest, the first in raster order among equals
        # (minimum.at twice, as nearest_seeded: no sort)
        least = np.full(n, np.inf, dtype=d_mean.dtype)
        np.minimum.at(least, cc, d_mean)
        near = d_mean == least[cc]
        first = np.full(n, len(pix), dtype=np.int64)
        np.minimum.at(first, cc[near], cand[near])
        best = first[first < len(pix)]
        new_cells = cell[best]
        idx = np.full(n, -1, dtype=np.int64)
        idx[new_cells] = N + np.arange(new_cells.size)
        N += new_cells.size
        extra.append(idx)
        reps.append(pix[best])
        local = np.full(n, -1, dtype=np.int64)
        local[new_cells] = np.arange(new_cells.size)
        kernels.nearer_new_node(g, cell, local, flat_guide[pix[best]].astype(np.float32),
                                nearest)
    extra = np.array(extra, dtype=np.int64).reshape(-1, n)
    node_rep = np.concatenate(reps)
    node_cell = np.r_[np.arange(n), np.concatenate([np.flatnonzero(x >= 0) for x in extra])
                      if len(extra) else np.zeros(0, np.int64)]
    samp = flat_guide[node_rep].astype(np.float32)

    def nearer(values, cells, eligible=None):
        """Node of each pixel: the nearest of its cell's samples (of the
        ``eligible`` nodes only, the cell's first node always one), and
        the squared range distance to it (a compiled loop)."""
        node = np.empty(len(cells), dtype=np.int64)
        dist = np.empty(len(cells), dtype=np.float32)
        kernels.nearest_node(np.ascontiguousarray(values, dtype=np.float32),
                             np.ascontiguousarray(cells, dtype=np.int64), samp, extra,
                             np.ones(N, bool) if eligible is None else eligible, node, dist)
        return node, dist

    node_of = nearer(g, cell)[0]
    dd = g - samp[node_of]
    inmode = np.einsum("mc,mc->m", dd, dd) <= texture
    n_mode = np.maximum(np.bincount(node_of, weights=inmode, minlength=N), 1.0)
    mean = np.stack([np.bincount(node_of, weights=dd[:, c] * inmode, minlength=N)
                     for c in range(nch)], axis=1) / n_mode[:, None]
    sq = np.bincount(node_of, weights=np.einsum("mc,mc->m", dd, dd) * inmode,
                     minlength=N) / n_mode
    total = np.maximum(sq - (mean ** 2).sum(1), 0.0)
    if grey_axis and nch > 1:
        grey = dd.sum(1) / np.sqrt(nch)
        gm = np.bincount(node_of, weights=grey * inmode, minlength=N) / n_mode
        gq = np.bincount(node_of, weights=grey * grey * inmode, minlength=N) / n_mode
        v_grey = np.clip(gq - gm ** 2, 0.0, total)
        variance = np.stack([v_grey, (total - v_grey) / (nch - 1)], axis=1)
    else:
        variance = total / nch
    modes = samp.astype(np.float64) + mean
    share = np.bincount(node_of, minlength=N) / cnt[node_cell]
    counts = grid.pixel_counts()
    mass = np.maximum(share * counts[node_cell], 1.0)
    free = np.ones((N, k))
    pinned = np.zeros((N, k))
    flat = S0.reshape(k, -1)
    seeded = np.nonzero((flat != 0).any(axis=0))[0]
    if seeded.size:
        r, c = np.divmod(seeded, w)
        values = flat_guide[seeded].astype(np.float32)
        cells = grid.cell_of(r, c)
        node, dist = nearer(values, cells)
        # A seeded pixel unlike its nearest node (outside its mode) is held
        # on the nearest node whose sample is itself painted (a seeded
        # cell's first node always is): otherwise a lamp's painted pixel
        # could hold the node of the unpainted halo beside it, which the
        # paper's filter leaves almost untouched (the interior's lamps).
        unlike = np.flatnonzero(dist > window)
        if unlike.size and len(extra):
            painted = (flat[:, node_rep] != 0).any(axis=0)
            node[unlike] = nearer(values[unlike], cells[unlike], painted)[0]
        for j in range(k):
            v = flat[j, seeded].astype(np.float64)
            free[:, j] -= np.bincount(node, weights=v != 0, minlength=N) / mass
            pinned[:, j] = np.bincount(node, weights=v, minlength=N) / mass
        np.clip(free, 0.0, 1.0, out=free)
        np.clip(pinned, -1.0, 1.0, out=pinned)
    return extra, node_rep, modes, variance, mass, free, pinned


def _subsample_rows_cols(h, w, hc, wc):
    """Fine pixel nearest to each coarse pixel centre."""
    r = np.minimum(((np.arange(hc) + 0.5) * h / hc).astype(np.int64), h - 1)
    c = np.minimum(((np.arange(wc) + 0.5) * w / wc).astype(np.int64), w - 1)
    return r, c


def cell_pixel_counts(h, w, hc, wc):
    """Number of fine pixels in each work-grid cell, (hc * wc,) float64."""
    rows_per = np.bincount(np.arange(h) * hc // h, minlength=hc)
    cols_per = np.bincount(np.arange(w) * wc // w, minlength=wc)
    return np.outer(rows_per, cols_per).ravel().astype(np.float64)


def _representatives(S0, hc, wc, grid=None):
    """Each work-grid cell's representative pixel (see :func:`_coarse_samples`),
    with the flat indices of the seeded pixels (of any layer) and their cells.
    ``grid``: the cells (default: the regular ``hc x wc`` grid)."""
    k, h, w = S0.shape
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    rs, cs = grid.centre_pixels()
    rep = rs * w + cs
    seeded = np.nonzero((S0.reshape(k, -1) != 0).any(axis=0))[0]
    cells, nearest, _, cell = nearest_seeded(seeded, h, w, hc, wc, grid)
    rep[cells] = nearest
    return rep, seeded, cell


def nearest_seeded(seeded, h, w, hc, wc, grid=None):
    """The seeded pixel nearest the centre of each work-grid cell that holds
    any (the first in raster order among equals); ``grid``: the cells
    (default: the regular ``hc x wc`` grid).

    Parameters
    ----------
    seeded : (n,) int ndarray
        Flat indices of the seeded pixels of an ``(h, w)`` probe, ascending.

    Returns
    -------
    cells, nearest : (m,) int ndarray
        The cells holding a seeded pixel, and that pixel.
    dist : (m,) float ndarray
        Its squared distance from the cell's centre, in pixels.
    cell : (n,) int ndarray
        The cell of each seeded pixel.
    """
    r, c = np.divmod(seeded, w)
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    n = grid.n
    cell = grid.cell_of(r, c)
    if not seeded.size:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), cell
    cr, cc = grid.centres()
    dist = (r + 0.5 - cr[cell]) ** 2 + (c + 0.5 - cc[cell]) ** 2
    # minimum.at twice, (distance, then index): no sort of the seeded pixels
    best = np.full(n, np.inf)
    np.minimum.at(best, cell, dist)
    near = dist == best[cell]
    first = np.full(n, h * w, dtype=np.int64)
    np.minimum.at(first, cell[near], seeded[near])
    cells = np.flatnonzero(first < h * w)
    return cells, first[cells], best[cells], cell


def _coarse_samples(S0, hc, wc):
    """Point sub-sampling of the probe onto the work grid, with its seeds.

    Each coarse cell is represented by one fine pixel: the seeded pixel
    nearest the cell's centre if the cell holds any seed (of any layer),
    else the pixel at its centre, so a held cell's colour is a colour that
    was painted on.

    A cell stands for all its fine pixels, so for each layer it is held in
    proportion to the share of them that layer's strokes cover: after every
    pass its value is ``(1 - f) * filtered + f * seed`` (:func:`_iterate`),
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
    rep, seeded, cell = _representatives(S0, hc, wc)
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


def _jbu(S_c, guide_c, guide, hc, wc, sigma_r, taps=2,
         wide_taps=4, resemble=float(np.exp(-4.0)), epsilon=None, binary=False, second=None):
    """Joint bilateral upsampling of coarse soft selections (Nc, K) to the
    fine grid of ``guide`` (the session's preview; :func:`propagate` takes
    its last pass at full resolution instead, :func:`_final_pass`).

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

    ``second``: ``(index, S2, g2)``, the second nodes of :func:`cell_nodes`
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

    offsets = _tap_offsets
    offs = offsets(taps)
    straddles = side = None
    if epsilon is not None:
        above = Sc > epsilon
        below = ~above
        if S2 is not None:
            above, below = above | (S2 > epsilon), below | ~(S2 > epsilon)
        straddles, side = _straddles(above, below, offsets(wide_taps))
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
            cols = np.flatnonzero(straddles[y0 + 1][xw])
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
        if straddles is not None:
            # (where every range weight underflowed, the blend above is no
            # blend at all: those pixels take the second look regardless)
            lost &= straddles[y0 + 1][xw[cols]][None, :] | (den < 1e-30)
        lost = np.nonzero(lost)
        if lost[0].size:
            xs, x0s = x[cols], x0[cols]
            res[lost] = _jbu_wide(Sc, gc, fg[lost], y[lost[0]], np.full(lost[0].size, y0),
                                  xs[lost[1]], x0s[lost[1]], hc, wc, inv_r, offsets(wide_taps),
                                  resemble)
        if binary:
            out[:, r0:r1, cols] = np.moveaxis(res > epsilon, 2, 0)
        else:
            out[:, r0:r1] = np.moveaxis(res, 2, 0)
    return out


#: Offsets from a pixel's anchor cell (the cell whose centre is up-left of
#: it) of the 2 x 2 cells whose nodes decide whether it needs the final pass.
FINAL_PASS_WINDOW = range(0, 2)
#: The final pass blends the nodes of the cells within this many spatial
#: deviations plus this many cell pitches of the pixel's cell centre (so
#: every node within FINAL_PASS_REACH deviations of the pixel itself).
FINAL_PASS_REACH = 2.0
FINAL_PASS_MARGIN = 0.5


def _final_pass(S, node_rep, modes, variance, mass, extra, guide, hc, wc,
                sigma_r, sigma_s, pixels, iterations, start=None, grid=None):
    """The last pass of the filter (eq. 7), evaluated at fine pixels from the
    nodes' selections after the other passes.

    Pixel ``i`` takes the weighted mean of the nodes within reach, each
    weighing as many fine pixels as it stands for (``mass``) times the
    *expected* range weight between pixel ``i``'s own range encoding and a
    pixel of the node's mode (:func:`log_expected_range_weight` with the
    pixel's variance zero), times the spatial weight of eq. 8. That is the
    paper's pass with its sum over pixels estimated from the nodes; unlike
    a joint bilateral upsampling's few taps, it sees every node the
    filter's kernel reaches, so a pixel on a feature smaller than a cell
    finds the feature's nodes wherever they are, and an edge pixel is
    weighed against both sides by the filter's own weights.

    The pixel's own weight in eq. 7 is 1, against ``a_i`` for all the
    others together: a pixel unlike everything around it (an anti-aliased
    rim) barely moves from its start in ``iterations`` passes. Its value is
    therefore ``F + (1 + a_i)^-T (S0 - F)`` with ``F`` the weighted mean,
    which is exact if its neighbours kept their final values throughout.

    The spatial weight uses the chord for the great-circle distance (as a
    dot product; 0.6% apart in weight at three standard deviations), so the
    log weight of every pixel-node pair is one inner product: the pass is,
    per work-grid cell, two small matrix products and an exponential.

    Parameters
    ----------
    S : (N, K) ndarray
        Node selections.
    pixels : (M,) int ndarray
        Flat fine indices to evaluate.
    start : (K, M) ndarray, optional
        The pixels' values before the first pass (their seeds); zero if
        not given.
    grid : WorkGrid, optional
        The cells (default: the regular ``hc x wc`` grid).

    Returns
    -------
    (M, K) ndarray of float32
    """
    h, w, nch = guide.shape
    k = S.shape[1]
    out = np.empty((pixels.size, k), np.float32)
    if pixels.size == 0:
        return out
    std = np.sqrt(sigma_s / 2.0)
    # every node within FINAL_PASS_REACH deviations of a pixel of the cell
    radius = float(FINAL_PASS_REACH * std + FINAL_PASS_MARGIN * np.pi / hc)
    grid = work_grid(h, w, hc, wc, reduced=False) if grid is None else grid
    indptr, indices, _ = _cell_neighbourhood(grid, radius, within=float(TRUNCATION * std))
    # every node of every cell within reach: each cell's nodes by rank
    ranks = _nodes_of_cell(grid.n, extra)
    var = np.zeros(len(modes)) if variance is None else np.asarray(variance, np.float64)
    if var.ndim == 2:
        # (the pass's one-inner-product form takes one variance per node:
        # the grey and the across variance averaged over the channels)
        var = (var[:, 0] + (nch - 1) * var[:, 1]) / nch
    D = sigma_r + 2.0 * var
    mu = np.asarray(modes, dtype=np.float64)
    m = np.ones(len(mu)) if mass is None else np.asarray(mass, np.float64)
    rr, cc = np.divmod(node_rep, w)
    G = np.concatenate([-1.0 / D[:, None], 2.0 * mu / D[:, None],
                        (2.0 / sigma_s) * pixel_directions_at(h, w, rr, cc),
                        (np.log(m) + 0.5 * nch * np.log(sigma_r / D)
                         - (mu * mu).sum(1) / D - 2.0 / sigma_s)[:, None]], axis=1)
    G = G.astype(np.float32)
    S1 = np.ones((len(S), k + 1), np.float32)       # the last column sums the weights
    S1[:, :k] = S
    r, c = np.divmod(pixels, w)
    cell = grid.cell_of(r, c)
    order = np.argsort(cell, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(cell, minlength=grid.n))]
    r, c = r[order], c[order]
    # per pixel, in cell order: [|g|^2, g, direction, 1]
    g = guide.reshape(-1, nch)[pixels[order]].astype(np.float32)
    F = np.empty((g.shape[0], nch + 5), np.float32)
    F[:, 0] = (g * g).sum(1)
    F[:, 1:nch + 1] = g
    F[:, nch + 1:nch + 4] = pixel_directions_at(h, w, r, c)
    F[:, nch + 4] = 1.0
    num = np.empty((pixels.size, k + 1), np.float32)
    # (two threads measured no faster: the per-cell products are too small)
    for t in np.flatnonzero(np.diff(bounds)):
        lo, hi = bounds[t], bounds[t + 1]
        nodes = ranks[:, indices[indptr[t]:indptr[t + 1]]].ravel()
        if extra is not None:
            nodes = nodes[nodes >= 0]
        W = F[lo:hi] @ G[nodes].T                   # log weights, at most log(mass)
        np.maximum(W, np.float32(-80.0), out=W)     # no float32 subnormals
        np.exp(W, out=W)
        np.matmul(W, S1[nodes], out=num[lo:hi])
    den = num[:, k:]
    val = num[:, :k] / den
    # the pixel's own inertia: (1 + a)^-T, a = den
    stay = np.exp(-iterations * np.log1p(den))
    if start is not None:
        val += stay * (np.asarray(start, np.float32)[:, order].T - val)
    else:
        val -= stay * val
    out[order] = val
    return out


def _tap_offsets(n):
    """Offsets from a pixel's anchor cell of an ``n``-tap upsampling window."""
    lo = -(n // 2 - 1) if n > 1 else 0
    return tuple(range(lo, lo + n))


def _window_any(mask, offs):
    """For each upsampling anchor cell (rows -1 .. hc-1, every column):
    whether any cell of its window (rows clamped, columns wrapped) is set
    in ``mask`` ``(hc, wc, K)``; row ``a + 1`` is anchor row ``a``:
    ``(hc + 1, wc, K)``. Separable: the rows, then the columns."""
    hc = mask.shape[0]
    rows0 = np.arange(-1, hc)
    rows = np.zeros((hc + 1,) + mask.shape[1:], bool)
    for dy in offs:
        rows |= mask[np.clip(rows0 + dy, 0, hc - 1)]
    out = np.zeros_like(rows)
    for dx in offs:
        out |= np.roll(rows, -dx, axis=1)                  # column b holds column b + dx
    return out


def _straddles(above, below, offs):
    """For each upsampling anchor cell (rows -1 .. hc-1, every column):
    whether, for some layer, the window's cells have nodes on both sides of
    epsilon; and, per layer, whether they lie above it (meaningful where
    they do not straddle it). ``above``, ``below``: ``(hc, wc, K)``, whether
    some node of each cell lies above epsilon, and whether some lies at or
    below it. Row ``a + 1`` of the results is anchor row ``a``:
    ``(hc + 1, wc)`` and ``(hc + 1, wc, K)``."""
    any_above = _window_any(above, offs)
    any_below = _window_any(below, offs)
    return (any_above & any_below).any(axis=2), any_above & ~any_below


def _jbu_wide(Sc, gc, fg, y, y0, x, x0, hc, wc, inv_r, offs, resemble):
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


def propagate(guide, seeds, *, sigma_r=0.05, sigma_s=0.02, iterations=200,
              hold_seeds=True, work_height=None, progress=None, epsilon=None,
              nodes=DEFAULT_ENGINE, _binary=False):
    """Fast edit propagation (the default engine); same contract as
    :func:`propagate_exact`.

    Parameters
    ----------
    work_height : int, optional
        Rows of the grid the filter iterates on (see :func:`work_shape`);
        the default follows ``sigma_s``.
    progress : callable, optional
        ``progress(fraction)`` called during the iterations.
    epsilon : float, optional
        The threshold the caller will apply. Given, the last pass is taken
        at full resolution only where the nearest nodes lie on both sides
        of ``epsilon`` (see :func:`_fill_away_from_boundaries`); elsewhere a
        pixel's soft value is its cell's node's, on the same side.
    nodes : {'fine', 'fast'} or NodeModel
        How a work-grid cell stands for its pixels (:data:`NODE_MODELS`;
        default :data:`DEFAULT_ENGINE`): ``fine`` agrees better with the
        paper's filter at edges, ``fast`` takes about half its time. No
        effect where the grid is the probe's own.

    Notes
    -----
    All K selections are filtered together: the kernel (spatial times range
    weight) depends only on the probe, so it is built once as a sparse
    row-normalised matrix and each pass is one sparse-dense product.
    """
    guide = np.asarray(guide, dtype=np.float32)
    S0, single = _as_stack(seeds)
    _check(guide, S0, sigma_r, sigma_s, iterations)
    k, h, w = S0.shape
    hc, wc = work_shape(h, w, sigma_s, work_height)
    model = nodes if isinstance(nodes, NodeModel) else NODE_MODELS.get(nodes)
    if model is None:
        raise ValueError(f"unknown node model {nodes!r}; expected one of {', '.join(NODE_MODELS)}")
    if (hc, wc) == (h, w):
        gc = guide.reshape(h * w, -1).astype(np.float64)
        free, pinned = _pixel_holding(S0)
        variance = None
        extra = None
    else:
        grid = work_grid(h, w, hc, wc, reduced=REDUCED_GRID)
        rep = _representatives(S0, hc, wc, grid)[0]
        extra, node_rep, modes, variance, mass, free, pinned = cell_nodes(
            guide, S0, rep, hc, wc, sigma_r, max_nodes=model.max_nodes,
            mode_window=model.mode_window, grey_axis=model.grey_axis,
            texture_window=model.texture_window, grid=grid)
    # start from the seeds (each node: the mean over its pixels)
    S = pinned.copy()
    if not hold_seeds:
        free, pinned = None, None
    if variance is None:
        P, measure = work_operator(gc, hc, wc, sigma_r, sigma_s, with_measure=True)
    else:
        P, measure = work_operator(modes, hc, wc, sigma_r, sigma_s, variance, mass, extra,
                                   prune=model.prune, with_measure=True, grid=grid)
    own = (hc, wc) == (h, w)
    # sub-sampled: the last pass is taken at full resolution (_final_pass)
    on_grid = iterations if own else max(iterations - 1, 0)
    report = None if progress is None else (lambda f: progress(0.9 * f))
    S = _passes(P, S, free, pinned, on_grid, measure, progress=report)
    if own:
        out = S.T.reshape(k, h, w)
        if _binary:
            out = out > epsilon
    else:
        out, pixels = _fill_away_from_boundaries(S, extra, hc, wc, h, w, epsilon, _binary,
                                                 grid)
        if pixels.size:
            start = S0.reshape(k, -1)[:, pixels]
            vals = _final_pass(S, node_rep, modes, variance, mass, extra, guide, hc, wc,
                               sigma_r, sigma_s, pixels, iterations, start, grid)
            out.reshape(k, -1)[:, pixels] = (vals > epsilon).T if _binary else vals.T
        if hold_seeds:
            seeded = S0 != 0
            out[seeded] = (S0[seeded] > epsilon) if _binary else S0[seeded]
    if progress is not None:
        progress(1.0)
    return out[0] if single else out


def _fill_away_from_boundaries(S, extra, hc, wc, h, w, epsilon, binary, grid=None):
    """Where the last pass need not be taken at full resolution.

    Without ``epsilon``: nowhere (every pixel is evaluated). With it, a
    pixel whose nearest 2 x 2 cells (:data:`FINAL_PASS_WINDOW`, every node
    of each) all lie on one side of ``epsilon`` for every layer keeps that
    side, and as soft value its own cell's node's; the others are returned
    for :func:`_final_pass`. (The 4 x 4 cells around it select the same
    pixels, measured, at twice the cost.)

    On a reduced ``grid`` each cell of the regular ``hc x wc`` grid reads
    the cell that holds its centre (a pixel's own cell is always among
    those of its 2 x 2 regular cells: a reduced cell is at least as wide
    as a regular one).

    Returns the filled ``(K, H, W)`` output (bool if ``binary``) and the
    flat indices of the pixels still to evaluate.
    """
    k = S.shape[1]
    n = hc * wc if grid is None else grid.n
    dtype = bool if binary else np.float32
    if epsilon is None:
        return np.empty((k, h, w), dtype), np.arange(h * w)
    Sc = S[:n].astype(np.float32)
    above = Sc > epsilon
    below = ~above
    for x in ([] if extra is None else extra):
        has = np.flatnonzero(x >= 0)
        up = S[x[has]] > epsilon
        above[has] |= up
        below[has] |= ~up
    cells = Sc
    if grid is not None and not grid.regular:
        at = grid.of_regular_cell
        above, below = above[at], below[at]
    straddles, side = _straddles(above.reshape(hc, wc, k), below.reshape(hc, wc, k),
                                 FINAL_PASS_WINDOW)
    ay = np.floor((np.arange(h) + 0.5) * hc / h - 0.5).astype(np.int64) + 1
    ax = np.floor((np.arange(w) + 0.5) * wc / w - 0.5).astype(np.int64) % wc
    todo = straddles[ay][:, ax]
    if binary:
        out = np.ascontiguousarray(np.moveaxis(side[ay][:, ax], 2, 0))
    elif grid is None or grid.regular:
        cy, cx = np.arange(h) * hc // h, np.arange(w) * wc // w
        out = np.ascontiguousarray(np.moveaxis(cells.reshape(hc, wc, k)[cy][:, cx], 2, 0))
    else:
        own = grid.cell_of(np.arange(h)[:, None], np.arange(w)[None, :])
        out = np.ascontiguousarray(np.moveaxis(cells[own], 2, 0))
    return out, np.flatnonzero(todo)


def threshold(soft, epsilon=1e-4):
    """Binary selection ``S > epsilon`` (the paper uses 1e-4)."""
    return np.asarray(soft) > epsilon


def select(guide, seeds, *, sigma_r=0.05, sigma_s=0.02, iterations=200,
           epsilon=1e-4, engine=DEFAULT_ENGINE, hold_seeds=True, **kwargs):
    """Propagate and threshold in one call; ``engine`` is one of
    :data:`ENGINES`. Returns bool selections shaped like ``seeds``.

    The fast engine takes its full-resolution last pass only near the
    selections' boundaries (where the nearest nodes straddle ``epsilon``);
    the result is exactly ``propagate(..., epsilon=epsilon) > epsilon``
    (tested). ``fine`` is the fast engine with the ``fine`` node model
    (:data:`NODE_MODELS`).
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown selection engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine in NODE_MODELS:
        return propagate(guide, seeds, sigma_r=sigma_r, sigma_s=sigma_s, iterations=iterations,
                         hold_seeds=hold_seeds, epsilon=epsilon, nodes=engine, _binary=True,
                         **kwargs)
    soft = propagate_exact(guide, seeds, sigma_r=sigma_r, sigma_s=sigma_s,
                           iterations=iterations, hold_seeds=hold_seeds, **kwargs)
    return threshold(soft, epsilon)


def partition(selections, dtype=np.int64) -> np.ndarray:
    """The partition rule: layers in order, no pixel in two layers.

    Parameters
    ----------
    selections : (K, H, W) bool ndarray
        Binary selection of each layer, in document order.
    dtype : numpy dtype, optional
        Of the result (the panel's preview takes int16).

    Returns
    -------
    (H, W) ndarray of int
        Index of the first layer that selected the pixel, -1 where none did.
    """
    sel = np.asarray(selections, dtype=bool)
    owner = np.full(sel.shape[1:], -1, dtype=dtype)
    # the last layer first, so each earlier one overwrites it (an argmax over
    # the layer axis took 11 ms of a 100 ms stroke at 800x400)
    for k in range(sel.shape[0] - 1, -1, -1):
        np.copyto(owner, k, where=sel[k], casting="unsafe")
    return owner
