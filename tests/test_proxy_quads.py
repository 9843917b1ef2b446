"""The proxy mesh's compiled quads are the numpy writer's.

The truth is the per-attribute writer's ``proxy_faces`` (tests/reference_writer.py,
frozen: every 2 x 2 block found by numpy masks, wound by the normal against
the corners' mean), on random pixel sets of every small width (the u seam
wraps only from three columns on), in shuffled order, over random vertex
positions (so both windings occur), and on a plane through the origin's
neighbourhood.
"""

import numpy as np
import pytest

from envydepth_usd.proxy_quads import proxy_quads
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
