"""The stage's compiled loops are the numpy writer's: the proxy quads, the VPL
widths and the extents.

The truth is the per-attribute writer's ``proxy_faces`` (tests/reference_writer.py,
frozen: every 2 x 2 block found by numpy masks, wound by the normal against
the corners' mean), on random pixel sets of every small width (the u seam
wraps only from three columns on), in shuffled order, over random vertex
positions (so both windings occur), and on a plane through the origin's
neighbourhood. The widths and extents against numpy's formulas, to the bit, with the
edge cases (the origin, infinities, NaN, zeros of either sign).
"""

import numpy as np
import pytest

from envydepth_usd import stage_kernels
from envydepth_usd.stage_kernels import proxy_quads
from envydepth_usd.usd.geometry import proxy_faces

import reference_writer as ref


def _pixels(mask, rng):
    rows, cols = np.nonzero(mask)
    order = rng.permutation(len(rows))
    return np.stack([rows[order], cols[order]], axis=1)


@pytest.mark.parametrize("shape", [(7, 9), (6, 3), (5, 2), (4, 1), (1, 6), (2, 5), (40, 64)])
@pytest.mark.parametrize("density", [0.3, 0.8, 1.0])
def test_the_quads_are_the_reference_writers(shape, density):
    rng = np.random.default_rng(shape[0] * 100 + shape[1] + int(density * 10))
    mask = rng.random(shape) < density
    mask[0, 0] = True
    pixels = _pixels(mask, rng)
    positions = rng.normal(size=(len(pixels), 3))
    got = proxy_faces(pixels, positions, shape)
    want = ref.proxy_faces(pixels, positions, shape)
    assert got.dtype == np.int32 and got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(proxy_quads(pixels, positions, shape), want)


def test_a_large_band_in_several_chunks_is_the_reference_writers():
    # more quads than one chunk of the winding's dot products; rows 3.. only
    rng = np.random.default_rng(7)
    shape = (300, 400)
    mask = np.zeros(shape, bool)
    mask[3:260] = rng.random((257, 400)) < 0.97
    pixels = _pixels(mask, rng)
    # a wavy surface around the probe: quads facing both ways
    positions = rng.normal(size=(len(pixels), 3)) * 0.01 + np.array([0.0, -1.5, 0.0])
    got = proxy_faces(pixels, positions, shape)
    want = ref.proxy_faces(pixels, positions, shape)
    assert len(want) > 1 << 15
    # both windings: a quad kept as found starts at its block's top-left pixel
    kept = (pixels[got[:, 0], 0] <= pixels[got[:, 2], 0]).sum()
    assert 0 < kept < len(got)
    np.testing.assert_array_equal(got, want)


def test_no_pixels_and_no_blocks_give_no_quads():
    assert proxy_faces(np.zeros((0, 2), np.int64), np.zeros((0, 3)), (4, 8)).shape == (0, 4)
    diagonal = np.array([[0, 0], [1, 1], [2, 2]])
    assert proxy_faces(diagonal, np.ones((3, 3)), (4, 8)).shape == (0, 4)


def _numpy_widths(positions, normals, solid_angle):
    """The VPL widths as the numpy writer computed them."""
    x, y, z = positions[:, 0], positions[:, 1], positions[:, 2]
    d = np.sqrt(x * x + y * y + z * z)
    with np.errstate(all="ignore"):
        cos = np.nan_to_num(-np.einsum("ij,ij->i", normals, positions) / d, nan=0.0)
        return np.sqrt(4.0 * (solid_angle * d * d / np.maximum(cos, 1e-6)) / np.pi)


def test_vpl_widths_are_numpys_to_the_bit():
    rng = np.random.default_rng(3)
    n = 5000
    p = rng.normal(size=(n, 3)) * rng.uniform(0.1, 30.0, (n, 1))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    sa = rng.uniform(0.0, 1e-4, n)
    # the origin (0 / 0), a grazing normal, a huge point (infinite cos), NaN
    p[0] = 0.0
    nrm[1] = np.cross(p[1], [0.0, 0.0, 1.0]) / np.linalg.norm(np.cross(p[1], [0.0, 0.0, 1.0]))
    p[2], nrm[2] = [1e-310, 0.0, 0.0], [-1e300, 0.0, 0.0]      # d = 0: cos = +inf
    p[3, 1] = np.nan
    want = _numpy_widths(p, nrm, sa)
    with np.errstate(all="ignore"):
        got = stage_kernels.vpl_widths(p, np.einsum("ij,ij->i", nrm, p), sa)
    assert got.tobytes() == want.tobytes()
    assert np.isnan(got[3]) and np.isfinite(got[4:]).all()


@pytest.mark.parametrize("case", ["random", "zeros", "nan"])
def test_padded_bounds_are_numpys(case):
    rng = np.random.default_rng(5)
    p = rng.normal(size=(1000, 3))
    pad = rng.uniform(0.0, 0.1, 1000)
    if case == "zeros":                 # zeros of both signs at the extremes
        p[:, 1] = np.abs(p[:, 1])
        p[10, 1], p[11, 1] = 0.0, -0.0
        p[:, 2] = -np.abs(p[:, 2])
        p[12, 2] = -0.0
    if case == "nan":
        p[7, 0] = np.nan
    for r in (None, pad):
        lo, hi = stage_kernels.padded_bounds(p, r)
        want_lo = [(p[:, k] if r is None else p[:, k] - r).min() for k in range(3)]
        want_hi = [(p[:, k] if r is None else p[:, k] + r).max() for k in range(3)]
        np.testing.assert_array_equal(np.signbit(lo), np.signbit(want_lo))
        np.testing.assert_array_equal(lo, want_lo)
        np.testing.assert_array_equal(hi, want_hi)
        np.testing.assert_array_equal(np.signbit(hi), np.signbit(want_hi))
