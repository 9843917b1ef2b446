"""The reduced work grid against brute force and its own geometry."""

from __future__ import annotations

import numpy as np
import pytest

from envydepth_usd import selection as sel
from envydepth_usd.selection import engine as eng
from envydepth_usd.selection import workgrid as wg


def _centre_directions(grid):
    a, j = grid.row_of_cell, grid.col_of_cell
    lat = 0.5 * np.pi - np.pi * (a + 0.5) / grid.hc
    lon = (j + 0.5) * 2.0 * np.pi / np.asarray(grid.widths)[a]
    return np.stack([np.cos(lat) * np.cos(lon), np.sin(lat), np.cos(lat) * np.sin(lon)], 1)


@pytest.mark.parametrize("hc,wc,radius", [(24, 48, 0.45), (47, 94, 0.3), (16, 32, 1.2)])
def test_reduced_neighbourhood_is_the_brute_force_one(hc, wc, radius):
    grid = wg.work_grid(8 * hc, 16 * wc, hc, wc)
    assert not grid.regular
    indptr, indices, dist = wg.grid_neighbourhood(grid, radius)
    d = _centre_directions(grid)
    # the angle from the cross product's norm and the dot product: accurate at
    # small and large angles alike
    ang = np.arctan2(np.linalg.norm(np.cross(d[:, None], d[None]), axis=2), d @ d.T)
    rows = np.repeat(np.arange(grid.n), np.diff(indptr))
    got = np.zeros((grid.n, grid.n), bool)
    got[rows, indices] = True
    assert got.sum() == indices.size                      # no pair twice
    want = ang <= radius
    near_edge = np.abs(ang - radius) < 1e-9
    assert ((got != want) & ~near_edge).sum() == 0
    np.testing.assert_allclose(dist, ang[rows, indices], atol=1e-7)
    assert (got == got.T).all()                            # symmetric pattern


def test_regular_grid_neighbourhood_is_the_regular_one():
    hc, wc, radius = 12, 24, 0.6
    grid = wg.work_grid(96, 192, hc, wc, reduced=False)
    assert grid.regular and grid.n == hc * wc
    a = wg.grid_neighbourhood(grid, radius)
    b = wg.regular_neighbourhood(hc, wc, radius)
    np.testing.assert_array_equal(a[0], b[0])
    for i in range(grid.n):
        lo, hi = a[0][i], a[0][i + 1]
        x = dict(zip(a[1][lo:hi], a[2][lo:hi]))
        y = dict(zip(b[1][lo:hi], b[2][lo:hi]))
        assert x.keys() == y.keys()
        np.testing.assert_allclose([x[k] for k in x], [y[k] for k in x], atol=1e-12)


def test_reduced_rows_have_cells_of_the_reduced_width():
    hc, wc = 48, 96
    grid = wg.work_grid(800, 1600, hc, wc)
    widths = np.asarray(grid.widths)
    assert (widths == widths[::-1]).all()                  # mirrored about the equator
    edge = np.pi * np.arange(hc + 1) / hc - 0.5 * np.pi
    nearer = np.minimum(np.abs(edge[:-1]), np.abs(edge[1:]))
    # width at the row's equator-side edge, in pitches
    width = wc * np.cos(nearer) / widths
    m = wg.REDUCED_CELL_WIDTH
    full = widths == wc
    assert (width <= 1.0 + 1e-9).all() and (width[full] >= m - 1e-9).all()
    # a reduced row: the width, rounded up to whole cells
    assert (width[~full] <= m + 1e-9).all()
    assert (width[~full] > m * (widths[~full] - 1) / widths[~full]).all()
    assert widths[hc // 2] == wc and widths[0] < wc // 4
    # fewer pairs than the regular grid by about 2x at this size
    regular = wg.regular_neighbourhood(hc, wc, 0.3)[0][-1]
    reduced = wg.grid_neighbourhood(grid, 0.3)[0][-1]
    assert 1.8 < regular / reduced < 2.5


def test_every_pixel_has_one_cell_and_the_counts_are_its_pixels():
    h, w = 100, 200                 # rows and columns that do not divide evenly
    grid = wg.work_grid(h, w, 17, 34)
    r, c = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    cell = grid.cell_of(r, c)
    assert cell.min() == 0 and cell.max() == grid.n - 1
    np.testing.assert_array_equal(np.bincount(cell.ravel(), minlength=grid.n),
                                  grid.pixel_counts())
    # a cell's pixels are one block: its row's rows, a run of columns
    assert (grid.row_of_cell[cell] == r * grid.hc // h).all()
    cr, cc = grid.centre_pixels()
    np.testing.assert_array_equal(grid.cell_of(cr, cc), np.arange(grid.n))


def test_a_pixels_own_cell_is_among_its_regular_anchor_cells():
    # what the last pass's boundary test relies on (_fill_away_from_boundaries)
    h, w, hc, wc = 96, 192, 24, 48
    grid = wg.work_grid(h, w, hc, wc)
    at = grid.of_regular_cell.reshape(hc, wc)
    r, c = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    own = grid.cell_of(r, c)
    ay = np.floor((r + 0.5) * hc / h - 0.5).astype(int)
    ax = np.floor((c + 0.5) * wc / w - 0.5).astype(int)
    found = np.zeros((h, w), bool)
    for dy in (0, 1):
        for dx in (0, 1):
            yy = np.clip(ay + dy, 0, hc - 1)
            found |= at[yy, (ax + dx) % wc] == own
    assert found.all()


def test_propagate_on_the_reduced_grid_agrees_with_the_regular_grid(monkeypatch):
    # A uniform probe with a polar cap of another colour: the selection of a
    # stroke inside the cap is the cap on either grid, and the reduced grid
    # has fewer cells toward the pole.
    h, w = 256, 512
    rad = np.full((h, w, 3), 0.2, np.float32)
    rad[:40] = 3.0                                          # the cap: rows 0-39
    seeds = np.zeros((h, w), np.float32)
    seeds[10:14, 100:300] = 1.0
    seeds[200:204, 100:300] = -1.0
    g = sel.range_guide(rad)
    got = {}
    for reduced in (False, True):
        monkeypatch.setattr(eng, "REDUCED_GRID", reduced)
        got[reduced] = sel.select(g, seeds, engine="fine")
    cap = np.zeros((h, w), bool)
    cap[:40] = True
    for s in got.values():
        assert (s == cap).mean() > 0.999
    assert (got[True] != got[False]).sum() <= 0.001 * h * w


def test_a_narrower_pattern_taken_from_a_wider_one_is_the_narrower_pattern():
    grid = wg.work_grid(400, 800, 24, 48)
    a = wg.grid_neighbourhood(grid, 0.25, within=0.45)
    b = wg._grid_neighbourhood.__wrapped__(grid.hc, grid.widths, 0.25)
    np.testing.assert_array_equal(a[0], b[0])
    # the same pairs and distances in each row (in the wider pattern's order)
    for i in range(grid.n):
        lo, hi = a[0][i], a[0][i + 1]
        oa, ob = np.argsort(a[1][lo:hi]), np.argsort(b[1][lo:hi])
        np.testing.assert_array_equal(a[1][lo:hi][oa], b[1][lo:hi][ob])
        np.testing.assert_array_equal(a[2][lo:hi][oa], b[2][lo:hi][ob])


def test_the_set_up_compiles_the_kernels_into_the_cache(tmp_path):
    # scripts/setup.sh runs this, so that the first selection finds every
    # kernel compiled
    import os
    import subprocess
    import sys
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    r = subprocess.run([sys.executable, "-m", "envydepth_usd.selection.warmup"], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "selection kernels compiled and cached" in r.stdout
    from envydepth_usd import lightcuts, strokes
    from envydepth_usd.selection import kernels
    compiled = {n for m in (kernels, strokes, lightcuts) for n in dir(m)
                if hasattr(getattr(m, n), "signatures")
                and not n.startswith("_")}              # (helpers inlined into the kernels)
    indexed = {p.name.split(".")[1].split("-")[0] for p in (tmp_path / "numba").rglob("*.nbi")}
    assert len(compiled) >= 9 and compiled <= indexed, compiled - indexed
    # and the emissive representation's (cells, winding, texture rings, the fill's steps)
    emissive = {"_full_cells", "_wind_faces", "_dilate", "_pull", "_push", "_band"}
    assert emissive <= indexed, emissive - indexed
