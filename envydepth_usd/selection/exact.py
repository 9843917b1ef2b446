"""The paper's filter as written (section 4.1), and the contract both
engines share.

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
  in :mod:`envydepth_usd.vpl`; the guide is the unweighted radiance, since
  the cosine ramp would itself look like an edge toward the poles.

:func:`propagate_exact` builds the full N x N kernel, so it is only for small
maps: it is the reference the tests compare the sub-sampled engine
(:mod:`.engine`) with.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas

from ..latlong import pixel_directions, row_solid_angles
from . import kernels
from .passes import pixel_holding, run_parts, workers

__all__ = ["range_guide", "propagate_exact", "as_stack", "check_inputs", "EXACT_MAX_PIXELS"]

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
    # float32 pixels, float64 sums: quick on 8 Mpx probes, exact enough for delta
    row_sums = rgb.sum(axis=(1, 2), dtype=np.float64)
    mean_y = float(np.dot(row_sums, wts) / (3.0 * wts.sum() * w))
    delta = np.float32(max(1e-3 * max(mean_y, 0.0), 1e-12))
    out = np.maximum(rgb, 0.0)
    out += delta
    return np.log10(out, out=out)


def as_stack(seeds, dtype=np.float32):
    """``seeds`` as a ``(K, H, W)`` stack of ``dtype``, and whether it was a
    single ``(H, W)`` map."""
    s = np.asarray(seeds, dtype=dtype)
    single = s.ndim == 2
    return (s[None] if single else s), single


def check_inputs(guide, seeds, sigma_r, sigma_s, iterations):
    """Raise ``ValueError`` unless the arguments make a filter: a ``(H, W, C)``
    guide, ``(K, H, W)`` seeds of its size, positive bandwidths and a
    non-negative number of passes."""
    if guide.ndim != 3 or guide.shape[2] < 1:
        raise ValueError(f"guide must be (H, W, C), got shape {guide.shape}")
    if seeds.shape[1:] != guide.shape[:2]:
        raise ValueError(f"seeds shape {seeds.shape[1:]} does not match guide {guide.shape[:2]}")
    if not (sigma_r > 0 and sigma_s > 0):
        raise ValueError(f"sigma_r and sigma_s must be > 0, got {sigma_r}, {sigma_s}")
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")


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
    S0, single = as_stack(seeds, np.float64)
    check_inputs(guide, S0, sigma_r, sigma_s, iterations)
    k, h, w = S0.shape
    n = h * w
    if n > EXACT_MAX_PIXELS:
        raise ValueError(f"the exact engine is for small maps (at most {EXACT_MAX_PIXELS} "
                         f"pixels); got {w}x{h}. Use the sub-sampled engine (fine or fast) or downsample.")
    g = np.ascontiguousarray(guide.reshape(n, -1))
    d = pixel_directions(h, w).reshape(n, 3).astype(np.float64)
    z = filter_kernel(d, g, sigma_r, sigma_s)
    # The kernel is symmetric and only its lower triangle is computed: a
    # row's sum is its part of the triangle plus its column's below.
    row_sums = z.sum(axis=1) + z.sum(axis=0) - np.diagonal(z)
    S = S0.reshape(k, n).T.copy()
    free, pinned = pixel_holding(S0) if hold_seeds else (None, None)
    S = symmetric_passes(z, row_sums, S, free, pinned, iterations)
    out = S.T.reshape(k, h, w)
    return out[0] if single else out


def filter_kernel(d, g, sigma_r, sigma_s):
    """The lower triangle of eq. 8's kernel between all pixels (N, N), zero
    above the diagonal, for unit directions ``d`` (N, 3) and guide values
    ``g`` (N, C); the rows split over two threads with equal work."""
    n = len(d)
    z = np.zeros((n, n))                    # the upper half is never touched
    parts = workers()
    # Row i holds i + 1 entries: equal work ends part k at n * sqrt(k / parts).
    cuts = [0] + [int(round(n * np.sqrt(k / parts))) for k in range(1, parts)] + [n]
    run_parts(kernels.filter_kernel_lower, list(zip(cuts[:-1], cuts[1:])), d, g,
              1.0 / sigma_s, 1.0 / sigma_r, z)
    return z


def symmetric_passes(z, row_sums, S, free, pinned, iterations):
    """``iterations`` passes of ``S <- free * (z @ S) / row_sums + pinned``
    for a symmetric ``z`` (N, N) of which only the lower triangle is read:
    eq. 7 with its normalisation after the sum, as the paper writes it.

    The passes are memory-bound (``z`` is 537 MB at 64x128), so each product
    is BLAS's symmetric matrix-vector product, which reads one triangle of
    ``z``: a third of the time of the general product ``z @ S`` for two
    selections, and the same sums up to rounding.
    """
    zf = z.T        # Fortran-ordered, no copy; symv reads its upper triangle, z's lower
    out = np.empty_like(S)
    for _ in range(iterations):
        for j in range(S.shape[1]):
            out[:, j] = blas.dsymv(1.0, zf, S[:, j])
        out /= row_sums[:, None]
        if free is not None:
            out *= free
            out += pinned
        S, out = out, S
    return S
