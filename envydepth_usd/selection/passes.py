"""The filter's passes on the work grid: ``S <- free * (P @ S) + pinned``.

:func:`iterate` runs them as written; :func:`run_passes` gives the same
result in about a third of the sparse products, in a Krylov space (Lanczos's
method on the self-adjoint operator of :func:`.operator.work_operator`).
A large sparse product is split into two row blocks, one on this thread and
one on the pass pool (:func:`run_parts` serves the operator's compiled
loops the same way): scipy's product and the kernels release the GIL.

The pool is one worker thread, made on first use and shut down at exit
(:func:`shutdown_pool`).
"""

from __future__ import annotations

import atexit
import concurrent.futures
import os
import threading

import numpy as np
import scipy.sparse as sp

from . import kernels

__all__ = ["iterate", "product", "row_blocks", "run_passes", "lanczos_sum", "pixel_holding",
           "run_parts", "workers", "shutdown_pool", "KRYLOV_MIN_PASSES", "KRYLOV_TOL", "KRYLOV_CHECK",
           "THREADED_NNZ"]


def iterate(P, S, free, pinned, iterations, progress=None):
    """``iterations`` passes of ``S <- free * (P @ S) + pinned``.

    ``free`` is the share of each node not held at a seed and ``pinned`` the
    held share's value: 0 and the seed on a seeded pixel, 1 and 0 on an
    unseeded one, and the fractions in between on a work-grid cell that a
    stroke covers in part (see :func:`.nodes.cell_nodes`). ``free=None``: no
    holding. ``progress(fraction)`` is called every twentieth of the way.
    """
    step = max(1, iterations // 20)
    blocks = row_blocks(P)
    for i in range(iterations):
        S = product(P, S, blocks)
        if free is not None:
            S *= free
            S += pinned
        if progress is not None and ((i + 1) % step == 0 or i + 1 == iterations):
            progress((i + 1) / iterations)
    return S


#: From this many passes on, :func:`run_passes` uses its Krylov method.
KRYLOV_MIN_PASSES = 40
#: The Krylov method stops when its estimate of the result moved by less
#: than this (absolute, per node, times the layer's largest seed) over the
#: last KRYLOV_CHECK steps; the threshold it serves is 1e-4.
KRYLOV_TOL = 1e-9
KRYLOV_CHECK = 4


def run_passes(P, S, free, pinned, passes, measure=None, progress=None):
    """The result of ``passes`` passes of :func:`iterate` from ``S =
    pinned``, in far fewer sparse products when ``measure`` is given.

    After n passes from the seeds, ``S_n = sum_{j<=n} A^j p`` with ``A =
    diag(free) P`` and ``p = pinned``: a fixed polynomial of ``A`` applied
    to ``p``. ``measure`` (from :func:`.operator.work_operator`) makes ``P``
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
        return iterate(P, S, free, pinned, passes, progress=progress)
    pinned = np.asarray(pinned, dtype=np.float64)
    free = np.asarray(free, dtype=np.float64)
    k = pinned.shape[1]
    with np.errstate(divide="ignore"):
        G = np.where(free > 0, np.asarray(measure, dtype=np.float64)[:, None] / free, 0.0)
    blocks = row_blocks(P)
    q = free * product(P, pinned, blocks)                 # A p: zero on the held nodes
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
        w = free * product(P, v, blocks)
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
            c[:, todo] = lanczos_sum(np.array(alpha)[:, todo], np.array(beta[:-1])[:, todo],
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


def lanczos_sum(alpha, beta, passes):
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


#: Non-zeros from which a product is split over two threads.
THREADED_NNZ = 400_000


def product(P, S, blocks=None):
    """``P @ S``; a large sparse ``P`` is split into row blocks run on two
    threads (each row's arithmetic is unchanged, so the result is
    identical). ``blocks``: ``P``'s :func:`row_blocks`, where the caller
    cut them once for many products (:func:`iterate`, :func:`run_passes`);
    None: cut here."""
    if blocks is None:
        blocks = row_blocks(P)
    if not blocks:
        return P @ S
    out = np.empty((P.shape[0],) + S.shape[1:], dtype=np.result_type(P.dtype, S.dtype))
    jobs = [_pool().submit(_block_product, b, lo, hi, S, out) for b, lo, hi in blocks[1:]]
    _block_product(*blocks[0], S, out)
    for j in jobs:
        j.result()
    return out


def row_blocks(P):
    """``P``'s rows in two blocks of about equal non-zeros, ``[(block, lo,
    hi), ...]``, or none where a product is not worth splitting (a dense or
    small ``P``, or one core)."""
    if not sp.issparse(P) or P.nnz < THREADED_NNZ or workers() < 2:
        return []
    P = P.tocsr()
    cut = int(np.searchsorted(P.indptr, P.nnz // 2))
    return [(_rows(P, 0, cut), 0, cut), (_rows(P, cut, P.shape[0]), cut, P.shape[0])]


def _rows(P, lo, hi):
    """Rows ``lo:hi`` of a CSR matrix, a CSR matrix of their own (scipy keeps
    a view of its arrays where the block is at least half of them, and
    copies the rest)."""
    a, b = int(P.indptr[lo]), int(P.indptr[hi])
    return sp.csr_matrix((P.data[a:b], P.indices[a:b],
                          P.indptr[lo:hi + 1] - P.indptr.dtype.type(a)),
                         shape=(hi - lo, P.shape[1]), copy=False)


def _block_product(block, lo, hi, S, out):
    out[lo:hi] = block @ S


def pixel_holding(S0):
    """``free`` and ``pinned`` of :func:`iterate` for seeds ``(K, H, W)``
    held pixel by pixel: ``(N, K)`` each."""
    flat = S0.reshape(S0.shape[0], -1).T.astype(np.float64)
    return (flat == 0).astype(np.float64), flat


def workers():
    """Threads a pass or a compiled loop is split over: two where there are
    two cores (the pool's one worker and the caller)."""
    return min(2, os.cpu_count() or 1)


def run_parts(kernel, parts, *args):
    """``kernel(lo, hi, *args)`` for each row range of ``parts``, the first
    on this thread and the others on the pass pool (the kernels release the
    GIL and write disjoint rows)."""
    jobs = [_pool().submit(kernel, lo, hi, *args) for lo, hi in parts[1:]]
    kernel(*parts[0], *args)
    for j in jobs:
        j.result()


_POOL = None
_POOL_LOCK = threading.Lock()


def _pool():
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="envydepth-pass")
        return _POOL


@atexit.register
def shutdown_pool():
    """Shut the pass pool's thread down (at exit, or by a host that unloads
    the engine); a later pass makes a new one."""
    global _POOL
    with _POOL_LOCK:
        pool, _POOL = _POOL, None
    if pool is not None:
        pool.shutdown(wait=True)
