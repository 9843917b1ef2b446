"""The preview renderer against analytic answers."""

import numpy as np
import pytest

from envydepth_usd import render as R
from envydepth_usd.lights import LightSet
from envydepth_usd.vpl import envmap_irradiance, make_vpls, vpl_irradiance
from envydepth_usd.latlong import pixel_directions, pixel_solid_angles


def one_light(pos, axis, I):
    return LightSet(np.array([pos], float), np.array([axis], float), np.array([I], float),
                    np.ones(1, int), np.zeros(0, int))


def sphere_points(c, r, n=200, seed=3):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(c) + r * d, d


def test_diffuse_sphere_under_a_single_vpl():
    # a VPL on the ceiling 2 m above a sphere at the origin, facing down
    s = R.TestSphere((0.0, 0.0, 0.0), 0.3, (0.5, 0.6, 0.7))
    light = one_light((0.4, 2.0, 0.1), (0.0, -1.0, 0.0), (3.0, 2.0, 1.0))
    x, n = sphere_points(s.centre, s.radius)
    got = R.shade(x, n, n, s, R.Lighting(lights=light), [s], skip=0)
    v = light.positions[0] - x
    d = np.linalg.norm(v, axis=1)
    cos_x = np.maximum((v * n).sum(1) / d, 0)
    cos_y = np.maximum(v[:, 1] / d, 0)                 # -axis . (x - y)/d
    want = np.asarray(s.albedo) / np.pi * light.intensity[0] * (cos_x * cos_y / d ** 2)[:, None]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-9)
    assert (got[:, 0] == 0).sum() > 50                 # the far side is dark


def test_diffuse_sphere_under_a_point_light():
    s = R.TestSphere((0.0, 0.0, 0.0), 0.5)
    I = 10.0
    light = one_light((0.0, 0.0, 3.0), (0.0, 0.0, 1.0), (I, I, I))
    lighting = R.Lighting(lights=light, lobe="isotropic")
    # the point facing the light: E = I / (D - R)^2; at 60 degrees off it:
    # E = I cos(alpha) / |v|^2 with the exact geometry
    pts = np.array([[0, 0, 0.5], [0.5 * np.sin(1.0), 0, 0.5 * np.cos(1.0)], [0, 0, -0.5]])
    nrm = pts / 0.5
    E, _, _ = R.irradiance(pts, nrm, lighting, [s], skip=0)
    assert E[0, 0] == pytest.approx(I / 2.5 ** 2, rel=1e-6)
    v = light.positions[0] - pts[1]
    assert E[1, 0] == pytest.approx(I * (v @ nrm[1]) / np.linalg.norm(v) ** 3, rel=1e-5)
    assert E[2, 0] == 0.0
    # a second sphere between them casts a shadow on the lit point
    blocker = R.TestSphere((0.0, 0.0, 1.5), 0.2)
    E2, E2_open, _ = R.irradiance(pts[:1], nrm[:1], lighting, [s, blocker], skip=0)
    assert E2[0, 0] == 0.0 and E2_open[0, 0] == pytest.approx(E[0, 0])


def test_uniform_dome():
    L = 0.7
    dome = np.full((32, 64, 3), L)
    s = R.TestSphere((0.0, 0.0, 0.0), 1.0, (0.5, 0.5, 0.5))
    x, n = sphere_points(s.centre, s.radius, 50)
    for samples in (None, 2048):
        got = R.shade(x + 1e-6 * n, n, n, s, R.Lighting(dome=dome, samples=samples), [s], skip=0)
        # E = pi L for any normal of a convex object alone; radiance rho L
        np.testing.assert_allclose(got, 0.5 * L, rtol=0.02 if samples else 2e-3)


def test_camera_render_of_a_lit_sphere():
    """Through the camera: the pixel at the sphere's nearest point shows
    rho / pi * E, the background pixels show the dome."""
    s = R.TestSphere((0.0, 0.0, 0.0), 0.5, (0.8, 0.8, 0.8))
    light = one_light((0.0, 0.0, 3.0), (0.0, 0.0, -1.0), (5.0, 5.0, 5.0))
    bg = np.full((16, 32, 3), 0.25)
    img = R.render(R.Scene([s]), R.Lighting(lights=light, lobe="isotropic"),
                   R.Camera((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), 30.0), bg, 33, 33)
    assert img[16, 16, 0] == pytest.approx(0.8 / np.pi * 5.0 / 2.5 ** 2, rel=1e-3)
    np.testing.assert_allclose(img[0, 0], 0.25)


def test_ibl_and_local_agree_at_the_probe_centre():
    """A probe split into VPLs plus residual lights a receiver at the centre
    exactly like the probe itself (exact quadrature on both sides)."""
    h, w = 16, 32
    rng = np.random.default_rng(0)
    probe = rng.uniform(0.1, 2.0, (h, w, 3))
    dirs = pixel_directions(h, w)
    dw = pixel_solid_angles(h, w)
    floor = dirs[..., 1] < -0.3
    d = dirs[floor]
    t = -1.0 / d[:, 1]
    vpls = make_vpls(d, t, np.tile([0.0, 1.0, 0.0], (len(d), 1)), probe[floor], dw[floor],
                     np.argwhere(floor))
    residual = probe.copy()
    residual[floor] = 0
    lights = LightSet(vpls.positions, vpls.normals, vpls.intensity, np.ones(len(vpls), int),
                      np.zeros(0, int))
    normals = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [0.6, -0.8, 0], [0, 0, -1.0]])
    x = np.zeros((len(normals), 3))
    ibl, _, _ = R.irradiance(x, normals, R.Lighting(dome=probe, samples=None))
    local, _, _ = R.irradiance(x, normals, R.Lighting(dome=residual, samples=None, lights=lights))
    np.testing.assert_allclose(local, ibl, rtol=1e-5)
    np.testing.assert_allclose(ibl, envmap_irradiance(probe, normals), rtol=1e-6)
    # away from the centre they differ: that is the point of local lighting
    x1 = np.array([[0.0, -0.6, 0.0]])
    a, _, _ = R.irradiance(x1, [[0, -1.0, 0]], R.Lighting(dome=probe, samples=None))
    b, _, _ = R.irradiance(x1, [[0, -1.0, 0]], R.Lighting(dome=residual, samples=None,
                                                          lights=lights))
    assert b[0, 0] > 1.1 * a[0, 0]
    np.testing.assert_allclose(b - R.irradiance(x1, [[0, -1.0, 0]],
                                                R.Lighting(dome=residual, samples=None))[0],
                               vpl_irradiance(vpls, x1, [[0, -1.0, 0]]), rtol=1e-5)


def test_importance_sampling_converges():
    rng = np.random.default_rng(1)
    probe = rng.uniform(0.0, 1.0, (32, 64, 3))
    probe[5, 10] = 500.0                      # a small bright source
    n = np.array([[0.0, 1.0, 0.0], [0.3, 0.2, 0.93]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    exact = envmap_irradiance(probe, n)
    E, _, _ = R.irradiance(np.zeros((2, 3)), n, R.Lighting(dome=probe, samples=4096))
    np.testing.assert_allclose(E, exact, rtol=0.03)


def test_shadow_catcher_darkens_under_a_sphere():
    dome = np.zeros((16, 32, 3))
    dome[:3] = 5.0                           # light from above
    scene = R.Scene([R.TestSphere((0.0, -0.7, 0.0), 0.3)], ground=-1.0)
    img = R.render(scene, R.Lighting(dome=dome, samples=None), R.Camera((0, 1.0, 0.01), (0, -1, 0), 90),
                   np.full((16, 32, 3), 1.0), 21, 21)
    corner = img[1, 1, 0]
    assert corner == pytest.approx(1.0, abs=0.02)      # unshadowed ground shows the background
    # just outside the sphere's silhouette (0.38 m from its foot) the sphere
    # hides part of the lit sky: darker than the open ground, not black
    assert 0.5 < img[8, 10, 0] < 0.9 and 0.5 < img[10, 8, 0] < 0.9


def test_light_lobes():
    light = one_light((0.0, 2.0, 0.0), (0.0, -1.0, 0.0), (4.0, 4.0, 4.0))
    x = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]])     # in front of it, behind it
    up = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    cos = 2.0 / np.sqrt(5.0)
    want = {"cosine": [4 * cos * cos / 5, 0.0], "hemisphere": [4 * cos / 5, 0.0],
            "isotropic": [4 * cos / 5, 4.0]}
    for lobe, w in want.items():
        E, _, _ = R.irradiance(x, up, R.Lighting(lights=light, lobe=lobe))
        np.testing.assert_allclose(E[:, 0], w, rtol=1e-6)
