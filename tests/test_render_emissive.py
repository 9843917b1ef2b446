"""The preview renderer's reflection lobes and its emissive panel against
closed forms and the synthetic scene itself."""

import numpy as np
import pytest

from envydepth_usd import render as R
from envydepth_usd import synthetic
from envydepth_usd.lights import LightSet
from envydepth_usd.proxy_light import proxy_scene, trace_radiance

from proxy_scenes import true_proxies


def test_phong_lobe_directions_have_the_lobes_mean_cosine():
    """Drawn from (m + 1) / (2 pi) cos^m, cos a has mean (m + 1) / (m + 2)."""
    r = np.array([[0.0, 0.6, 0.8]])
    for m in (10.0, 150.0):
        d, valid = R.lobe_directions(r, r, m, 512)
        np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
        assert (d[0] @ r[0]).mean() == pytest.approx((m + 1) / (m + 2), rel=2e-3)
        assert valid.all()
    d, valid = R.lobe_directions(r, r, 0.0)
    assert d.shape == (1, 1, 3) and valid.all()


def test_a_uniform_environment_is_reflected_at_the_lobes_reflectance():
    L = np.full((32, 64, 3), 2.0)
    lighting = R.Lighting(environment=L)
    n = np.array([[0.0, 0.0, 1.0]])
    for gloss in (0.0, 80.0):
        s = R.TestSphere((0, 0, 0), 1.0, (0, 0, 0), mirror=0.7, gloss=gloss)
        out = R.reflection(n, n, n, s, lighting)
        np.testing.assert_allclose(out, 0.7 * 2.0, rtol=1e-9)


def test_a_mirror_reflects_the_environment_along_the_reflected_ray():
    rng = np.random.default_rng(4)
    env = rng.uniform(0.1, 3.0, size=(32, 64, 3))
    n = np.array([[0.0, 0.6, 0.8]])
    v = np.array([[0.0, 0.0, 1.0]])
    s = R.TestSphere((0, 0, 0), 1.0, (0, 0, 0), mirror=0.9)
    out = R.reflection(n, n, v, s, R.Lighting(environment=env))
    r = 2 * (n @ v.T) * n - v
    from envydepth_usd.latlong import direction_to_uv
    u, vv = direction_to_uv(r[0])
    np.testing.assert_allclose(out[0], 0.9 * env[int(vv * 32), int(u * 64)], rtol=1e-12)


def test_a_glossy_highlight_of_a_point_light():
    """A point light on the reflected ray, facing the receiver: mirror (m +
    1) / (2 pi) I / d^2 (its irradiance at normal incidence times the lobe's
    peak), over a black environment."""
    n = np.array([[0.0, 0.0, 1.0]])
    d = 2.0
    lights = LightSet(positions=np.array([[0.0, 0.0, d]]), axes=np.array([[0.0, 0.0, -1.0]]),
                      intensity=np.array([[3.0, 3.0, 3.0]]), counts=np.array([1]),
                      labels=np.array([0]))
    m = 40.0
    s = R.TestSphere((0, 0, 0), 1.0, (0, 0, 0), mirror=0.5, gloss=m)
    out = R.reflection(np.zeros((1, 3)), n, n, s,
                       R.Lighting(environment=np.zeros((8, 16, 3)), lights=lights))
    np.testing.assert_allclose(out[0], 0.5 * (m + 1) / (2 * np.pi) * 3.0 / d ** 2, rtol=1e-9)


@pytest.fixture(scope="module")
def room_proxies():
    room = synthetic.box_room()
    rep, probe = true_proxies(room, 128)
    return room, rep, probe


def test_the_mirror_sees_the_room_with_parallax(room_proxies):
    """On the emissive panel a mirror sphere away from the centre shows
    what the room itself shows along the reflected rays (the synthetic
    scene traced from the sphere's points), not the probe's view from the
    centre as plain IBL does."""
    room, rep, probe = room_proxies
    scene = R.default_scene(room.floor_y)
    mirror = next(i for i, s in enumerate(scene.spheres) if s.mirror > 0 and s.gloss == 0)
    cam = R.default_camera(scene)
    eye, d = R.camera_rays(cam, 96, 60)
    t, obj = R.intersect_scene(eye, d, scene)
    sel = obj == mirror
    s = scene.spheres[mirror]
    p = eye + t[sel, None] * d[sel]
    n = (p - np.asarray(s.centre)) / s.radius
    r = d[sel] - 2 * (d[sel] * n).sum(1, keepdims=True) * n
    tt, sid, hit = room.trace(p, r)
    truth = room.radiance_at(hit, sid, r)
    proxies = proxy_scene(rep)
    img = R.render(scene, R.Lighting(proxies=proxies, environment=proxies.dome), cam, probe,
                   96, 60).reshape(-1, 3)
    got = img[sel] / s.mirror
    # away from the lamp's and the window's edges (texture resolution)
    calm = np.abs(truth - np.median(truth, axis=0)).max(1) < 1.0
    assert calm.sum() > 50
    err = np.abs(got[calm] - truth[calm]).mean() / truth[calm].mean()
    assert err < 0.03
    # plain IBL is off by the parallax
    ibl = R.render(scene, R.Lighting(dome=probe, environment=probe), cam, probe, 96, 60)
    ibl_err = np.abs(ibl.reshape(-1, 3)[sel][calm] / s.mirror - truth[calm]).mean() / truth[calm].mean()
    assert ibl_err > 3 * err


def test_the_emissive_panel_matches_the_rooms_true_irradiance(room_proxies):
    """Diffuse receivers on the emissive panel: the sampled estimate of the
    true-geometry proxies against the room's true irradiance there."""
    room, rep, probe = room_proxies
    proxies = proxy_scene(rep)
    pts = np.array([[0.5, -0.8, 0.3], [-0.7, 0.2, -0.6], [0.0, -1.2, 1.0]])
    nrm = np.array([[0.0, 1.0, 0.0], [0.6, 0.0, 0.8], [-0.5, 0.5, -0.70710678]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    truth = np.array([room.irradiance(x, nn[None], height=256)[0] for x, nn in zip(pts, nrm)])
    E, _, _ = R.irradiance(pts, nrm, R.Lighting(proxies=proxies))
    np.testing.assert_allclose(E, truth, rtol=0.06)
    # and the mirror's trace from the centre is the probe
    d = np.array([[0.3, -0.5, 0.8]])
    from envydepth_usd.latlong import direction_to_uv
    u, v = direction_to_uv(d[0])
    np.testing.assert_allclose(trace_radiance(proxies, np.zeros(3), d)[0],
                               probe[int(v * 128), int(u * 256)], rtol=0.05)
