"""Lat-long geometry against USD's DomeLight convention (docs/formats/output-stage.md)
and against independent numeric truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envydepth_usd import latlong as ll


# ---------------------------------------------------------------- landmarks

@pytest.mark.parametrize("u, v, expected", [
    (0.5, 0.5, (0.0, 0.0, 1.0)),     # centre column, equator: +Z
    (0.25, 0.5, (1.0, 0.0, 0.0)),    # +X
    (0.75, 0.5, (-1.0, 0.0, 0.0)),   # -X
    (0.0, 0.5, (0.0, 0.0, -1.0)),    # left edge: -Z
    (1.0, 0.5, (0.0, 0.0, -1.0)),    # right edge: -Z
    (0.0, 0.0, (0.0, 1.0, 0.0)),     # top row: +Y
    (0.3, 0.0, (0.0, 1.0, 0.0)),     # top row, any u: +Y
    (0.7, 1.0, (0.0, -1.0, 0.0)),    # bottom row: -Y
])
def test_domelight_landmarks(u, v, expected):
    d = ll.uv_to_direction(u, v)
    assert d.shape == (3,)
    np.testing.assert_allclose(d, expected, atol=1e-15)


@pytest.mark.parametrize("d, u, v", [
    ((0, 0, 1), 0.5, 0.5),
    ((1, 0, 0), 0.25, 0.5),
    ((-1, 0, 0), 0.75, 0.5),
    ((0, 0, -1), 0.0, 0.5),
    ((0, 1, 0), None, 0.0),
    ((0, -1, 0), None, 1.0),
    ((0, 0, 5), 0.5, 0.5),           # need not be normalised
])
def test_direction_to_uv_landmarks(d, u, v):
    uu, vv = ll.direction_to_uv(d)
    if u is not None:
        assert uu == pytest.approx(u, abs=1e-15)
    assert vv == pytest.approx(v, abs=1e-15)


def test_orientation_is_not_mirrored():
    """Moving right in the image from the centre (+Z) goes toward -X; moving
    up goes toward +Y (the image is not mirrored: image-right = -X)."""
    right = ll.uv_to_direction(0.5 + 0.01, 0.5)
    up = ll.uv_to_direction(0.5, 0.5 - 0.01)
    assert right[0] < 0 and abs(right[1]) < 1e-15
    assert up[1] > 0 and abs(up[0]) < 1e-15


def test_explicit_formula_at_random_points():
    rng = np.random.default_rng(1)
    u, v = rng.random(50), rng.random(50)
    phi = math.pi - 2 * math.pi * u
    theta = math.pi / 2 - math.pi * v
    ref = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta), np.cos(theta) * np.cos(phi)], -1)
    np.testing.assert_allclose(ll.uv_to_direction(u, v), ref, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(ll.uv_to_direction(u, v), axis=-1), 1.0, rtol=1e-15)


# ---------------------------------------------------------------- round trip

def test_round_trip_uv_direction_uv():
    rng = np.random.default_rng(0)
    u = rng.random(10000)
    v = rng.uniform(1e-3, 1 - 1e-3, 10000)
    uu, vv = ll.direction_to_uv(ll.uv_to_direction(u, v))
    assert np.all((uu >= 0) & (uu < 1))
    du = (uu - u + 0.5) % 1.0 - 0.5
    assert np.max(np.abs(du)) < 1e-12
    assert np.max(np.abs(vv - v)) < 1e-12


def test_round_trip_direction_uv_direction():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    back = ll.uv_to_direction(*ll.direction_to_uv(d * 3.0))
    np.testing.assert_allclose(back, d, atol=1e-12)


def test_u_wraps_in_uv_to_direction():
    np.testing.assert_allclose(ll.uv_to_direction(1.3, 0.4), ll.uv_to_direction(0.3, 0.4), atol=1e-14)
    np.testing.assert_allclose(ll.uv_to_direction(-0.2, 0.4), ll.uv_to_direction(0.8, 0.4), atol=1e-14)


# ---------------------------------------------------------------- solid angles

@pytest.mark.parametrize("h, w", [(1, 2), (2, 4), (7, 13), (64, 128), (256, 512), (1000, 2000)])
def test_solid_angles_sum_to_4pi(h, w):
    sa = ll.pixel_solid_angles(h, w)
    assert sa.shape == (h, w)
    assert np.all(sa > 0)
    np.testing.assert_allclose(sa.sum(), 4 * np.pi, rtol=1e-12)


def _brute_force_row_solid_angle(h, w, row, n=4000):
    """Midpoint rule of cos(latitude) d(lat) d(lon) over one pixel of a row."""
    lat_top = math.pi / 2 - math.pi * row / h
    lat_bot = math.pi / 2 - math.pi * (row + 1) / h
    dlat = (lat_top - lat_bot) / n
    lats = lat_bot + (np.arange(n) + 0.5) * dlat
    return float(np.sum(np.cos(lats)) * dlat * (2 * math.pi / w))


@pytest.mark.parametrize("h, w", [(8, 16), (9, 18), (32, 64)])
def test_each_row_matches_numeric_integration(h, w):
    sa = ll.pixel_solid_angles(h, w)
    rows = ll.row_solid_angles(h, w)
    assert rows.shape == (h,)
    for r in range(h):
        ref = _brute_force_row_solid_angle(h, w, r)
        assert rows[r] == pytest.approx(ref, rel=1e-6)
        # every pixel of a row has the same solid angle
        np.testing.assert_array_equal(sa[r], np.full(w, rows[r]))
    # symmetric about the equator, largest at the equator
    np.testing.assert_allclose(rows, rows[::-1], rtol=1e-12)
    assert np.argmax(rows) in (h // 2 - 1, h // 2)


def test_solid_angle_of_a_pixel_near_pole_is_small():
    rows = ll.row_solid_angles(256, 512)
    # top row: polar cap of angle pi/H, split over W columns
    ref = 2 * math.pi * (1 - math.cos(math.pi / 256)) / 512
    assert rows[0] == pytest.approx(ref, rel=1e-12)


# ---------------------------------------------------------------- great circle

def test_great_circle_known_angles():
    x, y, z = np.eye(3)
    assert ll.great_circle_distance(x, y) == pytest.approx(math.pi / 2, abs=1e-15)
    assert ll.great_circle_distance(x, z) == pytest.approx(math.pi / 2, abs=1e-15)
    assert ll.great_circle_distance(x, -x) == pytest.approx(math.pi, abs=1e-15)
    assert ll.great_circle_distance(x, x) == 0.0
    assert ll.great_circle_distance(x, (1, 1, 0)) == pytest.approx(math.pi / 4, abs=1e-15)
    # not normalised inputs
    assert ll.great_circle_distance(3 * x, 0.5 * y) == pytest.approx(math.pi / 2, abs=1e-15)


@pytest.mark.parametrize("angle", [1e-9, 1e-12, 3e-9])
def test_great_circle_tiny_angles(angle):
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([math.cos(angle), math.sin(angle), 0.0])
    got = ll.great_circle_distance(a, b)
    assert got == pytest.approx(angle, rel=1e-9)
    # the naive formula fails here, so this test has teeth
    naive = math.acos(min(1.0, float(a @ b)))
    assert abs(naive - angle) > 1e-3 * angle


def test_great_circle_near_antipodal():
    eps = 1e-9
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([math.sin(eps), 0.0, -math.cos(eps)])
    assert ll.great_circle_distance(a, b) == pytest.approx(math.pi - eps, abs=1e-15)


def test_great_circle_random_vs_uv_angles():
    """Points on the equator: distance equals the longitude difference."""
    rng = np.random.default_rng(3)
    u1, u2 = rng.random(100) * 0.5, rng.random(100) * 0.5
    d = ll.great_circle_distance(ll.uv_to_direction(u1, 0.5), ll.uv_to_direction(u2, 0.5))
    np.testing.assert_allclose(d, 2 * np.pi * np.abs(u1 - u2), atol=1e-12)


# ---------------------------------------------------------------- uv_to_pixel

def test_uv_to_pixel_basic_wrap_and_clamp():
    h, w = 4, 8
    r, c = ll.uv_to_pixel(0.0, 0.0, h, w)
    assert (int(r), int(c)) == (0, 0)
    r, c = ll.uv_to_pixel(0.999, 0.999, h, w)
    assert (int(r), int(c)) == (3, 7)
    # u wraps
    r, c = ll.uv_to_pixel(np.array([1.0, 1.0625, -0.0625, -1e-20, 2.5]), 0.5, h, w)
    np.testing.assert_array_equal(c, [0, 0, 7, 0, 4])
    assert np.all((c >= 0) & (c < w))
    # v clamps
    r, c = ll.uv_to_pixel(0.5, np.array([-0.5, 0.0, 1.0, 1.5, 0.49]), h, w)
    np.testing.assert_array_equal(r, [0, 0, 3, 3, 1])


def test_uv_to_pixel_inverts_pixel_uv():
    h, w = 16, 32
    u, v = ll.pixel_uv(h, w)
    r, c = ll.uv_to_pixel(u, v, h, w)
    rr, cc = np.mgrid[0:h, 0:w]
    np.testing.assert_array_equal(r, rr)
    np.testing.assert_array_equal(c, cc)


def test_pixel_directions_match_centres():
    h, w = 4, 8
    d = ll.pixel_directions(h, w)
    assert d.shape == (h, w, 3)
    np.testing.assert_allclose(d[1, 3], ll.uv_to_direction(3.5 / w, 1.5 / h), atol=1e-15)
    # centre-ish pixels of an even-width map straddle +Z
    assert d[h // 2, w // 2][2] > 0.8 and d[h // 2, w // 2 - 1][2] > 0.8


# ---------------------------------------------------------------- broadcasting

def test_broadcasting_over_leading_dims():
    u = np.linspace(0, 1, 5, endpoint=False)[:, None]        # (5, 1)
    v = np.linspace(0.1, 0.9, 3)[None, :]                    # (1, 3)
    d = ll.uv_to_direction(u, v)
    assert d.shape == (5, 3, 3)
    for i in range(5):
        for j in range(3):
            np.testing.assert_allclose(d[i, j], ll.uv_to_direction(u[i, 0], v[0, j]), atol=1e-15)
    uu, vv = ll.direction_to_uv(d)
    assert uu.shape == vv.shape == (5, 3)
    np.testing.assert_allclose(vv, np.broadcast_to(v, (5, 3)), atol=1e-12)

    a = d[:, :1, :]                                          # (5, 1, 3)
    b = d[0]                                                 # (3, 3)
    g = ll.great_circle_distance(a, b)
    assert g.shape == (5, 3)
    for i in range(5):
        for j in range(3):
            assert g[i, j] == pytest.approx(ll.great_circle_distance(a[i, 0], b[j]), abs=1e-15)

    r, c = ll.uv_to_pixel(np.zeros((2, 3)) + 0.3, np.zeros((2, 3)) + 0.6, 10, 20)
    assert r.shape == c.shape == (2, 3)
    assert np.all(r == 6) and np.all(c == 6)


def test_pixel_directions_at_are_those_of_the_whole_map():
    h, w = 37, 74
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(0, h, 500), rng.integers(0, w, 500)
    np.testing.assert_allclose(ll.pixel_directions_at(h, w, rows, cols),
                               ll.pixel_directions(h, w)[rows, cols], atol=1e-15)


# ------------------------------------------------------- the sphere's formulas

def test_latitudes_and_longitudes_are_those_of_the_pixel_directions():
    h, w = 7, 12
    d = ll.pixel_directions(h, w)
    # latitude: asin of the up component; longitude: atan2(x, z)
    np.testing.assert_allclose(ll.row_latitudes(h), np.arcsin(d[:, 0, 1]), atol=1e-12)
    lon = np.arctan2(d[0, :, 0], d[0, :, 2])
    np.testing.assert_allclose(np.mod(ll.column_longitudes(w) - lon + np.pi, 2 * np.pi) - np.pi,
                               0.0, atol=1e-12)
    assert ll.v_to_latitude(0.0) == pytest.approx(math.pi / 2)
    assert ll.v_to_latitude(0.5) == pytest.approx(0.0)
    assert ll.v_to_latitude(1.0) == pytest.approx(-math.pi / 2)
    np.testing.assert_allclose(ll.v_to_latitude((np.arange(h) + 0.5) / h), ll.row_latitudes(h),
                               rtol=0, atol=1e-15)


def _direction(lat, lon):
    return np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1)


@pytest.mark.parametrize("lat_c", [0.0, 0.4, -1.1, 1.45])
def test_cap_half_width_reaches_the_caps_rim(lat_c):
    # The point at the half-width's longitude lies on the cap's rim (at
    # great-circle distance exactly r from the centre); rows out of reach
    # give 0, and a row the cap wraps around gives pi.
    r = 0.3
    lat = np.linspace(lat_c - r + 1e-6, lat_c + r - 1e-6, 41)
    lat = lat[np.abs(lat) < np.pi / 2]
    half = ll.cap_half_width(lat_c, lat, r)
    inside = half < np.pi
    rim = ll.great_circle_distance(_direction(lat_c, 0.0), _direction(lat, half))
    np.testing.assert_allclose(rim[inside], r, atol=1e-9)
    if (~inside).any():          # wraps the pole: the far side is still within reach
        far = ll.great_circle_distance(_direction(lat_c, 0.0), _direction(lat[~inside], np.pi))
        assert (far <= r + 1e-12).all()
    beyond = lat_c - r - 0.05 if lat_c > 0 else lat_c + r + 0.05       # toward the equator
    assert ll.cap_half_width(lat_c, beyond, r) == 0.0
    assert ll.cap_half_width(np.pi / 2, 1.4, 0.3) == np.pi       # centred on the pole


def test_grid_neighbours_wrap_the_seam_and_cross_the_poles():
    """Beyond column W-1 is column 0; beyond row 0 is row 0 half way round,
    across the pole on the same meridian circle."""
    from envydepth_usd.latlong import grid_neighbours
    h, w = 8, 16
    rows, cols = np.array([0, 7, 3]), np.array([2, 5, 15])
    (ur, uc), (dr, dc), (lr, lc), (rr, rc) = grid_neighbours(rows, cols, h, w)
    assert (ur.tolist(), uc.tolist()) == ([0, 6, 2], [10, 5, 15])
    assert (dr.tolist(), dc.tolist()) == ([1, 7, 4], [2, 13, 15])
    assert lc.tolist() == [1, 4, 14] and rc.tolist() == [3, 6, 0]
    # across the pole: the pixel on the far side of the same meridian circle
    d = ll.pixel_directions(h, w)
    np.testing.assert_allclose(d[0, uc[0]], d[0, 2] * [-1, 1, -1], atol=1e-12)
