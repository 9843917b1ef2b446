"""The dome's invented background: continuous at the hole's border, close
to a known background."""

import numpy as np
import pytest

from envydepth_usd.emissive.fill import METHODS, fill_dome
from envydepth_usd.latlong import pixel_directions

H, W = 64, 128


def smooth_sky():
    d = pixel_directions(H, W)
    return np.stack([1.0 + 0.5 * d[..., 1] + 0.3 * d[..., 0], 1.2 + 0.2 * d[..., 2],
                     np.full((H, W), 0.7)], -1)


def border_pairs(hole):
    """(hole pixel, known 4-neighbour) index pairs, across the seam."""
    out = []
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        nb = np.roll(hole, (-dr, -dc), axis=(0, 1))
        r, c = np.nonzero(hole & ~nb)
        rr, cc = r + dr, (c + dc) % W
        ok = (rr >= 0) & (rr < H)
        out.append((r[ok], c[ok], rr[ok], cc[ok]))
    return [np.concatenate(x) for x in zip(*out)]


def step(img):
    """The largest difference between 4-neighbours of an image."""
    return max(np.abs(np.diff(img, axis=0)).max(), np.abs(np.diff(img, axis=1)).max())


@pytest.mark.parametrize("method", METHODS)
def test_fill_is_continuous_and_close_on_a_smooth_sky(method):
    sky = smooth_sky()
    hole = np.zeros((H, W), bool)
    hole[20:50, 100:128] = True                  # across the seam
    hole[20:50, 0:20] = True
    hole[56:64, :] = True                        # the south pole cap
    given = sky.copy()
    given[hole] = 1e3                            # whatever is there is ignored
    out = fill_dome(given, hole, method)
    np.testing.assert_array_equal(out[~hole], sky[~hole].astype(np.float32))
    r, c, rr, cc = border_pairs(hole)
    jump = np.abs(out[r, c] - out[rr, cc]).max()
    assert jump <= 3 * step(sky)
    assert np.abs(out[hole] - sky[hole]).max() < 0.25
