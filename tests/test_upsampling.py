"""The session's kept upsampling weights against the plain joint bilateral
upsampling (``reference_selection.jbu``)."""

import numpy as np
import pytest

from envydepth_usd import selection as sel
import reference_selection as refsel
from envydepth_usd.selection import upsampling as up


def _case(rad, hc, wc, layers, seed):
    """A preview guide, its work grid's samples and soft selections with
    fronts crossing epsilon (a smooth field per layer, shifted)."""
    rng = np.random.default_rng(seed)
    guide = sel.range_guide(rad)
    h, w = guide.shape[:2]
    rows = ((np.arange(hc) + 0.5) * h / hc).astype(int)
    cols = ((np.arange(wc) + 0.5) * w / wc).astype(int)
    gc = guide[rows][:, cols].reshape(hc * wc, -1).astype(np.float64)
    yy, xx = np.mgrid[0:hc, 0:wc]
    S = np.stack([np.cos(2 * np.pi * (xx / wc + rng.random())) * np.sin(np.pi * yy / hc)
                  - rng.uniform(0.0, 0.5) for _ in range(layers)], -1).reshape(-1, layers)
    return guide, gc, S


@pytest.fixture
def interior_guide(interior_exr):
    from skimage.transform import resize

    from envydepth_usd.probe import read_probe
    rad = np.asarray(read_probe(interior_exr).radiance)
    return resize(rad, (150, 300), order=1, anti_aliasing=True).astype(np.float32)


def test_binary_upsampling_is_jbu_bit_for_bit(interior_guide):
    hc, wc = 12, 24
    guide, gc, S = _case(interior_guide, hc, wc, 3, 0)
    taps = up.upsampling_taps(gc, guide, hc, wc, 0.05)
    assert taps.lost.any() and (~taps.lost).any()           # both windows exercised
    ref = refsel.jbu(S, gc, guide, hc, wc, 0.05, epsilon=1e-4, binary=True)
    out = up.upsample_binary(taps, S, 1e-4)
    assert 0 < ref.sum() < ref.size
    np.testing.assert_array_equal(out, ref)
    # and against the soft upsampling thresholded, which blends every pixel
    soft = refsel.jbu(S, gc, guide, hc, wc, 0.05)
    np.testing.assert_array_equal(out, soft > 1e-4)


def test_refreshed_weights_equal_fresh_ones(interior_guide):
    hc, wc = 12, 24
    guide, gc, S = _case(interior_guide, hc, wc, 2, 1)
    taps = up.upsampling_taps(gc, guide, hc, wc, 0.05)
    moved = np.array([0, 5 * wc + 23, 11 * wc + 7])          # a pole, the seam, the other pole
    gc2 = gc.copy()
    gc2[moved] = guide[[3, 80, 149], [10, 299, 90]]
    up.refresh_taps(taps, gc2, guide, moved)
    fresh = up.upsampling_taps(gc2, guide, hc, wc, 0.05)
    np.testing.assert_array_equal(taps.narrow, fresh.narrow)
    np.testing.assert_array_equal(taps.lost, fresh.lost)
    np.testing.assert_array_equal(taps.wide[taps.lost], fresh.wide[fresh.lost])
    np.testing.assert_array_equal(up.upsample_binary(taps, S, 1e-4),
                                  refsel.jbu(S, gc2, guide, hc, wc, 0.05, epsilon=1e-4, binary=True))


def test_a_selection_on_one_side_of_epsilon_needs_no_blend():
    guide = np.random.default_rng(2).random((40, 80, 3)).astype(np.float32)
    gc = guide[::5, ::5].reshape(-1, 3).astype(np.float64)
    taps = up.upsampling_taps(gc, guide, 8, 16, 0.05)
    S = np.stack([np.full(128, 0.5), np.full(128, -0.5)], -1)
    out = up.upsample_binary(taps, S, 1e-4)
    assert out[0].all() and not out[1].any()
