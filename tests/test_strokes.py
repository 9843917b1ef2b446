"""Stroke rasterisation on the sphere, against brute-force references built
from pixel-centre directions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envydepth_usd.annotations import Stroke
from envydepth_usd.latlong import (pixel_directions, pixel_solid_angles, uv_to_direction,
                                   uv_to_pixel)
from envydepth_usd.strokes import rasterize_strokes, stroke_mask

H, W = 256, 512


def _cap(u, v, radius_deg, h=H, w=W, dirs=None):
    """Brute force: pixels whose centre is within radius of direction(u, v),
    with the angle from atan2 (independent of the module's cos test). Also
    returns the smallest margin to the boundary so tests can check they are
    not sitting on a rounding tie."""
    if dirs is None:
        dirs = pixel_directions(h, w)
    p = uv_to_direction(u, v)
    ang = np.arctan2(np.linalg.norm(np.cross(dirs, p), axis=-1), dirs @ p)
    r = math.radians(radius_deg)
    return ang <= r, float(np.min(np.abs(ang - r)))


def _columns_hit(mask):
    return np.nonzero(mask.any(axis=0))[0]


# ---------------------------------------------------------------- single point

@pytest.mark.parametrize("u, v, r", [(0.3, 0.4, 5.0), (0.5, 0.5, 2.0), (0.81, 0.7, 10.0),
                                     (0.001, 0.45, 4.0)])
def test_single_point_is_exactly_the_brute_force_cap(u, v, r):
    ref, margin = _cap(u, v, r)
    assert margin > 1e-9                      # no pixel centre on the boundary
    m = stroke_mask(Stroke("include", r, ((u, v),)), H, W)
    assert m.shape == (H, W) and m.dtype == bool
    assert ref.sum() > 10
    np.testing.assert_array_equal(m, ref)


def test_cap_across_the_seam_marks_both_edges():
    m = stroke_mask(Stroke("include", 4.0, ((0.001, 0.5),)), H, W)
    cols = _columns_hit(m)
    assert 0 in cols and W - 1 in cols
    assert not m[:, W // 4: 3 * W // 4].any()


# ---------------------------------------------------------------- polylines

def test_polyline_across_the_seam_goes_the_short_way():
    r = 1.0
    m = stroke_mask(Stroke("include", r, ((0.98, 0.5), (0.02, 0.5))), H, W)
    row = H // 2
    assert m[row, 0] and m[row, W - 1] and m[row - 1, 0] and m[row - 1, W - 1]
    # the whole short arc u in [0.98, 1) U [0, 0.02] is covered on the equator rows
    short = np.r_[np.arange(int(0.98 * W), W), np.arange(0, int(0.02 * W))]
    assert m[row, short].all()
    # nothing in the long way round
    u_cols = (np.arange(W) + 0.5) / W
    margin = r / 360.0 + 1.0 / W
    long_way = (u_cols > 0.02 + margin) & (u_cols < 0.98 - margin)
    assert not m[:, long_way].any()
    assert not m[:, W // 2].any()
    # and stays near the equator
    rows = np.nonzero(m.any(axis=1))[0]
    assert rows.min() >= row - 3 and rows.max() <= row + 2


def test_polyline_covers_union_of_dense_caps_core():
    """Every pixel well inside the tube (dense caps of radius r - 10%) is
    marked, and nothing outside the tube (dense caps of radius r + 10%)."""
    r = 3.0
    pts = ((0.2, 0.3), (0.35, 0.45), (0.3, 0.6))
    m = stroke_mask(Stroke("include", r, pts), H, W)
    dirs = pixel_directions(H, W)
    # dense reference polyline, straight in (u, v)
    dense = []
    for a, b in zip(pts[:-1], pts[1:]):
        t = np.linspace(0, 1, 150)[:, None]
        dense.append(np.asarray(a) + t * (np.asarray(b) - np.asarray(a)))
    dense = np.concatenate(dense)
    sd = uv_to_direction(dense[:, 0], dense[:, 1])
    cosmax = (dirs.reshape(-1, 3) @ sd.T).max(axis=1).reshape(H, W)
    ang = np.arccos(np.clip(cosmax, -1, 1))
    inner = ang <= math.radians(r * 0.9)
    outer = ang <= math.radians(r * 1.1)
    assert inner.sum() > 100
    assert m[inner].all()
    assert not m[~outer].any()



@pytest.mark.parametrize("pts, r, h", [(((0.95, 0.08), (0.05, 0.03), (0.2, 0.1)), 2.5, 128),
                                       (((0.4, 0.7), (0.45, 0.99)), 1.0, 200),
                                       (((0.1, 0.5), (0.3, 0.52)), 0.2, 64)])
def test_polyline_is_exactly_the_union_of_its_samples_caps(pts, r, h):
    # Each sample's cap found row band by row band, across the seam and
    # into the polar rows, is the brute-force cap; plus the pixel under each
    # sample (a brush under a pixel still marks it).
    from envydepth_usd.strokes import sample_polyline
    w = 2 * h
    dirs = pixel_directions(h, w)
    want = np.zeros((h, w), bool)
    margin = np.inf
    for u, v in sample_polyline(pts, math.radians(r)):
        cap, m = _cap(u, v, r, h, w, dirs)
        want |= cap
        margin = min(margin, m)
        want[uv_to_pixel(u, v, h, w)] = True
    assert margin > 1e-9                                    # no rounding ties
    np.testing.assert_array_equal(stroke_mask(Stroke("include", r, pts), h, w), want)


def test_stroke_mask_paints_into_a_given_mask():
    a = Stroke("include", 3.0, ((0.2, 0.3), (0.3, 0.35)))
    b = Stroke("include", 2.0, ((0.98, 0.6), (0.03, 0.6)))
    out = np.zeros((H, W), bool)
    out[0, 0] = True                                        # kept
    got = stroke_mask(b, H, W, out=stroke_mask(a, H, W, out=out))
    assert got is out
    want = stroke_mask(a, H, W) | stroke_mask(b, H, W)
    want[0, 0] = True
    np.testing.assert_array_equal(out, want)

# ---------------------------------------------------------------- poles

def test_near_pole_footprint_is_a_spherical_cap():
    u, v, r = 0.4, 0.03, 3.0
    ref, margin = _cap(u, v, r)
    assert margin > 1e-9
    m = stroke_mask(Stroke("include", r, ((u, v),)), H, W)
    np.testing.assert_array_equal(m, ref)
    # widens toward the pole: many more columns than the same brush at the equator
    eq = stroke_mask(Stroke("include", r, ((u, 0.5),)), H, W)
    n_pole, n_eq = len(_columns_hit(m)), len(_columns_hit(eq))
    assert n_eq == pytest.approx(2 * r / 360 * W, abs=2)
    # analytic longitude half-width of a cap at latitude lat: asin(sin r / cos lat)
    lat = math.pi / 2 - math.pi * v
    half = math.asin(math.sin(math.radians(r)) / math.cos(lat))
    assert n_pole == pytest.approx(2 * half / (2 * math.pi) * W, rel=0.1)
    assert n_pole > 5 * n_eq
    # and does not widen vertically: rows spanned ~ 2r / (180/H)
    rows = np.nonzero(m.any(axis=1))[0]
    assert len(rows) == pytest.approx(2 * r / 180 * H, abs=2)


def test_cap_over_the_pole_covers_whole_top_rows():
    u, v, r = 0.1, 0.01, 4.0                 # latitude 88.2 deg, brush reaches over the pole
    ref, margin = _cap(u, v, r)
    assert margin > 1e-9
    m = stroke_mask(Stroke("include", r, ((u, v),)), H, W)
    np.testing.assert_array_equal(m, ref)
    assert m[0].all() and m[1].all()


# ---------------------------------------------------------------- tiny brush

@pytest.mark.parametrize("u, v", [(0.1234, 0.4567), (0.999, 0.999), (0.0, 0.0)])
def test_tiny_brush_marks_the_pixel_under_it(u, v):
    m = stroke_mask(Stroke("include", 0.01, ((u, v),)), H, W)
    r, c = uv_to_pixel(u, v, H, W)
    assert m.sum() >= 1
    assert m[r, c]
    assert m.sum() <= 2                       # and nothing far away


def test_tiny_brush_polyline_is_connected_in_image():
    m = stroke_mask(Stroke("include", 0.01, ((0.1, 0.5), (0.2, 0.5))), H, W)
    cols = _columns_hit(m)
    expected = np.arange(int(0.1 * W), int(0.2 * W) + 1)
    np.testing.assert_array_equal(cols, expected)


# ---------------------------------------------------------------- seeds

def test_rasterize_strokes_include_exclude_overlap():
    inc = Stroke("include", 6.0, ((0.30, 0.5),))
    exc = Stroke("exclude", 4.0, ((0.32, 0.5),))
    far = Stroke("include", 3.0, ((0.7, 0.3),))
    seeds = rasterize_strokes([inc, exc, far], H, W)
    assert seeds.shape == (H, W) and seeds.dtype == np.float32
    A, ma = _cap(0.30, 0.5, 6.0)
    B, mb = _cap(0.32, 0.5, 4.0)
    C, mc = _cap(0.7, 0.3, 3.0)
    assert min(ma, mb, mc) > 1e-9
    assert (A & B).sum() > 20 and (A & ~B).sum() > 20      # a real overlap
    expected = np.zeros((H, W), np.float32)
    expected[A | C] = 1.0
    expected[B] = -1.0                                       # exclude wins
    np.testing.assert_array_equal(seeds, expected)
    assert set(np.unique(seeds)) == {-1.0, 0.0, 1.0}


def test_exclude_wins_regardless_of_order():
    inc = Stroke("include", 5.0, ((0.5, 0.5),))
    exc = Stroke("exclude", 5.0, ((0.5, 0.5),))
    a = rasterize_strokes([inc, exc], H, W)
    b = rasterize_strokes([exc, inc], H, W)
    np.testing.assert_array_equal(a, b)
    assert a.min() == -1.0 and a.max() == 0.0


def test_no_strokes_give_zero_seeds():
    s = rasterize_strokes([], 8, 16)
    assert s.shape == (8, 16) and not s.any()


def test_single_cap_solid_angle_matches_analytic_at_two_resolutions():
    r = 5.0
    truth = 2 * math.pi * (1 - math.cos(math.radians(r)))
    for h in (256, 512):
        w = 2 * h
        m = stroke_mask(Stroke("include", r, ((0.37, 0.22),)), h, w)
        area = pixel_solid_angles(h, w)[m].sum()
        assert area == pytest.approx(truth, rel=0.05)


def test_polyline_solid_angle_is_resolution_independent():
    st = Stroke("include", 4.0, ((0.2, 0.3), (0.35, 0.45), (0.5, 0.2)))
    areas = []
    for h in (256, 512):
        w = 2 * h
        m = stroke_mask(st, h, w)
        areas.append(pixel_solid_angles(h, w)[m].sum())
    assert areas[0] == pytest.approx(areas[1], rel=0.03)
    # and pixel counts differ by ~4x, so this is not a trivial comparison
    n256 = stroke_mask(st, 256, 512).sum()
    n512 = stroke_mask(st, 512, 1024).sum()
    assert n512 == pytest.approx(4 * n256, rel=0.05)
