"""Ray/primitive intersection against closed forms."""

import numpy as np
import pytest

from envydepth_usd import primitives as prim
from envydepth_usd.errors import InputError
from envydepth_usd.latlong import pixel_directions


def test_horizontal_plane_hits_and_normals():
    d = pixel_directions(16, 32).reshape(-1, 3)
    h = prim.intersect_horizontal_plane(d, -1.5)
    down = d[:, 1] < -1e-3
    np.testing.assert_allclose((d[down] * h.t[down, None])[:, 1], -1.5)
    assert np.isnan(h.t[d[:, 1] > 0]).all()
    assert (h.normals[:, 1] == 1).all()
    c = prim.intersect_horizontal_plane(d, 2.0, max_distance=3.0)
    up = np.isfinite(c.t)
    assert (c.normals[:, 1] == -1).all() and c.t[up].max() <= 3.0


def test_vertical_plane_from_the_mean_direction():
    d = pixel_directions(32, 64).reshape(-1, 3)
    sel = (d[:, 2] > 0.8)                                   # a patch around +Z
    v = prim.intersect_vertical_plane(d[sel], 2.0)
    np.testing.assert_allclose(v.normals[0], [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose((d[sel] * v.t[:, None])[:, 2], 2.0)
    with pytest.raises(InputError, match="surrounds the probe"):
        prim.intersect_vertical_plane(d[np.abs(d[:, 1]) < 0.2], 2.0)


def test_despeckle_drops_a_lone_outlier_and_keeps_a_corner():
    rho = np.r_[np.full(20, 2.0), np.full(20, 3.0)]
    rho[7] = 1.0                                            # a chair leg
    out = prim._despeckle(rho, 2)
    assert np.isnan(out[7])
    np.testing.assert_array_equal(out[np.arange(40) != 7], rho[np.arange(40) != 7])


def test_bridging_is_exact_for_a_straight_wall():
    w = 64
    phi = np.pi - 2 * np.pi * (np.arange(w) + 0.5) / w
    # the wall z = 2 seen at azimuths within 40 degrees of +Z: rho = 2 / cos(phi)
    front = np.abs(phi) < np.deg2rad(40)
    rho = np.where(front, 2.0 / np.cos(phi), np.nan)
    gap = rho.copy()
    gap[np.nonzero(front)[0][3:6]] = np.nan                # lose three columns
    np.testing.assert_allclose(prim._bridge_outline(gap, w)[front], rho[front], rtol=1e-12)


def test_extrusion_foot_finds_every_contact_a_column_scan_finds(monkeypatch):
    """The foot's contacts against a plain scan of each column (the nearest
    contact to the nadir, gaps of up to ``max_gap`` unowned rows), on random
    selections that leave many rows without a pixel of one or the other (the
    search keeps to the rows where both have pixels); the running median
    left out, so that every contact found is compared."""
    monkeypatch.setattr(prim, "_despeckle", lambda rho, half: rho)
    rng = np.random.default_rng(5)
    compared = 0
    for _ in range(60):
        h, w = int(rng.integers(8, 64)), int(rng.integers(8, 64))
        sel = rng.random((h, w)) < 0.3
        ref = (rng.random((h, w)) < 0.3) & ~sel
        for m in (sel, ref):                          # rows with no pixel of one
            a, b = np.sort(rng.integers(0, h + 1, 2))
            m[:a] = False
            m[b:] = False
        max_gap = int(rng.integers(0, 4))
        rho, contact = prim.extrusion_foot(sel, ref, -1.0, max_gap=max_gap)
        best = np.full(w, -1.0)
        for c in range(w):
            for r in range(h):
                for g in range(max_gap + 1):
                    if (r + 1 + g < h and sel[r, c] and ref[r + 1 + g, c]
                            and not (sel[r + 1:r + 1 + g, c] | ref[r + 1:r + 1 + g, c]).any()):
                        best[c] = max(best[c], r + 1 + g / 2.0)
        below = best > h / 2                          # below the horizon: a floor's foot
        np.testing.assert_array_equal(np.isfinite(rho), below)
        np.testing.assert_array_equal(contact[below], best[below].astype(np.int64))   # rows down
        compared += below.sum()
    assert compared > 300
