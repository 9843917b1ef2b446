"""The ray tracer of the emissive representation against independent truths:
brute-force ray/triangle tests, closed-form form factors and shadows, a
closed uniform emitter (pi L everywhere inside), the lat-long st convention
read back from the probe centre."""

import numpy as np
import pytest

from envydepth_usd.bvh import build_bvh, closest_hit, occluded, occluded_pairs
from envydepth_usd.emissive import EmissiveRepresentation, EmissiveSurface
from envydepth_usd.latlong import pixel_directions, uv_to_direction
from envydepth_usd.proxy_light import (centre_probe, proxy_irradiance, proxy_scene,
                                       sampled_irradiance, trace_radiance, triangulate)
from envydepth_usd.reconstruction import DistantSource
from envydepth_usd import render


def brute_closest(tri, o, d):
    """Nearest hit per ray over every triangle (numpy, Moller-Trumbore)."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d[:, None], e2[None])
    det = (e1[None] * p).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1 / det
        s = o[:, None] - v0[None]
        b1 = (s * p).sum(-1) * inv
        q = np.cross(s, e1[None])
        b2 = (d[:, None] * q).sum(-1) * inv
        t = (e2[None] * q).sum(-1) * inv
    ok = (det != 0) & (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t > 1e-7)
    t = np.where(ok, t, np.inf)
    return t.min(1), np.where(np.isfinite(t.min(1)), t.argmin(1), -1)


def test_bvh_finds_the_nearest_triangle_as_brute_force_does():
    rng = np.random.default_rng(5)
    c = rng.uniform(-3, 3, size=(3000, 1, 3))
    tri = c + rng.normal(scale=0.3, size=(3000, 3, 3))
    o = rng.uniform(-4, 4, size=(2000, 3))
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    bvh = build_bvh(tri, leaf_size=3)
    t, k, bary = closest_hit(bvh, o, d)
    tb, kb = brute_closest(tri, o, d)
    assert np.isfinite(tb).sum() > 500
    np.testing.assert_array_equal(np.isfinite(t), np.isfinite(tb))
    hit = np.isfinite(t)
    np.testing.assert_allclose(t[hit], tb[hit], rtol=1e-9)
    np.testing.assert_array_equal(k[hit], kb[hit])
    # the barycentrics give the hit point back
    w = np.c_[1 - bary.sum(1), bary][hit]
    np.testing.assert_allclose((w[:, :, None] * tri[k[hit]]).sum(1), o[hit] + t[hit, None] * d[hit],
                               atol=1e-9)
    # shadow rays: blocked before tmax exactly when the nearest hit is
    tmax = rng.uniform(0, 8, size=len(d))
    np.testing.assert_array_equal(occluded(bvh, o, d, tmax=tmax), tb < tmax)
    pairs = occluded_pairs(bvh, o[:40], d[:30])
    want = np.isfinite(brute_closest(tri, np.repeat(o[:40], 30, 0), np.tile(d[:30], (40, 1)))[0])
    np.testing.assert_array_equal(pairs.reshape(-1), want)


def test_empty_bvh_misses():
    bvh = build_bvh(np.zeros((0, 3, 3)))
    t, k, _ = closest_hit(bvh, np.zeros(3), np.eye(3))
    assert np.isinf(t).all() and (k == -1).all()
    assert not occluded(bvh, np.zeros(3), np.eye(3)).any()


def test_triangulate_fans_quads_and_keeps_triangles():
    f = triangulate([4, 3], [0, 1, 2, 3, 4, 5, 6])
    assert sorted(map(tuple, f)) == [(0, 1, 2), (0, 2, 3), (4, 5, 6)]


# ---------------------------------------------------------------- meshes

def sphere_surface(h, w, radius, texture, name="shell", rows=None):
    """A lat-long lattice on a sphere around the origin: a vertex at every
    pixel corner (column w separate from 0), st = (c / w, 1 - r / h), faces
    wound toward the centre; ``rows``: the pixel rows it covers."""
    rows = range(h) if rows is None else rows
    r0, r1 = rows.start, rows.stop
    R, C = np.meshgrid(np.arange(r0, r1 + 1), np.arange(w + 1), indexing="ij")
    pts = uv_to_direction(C / w, R / h).reshape(-1, 3) * radius
    st = np.stack([C / w, 1 - R / h], -1).reshape(-1, 2)
    nc = w + 1
    idx = []
    for r in range(r1 - r0):
        for c in range(w):
            a = r * nc + c
            idx += [a, a + nc, a + nc + 1, a + 1]
    pix = np.zeros((h, w), bool)
    pix[r0:r1] = True
    face = np.asarray(idx).reshape(-1, 4)
    # wind toward the centre: flip where the right-handed normal points out
    p = pts[face]
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    nrm += np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])
    out = (nrm * p.mean(1)).sum(1) > 0
    face[out] = face[out][:, ::-1]
    return EmissiveSurface(name, pts, st.astype(np.float32), np.full(len(face), 4, np.int32),
                           face.reshape(-1).astype(np.int32), pix,
                           np.asarray(texture, np.float32), 1)


def rect_surface(corners, radiance, h=32, w=64, n=24):
    """A planar quad (corners (4, 3)) in n x n cells of uniform radiance;
    its st are placeholders (a uniform texture)."""
    a, b, c, d = np.asarray(corners, dtype=np.float64)
    u, v = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    pts = ((1 - u) * (1 - v))[..., None] * a + (u * (1 - v))[..., None] * b + \
        (u * v)[..., None] * c + ((1 - u) * v)[..., None] * d
    idx = []
    for i in range(n):
        for j in range(n):
            k = i * (n + 1) + j
            idx += [k, k + n + 1, k + n + 2, k + 1]
    tex = np.broadcast_to(np.asarray(radiance, np.float32), (h, w, 3)).copy()
    st = np.full(((n + 1) ** 2, 2), 0.5, np.float32)
    return EmissiveSurface("rect", pts.reshape(-1, 3), st, np.full(n * n, 4, np.int32),
                           np.asarray(idx, np.int32), np.zeros((h, w), bool), tex, 1)


def rep_of(surfaces, dome):
    return EmissiveRepresentation(list(surfaces), np.asarray(dome, np.float32),
                                  np.zeros(np.shape(dome)[:2], bool))


def rect_factor(a, b, h):
    """Form factor from a point to a parallel a x b rectangle at height h
    with a corner straight above it (closed form)."""
    x, y = a / h, b / h
    return (x / np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x))
            + y / np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))) / (2 * np.pi)


def test_the_centre_sees_each_pixels_texel():
    """Rays from the centre through pixel centres meet their pixel's face
    and, filtering nearest, read their own texel back; bilinear filtering
    reads a smooth texture back to its interpolation error."""
    h, w = 16, 32
    rng = np.random.default_rng(2)
    tex = rng.uniform(0.1, 2.0, size=(h, w, 3))
    rep = rep_of([sphere_surface(h, w, 3.0, tex)], np.zeros((h, w, 3)))
    np.testing.assert_allclose(centre_probe(rep), tex, rtol=1e-6)
    d = pixel_directions(h, w).reshape(-1, 3)
    got = trace_radiance(proxy_scene(rep, filtering="nearest"), np.zeros(3), d)
    np.testing.assert_allclose(got, tex.reshape(-1, 3), rtol=1e-6)
    smooth = 1.5 + np.sin(2 * pixel_directions(h, w)) * 0.5
    rep = rep_of([sphere_surface(h, w, 3.0, smooth)], np.zeros((h, w, 3)))
    got = trace_radiance(proxy_scene(rep, filtering="bilinear"), np.zeros(3), d)
    np.testing.assert_allclose(got, smooth.reshape(-1, 3), rtol=0.03)
    assert np.abs(got - smooth.reshape(-1, 3)).max() > 1e-4     # it does filter


def test_closed_uniform_emitter_gives_pi_L_everywhere_inside():
    h, w = 24, 48
    L = np.array([1.0, 2.0, 0.5])
    rep = rep_of([sphere_surface(h, w, 2.5, np.broadcast_to(L, (h, w, 3)))], np.zeros((h, w, 3)))
    scene = proxy_scene(rep)
    pts = np.array([[0.0, 0.0, 0.0], [0.8, -0.5, 0.3], [-1.2, 0.9, 0.6]])
    nrm = np.array([[0.0, 1.0, 0.0], [0.6, 0.0, 0.8], [0.0, -1.0, 0.0]])
    E = proxy_irradiance(scene, pts, nrm, height=96)
    np.testing.assert_allclose(E, np.pi * np.tile(L, (3, 1)), rtol=5e-3)
    E2, E0 = sampled_irradiance(scene, centre_probe(rep), pts, nrm, samples=4096)
    np.testing.assert_allclose(E2, np.pi * np.tile(L, (3, 1)), rtol=0.03)
    np.testing.assert_array_equal(E2, E0)


def test_an_upper_hemisphere_over_a_black_dome():
    """An emitting upper hemisphere (the rows above the horizon) lights
    an up-facing receiver at the centre with pi L, a down-facing one not."""
    h, w = 32, 64
    L = 0.7
    rep = rep_of([sphere_surface(h, w, 4.0, np.full((h, w, 3), L), rows=range(0, h // 2))],
                 np.zeros((h, w, 3)))
    E = proxy_irradiance(proxy_scene(rep), np.zeros((1, 3)), [[[0, 1, 0], [0, -1, 0]]], height=h)
    np.testing.assert_allclose(E[0, 0], np.pi * L, rtol=2e-3)
    np.testing.assert_allclose(E[0, 1], 0.0, atol=1e-9)


@pytest.mark.parametrize("bright", [False, True])
def test_a_rectangle_gives_its_form_factor(bright):
    """A parallel 2 x 3 m emitting rectangle 1.2 m above a receiver under
    its centre: E = pi L F. Dim, direction sampling lights it; bright (above
    the bright threshold: the rest of the probe is a faint dome), emitter
    sampling."""
    h0, a, b = 1.2, 2.0, 3.0
    L = 50.0 if bright else 1.0
    corners = [[-a / 2, h0, -b / 2], [a / 2, h0, -b / 2], [a / 2, h0, b / 2], [-a / 2, h0, b / 2]]
    rep = rep_of([rect_surface(corners, (L, L, L))], np.full((32, 64, 3), 0.0))
    want = np.pi * L * 4 * rect_factor(a / 2, b / 2, h0)
    scene = proxy_scene(rep)
    E = proxy_irradiance(scene, np.zeros((1, 3)), [[0.0, 1.0, 0.0]], height=256)
    assert E[0, 0] == pytest.approx(want, rel=5e-3)
    # the sampled estimate: its probe is what the centre sees, the rectangle at its pixels
    probe = trace_radiance(scene, np.zeros(3), pixel_directions(64, 128).reshape(-1, 3))
    probe = probe.reshape(64, 128, 3) + (0.0 if not bright else 0.05)
    Es, _ = sampled_irradiance(scene, probe, np.zeros((1, 3)), [[0.0, 1.0, 0.0]], samples=4096,
                               emitters=4096)
    assert Es[0, 0] == pytest.approx(want, rel=0.03)


def test_a_blocker_shadows_the_dome_and_the_sun():
    """Under a uniform dome a black square of side 2a at height h0 takes
    pi (1 - ...) its form factor's share; a sun behind it is blocked, one
    beside it is not; a test sphere over the receiver blocks in E, not in
    E_open."""
    h0, a = 1.0, 1.5
    corners = [[-a, h0, -a], [a, h0, -a], [a, h0, a], [-a, h0, a]]
    dome = np.ones((64, 128, 3))
    rep = rep_of([rect_surface(corners, (0.0, 0.0, 0.0), h=64, w=128)], dome)
    scene = proxy_scene(rep)
    up = [[0.0, 1.0, 0.0]]
    want = np.pi * (1 - 4 * rect_factor(a, a, h0))
    E = proxy_irradiance(scene, np.zeros((1, 3)), up, height=256)
    assert E[0, 0] == pytest.approx(want, rel=5e-3)
    sun_up = DistantSource(direction=np.array([0.0, 1.0, 0.0]), angle=0.5,
                           irradiance=np.array([10.0, 10.0, 10.0]))
    d = np.array([0.9, 0.3, 0.0]) / np.linalg.norm([0.9, 0.3, 0.0])
    sun_side = DistantSource(direction=d, angle=0.5, irradiance=np.array([10.0, 10.0, 10.0]))
    Eu = proxy_irradiance(scene, np.zeros((1, 3)), up, height=256, suns=[sun_up])
    np.testing.assert_allclose(Eu, E, rtol=1e-12)
    Es = proxy_irradiance(scene, np.zeros((1, 3)), up, height=256, suns=[sun_side])
    assert Es[0, 0] - E[0, 0] == pytest.approx(10 * d[1], rel=1e-3)
    # the sampled estimate, with a test sphere toward the side sun: it takes
    # the sun and the dome in its cone outside the square's shadow (a dense
    # quadrature of that region is the truth)
    probe = trace_radiance(scene, np.zeros(3), pixel_directions(64, 128).reshape(-1, 3))
    ball = render.TestSphere(tuple(0.6 * d), 0.2)
    E1, E0 = sampled_irradiance(scene, probe.reshape(64, 128, 3), np.zeros((1, 3)), up,
                                spheres=[ball], suns=[sun_side], samples=8192)
    assert E0[0, 0] == pytest.approx(want + 10 * d[1], rel=0.03)
    from envydepth_usd.latlong import pixel_solid_angles
    g = pixel_directions(1024, 2048).reshape(-1, 3)
    dw = pixel_solid_angles(1024, 2048).reshape(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        under = (g[:, 1] > 0) & (np.abs(g[:, 0] / g[:, 1]) * h0 < a) & (np.abs(g[:, 2] / g[:, 1]) * h0 < a)
    cone = g @ d > np.cos(np.arcsin(0.2 / 0.6))
    lost = (np.maximum(g[:, 1], 0) * dw)[cone & ~under].sum()
    assert lost > 0.05
    assert E0[0, 0] - E1[0, 0] == pytest.approx(10 * d[1] + lost, rel=0.05)
