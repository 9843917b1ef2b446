"""The selection engine: edit propagation on a sub-sampled grid, its last
pass at the probe's pixels, and the partition into layers.

:func:`propagate` runs the paper's filter (:mod:`.exact`) on a work grid
whose pitch is two thirds of the spatial standard deviation, with fewer
cells toward the poles (a reduced grid, :mod:`.workgrid`; point
sub-sampling, as in Banterle et al. 2012's subsampled bilateral filter, so
no blended "bridge" pixels appear across edges). Each cell stands for its
pixels through up to four nodes (:mod:`.nodes`), held per layer in
proportion to its seeded pixels; the kernel, truncated at three standard
deviations, is one sparse matrix shared by every layer (:mod:`.operator`)
and its passes are evaluated in a Krylov space (:mod:`.passes`: the same
result in about a third of the sparse products). The last pass is taken at
the probe's own pixels near the selections' boundaries, each blending the
nodes with the filter's own weights (:mod:`.final_pass`), and the
full-resolution seeds are held.

:func:`select` thresholds (``S > epsilon``) and picks the engine:
:data:`ENGINES` are the two node models of :data:`.nodes.NODE_MODELS`
(``fine``, the default, and ``fast``, about half its time) and ``exact``
(:func:`.exact.propagate_exact`, small maps only). :func:`partition` gives
each pixel to the first layer that selected it.
"""

from __future__ import annotations

import numpy as np

from ..defaults import DEFAULT_ENGINE, ENGINES
from .exact import as_stack, check_inputs, propagate_exact
from .final_pass import fill_away_from_boundaries, final_pass
from .nodes import NODE_MODELS, NodeModel, cell_nodes, representatives
from .operator import work_operator
from .passes import pixel_holding, run_passes
from .workgrid import work_grid

__all__ = ["propagate", "select", "threshold", "partition", "work_shape", "ENGINES",
           "DEFAULT_ENGINE", "PITCH_RATIO", "REDUCED_GRID"]

# ENGINES and DEFAULT_ENGINE live in ..defaults (the CLI's help names them
# without importing the engine)

#: The work grid's pitch is the spatial standard deviation divided by this.
PITCH_RATIO = 1.5

#: The sub-sampled engine's cells: fewer toward the poles (a reduced grid,
#: :mod:`.workgrid`), so a polar cell has about the equator's
#: neighbours instead of up to six times as many.
REDUCED_GRID = True


def work_shape(height: int, width: int, sigma_s: float, work_height: int | None = None):
    """Grid the sub-sampled engine iterates on: pitch the spatial standard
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


def propagate(guide, seeds, *, sigma_r=0.05, sigma_s=0.02, iterations=200,
              hold_seeds=True, work_height=None, progress=None, epsilon=None,
              nodes=DEFAULT_ENGINE, binary=False):
    """Edit propagation on the sub-sampled grid (the default engine); same contract as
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
        of ``epsilon`` (see :func:`.final_pass.fill_away_from_boundaries`); elsewhere a
        pixel's soft value is its cell's node's, on the same side.
    nodes : {'fine', 'fast'} or NodeModel
        How a work-grid cell stands for its pixels (:data:`NODE_MODELS`;
        default :data:`DEFAULT_ENGINE`): ``fine`` agrees better with the
        paper's filter at edges, ``fast`` takes about half its time. No
        effect where the grid is the probe's own.
    binary : bool
        Return the binary selections ``S > epsilon`` (bool; needs
        ``epsilon``) instead of the soft ones: away from the boundaries a
        pixel's side is its cell's nodes' side, so only the pixels near them
        take the last pass (:func:`select` with a node model).

    Notes
    -----
    All K selections are filtered together: the kernel (spatial times range
    weight) depends only on the probe, so it is built once as a sparse
    row-normalised matrix and each pass is one sparse-dense product.
    """
    guide = np.asarray(guide, dtype=np.float32)
    S0, single = as_stack(seeds)
    check_inputs(guide, S0, sigma_r, sigma_s, iterations)
    if binary and epsilon is None:
        raise ValueError("binary selections need the threshold epsilon")
    k, h, w = S0.shape
    hc, wc = work_shape(h, w, sigma_s, work_height)
    model = nodes if isinstance(nodes, NodeModel) else NODE_MODELS.get(nodes)
    if model is None:
        raise ValueError(f"unknown node model {nodes!r}; expected one of {', '.join(NODE_MODELS)}")
    if (hc, wc) == (h, w):
        gc = guide.reshape(h * w, -1).astype(np.float64)
        free, pinned = pixel_holding(S0)
        variance = None
        extra = None
    else:
        grid = work_grid(h, w, hc, wc, reduced=REDUCED_GRID)
        rep = representatives(S0, hc, wc, grid)[0]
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
    # sub-sampled: the last pass is taken at full resolution (final_pass)
    on_grid = iterations if own else max(iterations - 1, 0)
    report = None if progress is None else (lambda f: progress(0.9 * f))
    S = run_passes(P, S, free, pinned, on_grid, measure, progress=report)
    if own:
        out = S.T.reshape(k, h, w)
        if binary:
            out = out > epsilon
    else:
        out, pixels = fill_away_from_boundaries(S, extra, hc, wc, h, w, epsilon, binary,
                                                 grid)
        if pixels.size:
            start = S0.reshape(k, -1)[:, pixels]
            vals = final_pass(S, node_rep, modes, variance, mass, extra, guide, hc, wc,
                               sigma_r, sigma_s, pixels, iterations, start, grid)
            out.reshape(k, -1)[:, pixels] = (vals > epsilon).T if binary else vals.T
        if hold_seeds:
            seeded = S0 != 0
            out[seeded] = (S0[seeded] > epsilon) if binary else S0[seeded]
    if progress is not None:
        progress(1.0)
    return out[0] if single else out


def threshold(soft, epsilon=1e-4):
    """Binary selection ``S > epsilon`` (the paper uses 1e-4)."""
    return np.asarray(soft) > epsilon


def select(guide, seeds, *, sigma_r=0.05, sigma_s=0.02, iterations=200,
           epsilon=1e-4, engine=DEFAULT_ENGINE, hold_seeds=True, **kwargs):
    """Propagate and threshold in one call; ``engine`` is one of
    :data:`ENGINES`. Returns bool selections shaped like ``seeds``.

    The sub-sampled engine takes its full-resolution last pass only near the
    selections' boundaries (where the nearest nodes straddle ``epsilon``);
    the result is exactly ``propagate(..., epsilon=epsilon) > epsilon``
    (tested). ``fine`` and ``fast`` are the sub-sampled engine with that
    node model (:data:`.nodes.NODE_MODELS`).
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown selection engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine in NODE_MODELS:
        return propagate(guide, seeds, sigma_r=sigma_r, sigma_s=sigma_s, iterations=iterations,
                         hold_seeds=hold_seeds, epsilon=epsilon, nodes=engine, binary=True,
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
