"""The dome's invented background: continuous at the hole's border, close
to a known background."""

import numpy as np
import pytest

from envydepth_usd.emissive.fill import METHODS, fill_dome
from envydepth_usd.latlong import grid_neighbours, pixel_directions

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


def test_rows_keep_a_sky_that_changes_with_elevation_only():
    """A sky of any elevation profile: along rows the fill is exact, the
    harmonic seam along the hole's top and bottom bends it a little."""
    d = pixel_directions(H, W)
    el = np.arcsin(d[..., 1])
    sky = np.stack([np.exp(-3 * np.abs(el)), 0.5 + np.sqrt(np.abs(el)), 1 + 0 * el], -1)
    hole = np.zeros((H, W), bool)
    hole[8:32, 20:60] = True                     # a facade from the horizon up
    errs = {m: np.abs(fill_dome(sky, hole, m) - sky)[hole].mean() for m in METHODS}
    # the inside, away from the seam band (4 pixels here), is the sky itself
    inner = np.zeros_like(hole)
    inner[13:27, 25:55] = True
    assert np.abs(fill_dome(sky, hole, "rows") - sky)[inner].max() < 0.05
    assert errs["rows"] < 0.5 * min(errs["harmonic"], errs["pullpush"])


@pytest.mark.parametrize("method", METHODS)
def test_a_blurred_edge_not_read_does_not_tint_the_fill(method):
    """The unowned ring of a surface's blurred edge (bright here) around the
    hole: read, it tints the fill; left out (``known``), the fill is the
    sky's."""
    sky = smooth_sky()
    hole = np.zeros((H, W), bool)
    hole[20:50, 30:60] = True
    ring = np.zeros_like(hole)
    ring[18:52, 28:62] = True
    ring &= ~hole
    edged = sky.copy()
    edged[ring] = 20.0
    tinted = fill_dome(edged, hole, method, margin=0)
    clean = fill_dome(edged, hole, method, margin=0, known=~ring & ~hole)
    np.testing.assert_array_equal(clean[ring], edged[ring].astype(np.float32))   # kept
    assert np.abs(clean - sky)[hole].max() < 0.25
    assert np.abs(tinted - sky)[hole].max() > 2.0
    # a margin of two pixels does the same without knowing the ring
    grown = fill_dome(edged, hole, method, margin=2)
    assert np.abs(grown - sky)[hole].max() < 0.25


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown fill method"):
        fill_dome(smooth_sky(), np.zeros((H, W), bool), "telepathy")


def test_the_multiresolution_harmonic_fill_is_close_to_the_exact_solve(monkeypatch):
    """A hole above :data:`DIRECT_MAX` pixels is filled at half resolution
    with its border band solved again: within a per cent of the exact
    solve on average (a few at most, here where the coarse level is 32 rows),
    and exactly harmonic (each pixel its neighbours' mean) next to the
    border."""
    from envydepth_usd.emissive import fill

    d = pixel_directions(H, W)
    sky = np.stack([1 + 0.5 * d[..., 1] + 0.2 * np.sin(6 * d[..., 0]), 1 + 0.2 * d[..., 2],
                    0.7 + 0.1 * d[..., 0]], -1)
    hole = np.zeros((H, W), bool)
    hole[10:50, 20:70] = True
    hole[40:64, :] = True
    exact = fill.harmonic(sky, hole)                       # 4400 px: direct
    monkeypatch.setattr(fill, "DIRECT_MAX", 2000)          # one level down
    multi = fill.harmonic(sky, hole)
    err = np.abs(multi - exact)[hole]
    assert err.mean() < 0.01 * exact[hole].mean() and err.max() < 0.03 * exact[hole].max()
    assert err.max() > 0                                   # it did go down a level
    band = fill.seam_band(hole, 1)
    r, c = np.nonzero(band)
    mean = sum(multi[rr, cc] for rr, cc in grid_neighbours(r, c, H, W)) / 4
    np.testing.assert_allclose(multi[r, c], mean, atol=1e-9)


def test_the_band_matches_the_feature_transform():
    """The compiled band against the feature transform of the padded hole
    it replaced (tests/reference_emissive.py): blocky and scattered holes,
    at the seam and the poles, widths 1 to 9."""
    from reference_emissive import reference_seam_band

    from envydepth_usd.emissive.fill import seam_band

    rng = np.random.default_rng(3)
    for trial in range(120):
        h, w = int(rng.integers(12, 48)), int(rng.integers(12, 96))
        if trial % 2:
            blocks = rng.random((6, 6)) < 0.6
            hole = blocks[np.arange(h) * 6 // h][:, np.arange(w) * 6 // w]
        else:
            hole = rng.random((h, w)) < rng.uniform(0.7, 1.0)
        width = int(rng.integers(1, 10))
        np.testing.assert_array_equal(seam_band(hole, width), reference_seam_band(hole, width),
                                      err_msg=f"trial {trial}")


@pytest.mark.parametrize("shape", [(128, 256), (101, 203)])
def test_the_harmonic_fill_matches_the_reference(monkeypatch, shape):
    """The compiled pull, push and band against the whole-image numpy steps
    they replaced (tests/reference_emissive.py), bit for bit through three
    levels (even and odd sizes: the pull's repeated row and wrapped
    column), the distant pixels given as ``known``."""
    from reference_emissive import reference_fill_dome

    from envydepth_usd.emissive import fill

    h, w = shape
    rng = np.random.default_rng(h)
    sky = (rng.random((h, w, 3)) * np.linspace(0.5, 2.0, w)[None, :, None]).astype(np.float32)
    rr, cc = np.mgrid[0:h, 0:w]
    hole = (rr > 0.6 * h) | ((cc > 0.3 * w) & (cc < 0.5 * w) & (rr > 0.2 * h))
    hole |= (cc > 0.9 * w) & (rr < 0.4 * h)                  # across the seam
    known = ~hole & (rng.random((h, w)) > 0.01)
    monkeypatch.setattr(fill, "DIRECT_MAX", 1000)           # three levels down
    import reference_emissive
    monkeypatch.setattr(reference_emissive, "DIRECT_MAX", 1000)
    got = fill.fill_dome(sky, hole, known=known)
    want = reference_fill_dome(sky, hole, known=known)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
