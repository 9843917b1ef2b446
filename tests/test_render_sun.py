"""The preview renderer's distant sources (the sun) against analytic answers."""

import numpy as np
import pytest

from envydepth_usd import render as R
from envydepth_usd.latlong import pixel_directions, pixel_solid_angles
from envydepth_usd.reconstruction import DistantSource


def sun(direction, angle=0.53, irr=(3.0, 2.0, 1.0)):
    d = np.asarray(direction, float)
    return DistantSource(direction=d / np.linalg.norm(d), angle=angle,
                         irradiance=np.asarray(irr, float))


def test_disk_samples_cover_the_cone_evenly():
    d = np.array([0.3, 0.8, -0.5])
    d /= np.linalg.norm(d)
    s = R.disk_samples(d, 10.0, 400)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0, rtol=1e-12)
    cos = s @ d
    half = np.radians(5.0)
    assert cos.min() >= np.cos(half) - 1e-12
    # equal solid angle per sample: the fraction inside a concentric cap is
    # its share of the cone's solid angle
    for frac in (0.25, 0.5, 0.75):
        inner = np.arccos(1 - frac * (1 - np.cos(half)))
        assert np.mean(cos > np.cos(inner)) == pytest.approx(frac, abs=2 / 400)
    # no side favoured: the mean direction is the axis
    m = s.mean(0)
    assert np.linalg.norm(np.cross(m, d)) < 1e-12
    assert len(R.disk_samples(d, 10.0, 5)) == 6            # pairs
    np.testing.assert_array_equal(R.disk_samples(d, 10.0, 1), d[None])
    np.testing.assert_array_equal(R.disk_samples(d, 0.0, 3), np.tile(d, (3, 1)))


@pytest.mark.parametrize("samples", [1, 16])
def test_receivers_facing_and_tilted_get_the_irradiance_times_the_cosine(samples):
    s = sun([0.2, 0.9, 0.3])
    normals = np.array([s.direction, [0, 1.0, 0], [1.0, 0, 0], [0.6, 0, -0.8]])
    x = np.zeros((len(normals), 3))
    E, E0, _ = R.irradiance(x, normals, R.Lighting(suns=[s], sun_samples=samples))
    want = np.maximum(normals @ s.direction, 0)[:, None] * s.irradiance
    # the disk's finite size: the mean of cos over a 0.53-degree disk is
    # 1 - 1e-5 of its centre's
    np.testing.assert_allclose(E, want, rtol=3e-5, atol=1e-12)
    np.testing.assert_array_equal(E, E0)
    assert E[3].sum() == 0.0                       # facing away


def test_grazing_receiver_sees_half_the_disk():
    """A normal perpendicular to the sun sees the half disk above its
    horizon: E = L * integral of the height over a half disk of angular
    radius a = L 2 a^3 / 3, with irradiance L pi a^2: E / irradiance =
    2 a / (3 pi)."""
    s = sun([0.0, 0.0, 1.0], angle=4.0, irr=(1.0, 1.0, 1.0))
    n = np.array([[0.0, 1.0, 0.0]])
    E, _, _ = R.irradiance(np.zeros((1, 3)), n, R.Lighting(suns=[s], sun_samples=1024))
    a = np.radians(2.0)
    assert E[0, 0] == pytest.approx(2 * a / (3 * np.pi), rel=0.03)
    # its centre alone: nothing
    E1, _, _ = R.irradiance(np.zeros((1, 3)), n, R.Lighting(suns=[s], sun_samples=1))
    assert E1[0, 0] == 0.0


def test_a_sphere_between_receiver_and_sun_casts_a_sharp_shadow():
    s = sun([0.0, 1.0, 0.0])
    blocker = R.TestSphere((0.0, 1.0, 0.0), 0.2)
    pts = np.array([[0.0, 0.0, 0.0],          # under the sphere: umbra
                    [0.5, 0.0, 0.0],          # beside it: lit
                    [0.2 + 0.01, 0.0, 0.0]])  # just outside the shadow's edge
    n = np.tile([0.0, 1.0, 0.0], (3, 1))
    E, E0, _ = R.irradiance(pts, n, R.Lighting(suns=[s]), [blocker])
    np.testing.assert_array_equal(E[0], 0.0)
    np.testing.assert_allclose(E[1:], E0[1:], rtol=1e-12)
    np.testing.assert_allclose(E0, np.tile(s.irradiance, (3, 1)), rtol=3e-5)
    # the shadow is parallel: the same offset under a higher blocker is
    # shadowed the same way (a point light would widen it)
    high = R.TestSphere((0.0, 5.0, 0.0), 0.2)
    Eh, _, _ = R.irradiance(pts, n, R.Lighting(suns=[s]), [high])
    np.testing.assert_array_equal(Eh > 0, E > 0)


def test_penumbra_matches_the_covered_share_of_the_disk():
    """A sphere centred on the sun's direction covers a concentric cap of
    the disk: the receiver keeps the uncovered share of its irradiance."""
    s = sun([0.0, 1.0, 0.0], angle=6.0, irr=(2.0, 2.0, 2.0))
    half = np.radians(3.0)
    D = 2.0
    for share in (0.3, 0.6):
        beta = np.arccos(1 - share * (1 - np.cos(half)))   # the occluder's angular radius
        blocker = R.TestSphere((0.0, D, 0.0), D * np.sin(beta))
        E, _, _ = R.irradiance(np.zeros((1, 3)), [[0.0, 1.0, 0.0]],
                               R.Lighting(suns=[s], sun_samples=256), [blocker])
        # cos over the disk is 1 within 1.4e-3 at 3 degrees
        assert E[0, 0] / 2.0 == pytest.approx(1 - share, abs=1 / 256 + 2e-3)


def test_a_sun_light_equals_its_pixels_in_the_dome():
    """A bright disk painted into a dome and the same energy as a distant
    source over the dome without it light the probe centre alike."""
    h, w = 256, 512
    dirs = pixel_directions(h, w)
    dw = pixel_solid_angles(h, w)
    d = np.array([0.4, 0.6, -0.7])
    d /= np.linalg.norm(d)
    disk = dirs @ d > np.cos(np.radians(1.5))
    sky = np.full((h, w, 3), 0.2)
    dome = sky.copy()
    dome[disk] += [500.0, 400.0, 300.0]
    irr = (dome - sky)[disk].T @ dw[disk]
    centroid = (dirs[disk] * dw[disk, None]).sum(0)
    s = DistantSource(centroid / np.linalg.norm(centroid), 3.0, irr)
    normals = np.array([d, [0, 1.0, 0], [0.0, 0.0, -1.0], [1.0, 0, 0]])
    x = np.zeros((len(normals), 3))
    a, _, _ = R.irradiance(x, normals, R.Lighting(dome=dome, samples=None))
    b, _, _ = R.irradiance(x, normals, R.Lighting(dome=sky, samples=None, suns=[s]))
    np.testing.assert_allclose(b, a, rtol=2e-3)


def test_render_shows_a_parallel_sun_shadow_on_the_ground():
    """Through the camera: the shadow catcher is dark exactly where the
    sphere hides the sun (an independent ray-sphere test per pixel), the
    sphere's point facing the sun shows rho E / pi."""
    d = np.array([0.6, 0.8, 0.0])
    s = sun(d, irr=(4.0, 4.0, 4.0))
    ball = R.TestSphere((0.0, -0.5, 0.0), 0.3, (0.5, 0.5, 0.5))
    scene = R.Scene([ball], ground=-1.0)
    sky = np.full((16, 32, 3), 0.1)
    cam = R.Camera((0.0, 3.0, 0.01), (0.0, -1.0, 0.0), 40.0)      # looking straight down
    size = 81
    img = R.render(scene, R.Lighting(suns=[s], sun_samples=1), cam, sky, size, size).reshape(-1, 3)
    eye, dirs = R.camera_rays(cam, size, size)
    t, obj = R.intersect_scene(eye, dirs, scene)
    ground = obj == 1
    p = eye + np.where(ground, t, 0.0)[:, None] * dirs
    oc = p - np.asarray(ball.centre)
    b = oc @ d
    shadow = (b * b - ((oc * oc).sum(1) - ball.radius ** 2) > 0) & (b < 0)
    assert (ground & shadow).sum() > 100 and (ground & ~shadow).sum() > 1000
    np.testing.assert_array_equal(img[ground & shadow], 0.0)
    np.testing.assert_allclose(img[ground & ~shadow], 0.1)
    # the shadow lies toward -x, away from the sun, beyond the sphere's foot
    assert p[ground & shadow, 0].max() < -0.05
    # the sphere's point facing the sun, seen from above: brightest, rho E / pi
    on_ball = obj == 0
    assert img[on_ball, 0].max() == pytest.approx(0.5 * 4.0 / np.pi, rel=2e-3)


def test_paint_suns_gives_back_the_irradiance_at_the_direction():
    from envydepth_usd.preview import paint_suns
    h, w = 128, 256
    dw = pixel_solid_angles(h, w)
    sky = np.full((h, w, 3), 0.3)
    for angle in (0.53, 6.0):                     # under a pixel, and several pixels wide
        s = sun([0.5, 0.4, -0.6], angle=angle)
        out = paint_suns(sky, [s])
        added = out - sky
        np.testing.assert_allclose((added * dw[..., None]).sum((0, 1)), s.irradiance, rtol=1e-12)
        dirs = pixel_directions(h, w)[added[..., 0] > 0]
        assert np.degrees(np.arccos((dirs @ s.direction).min())) < max(angle / 2, 1.0)
    np.testing.assert_array_equal(paint_suns(sky, []), sky)


def test_preview_panels_light_the_test_scene_with_the_sun():
    """Both panels get the stage's sun (the spheres' sunlit sides), and
    with no local lights they are the same lighting."""
    from envydepth_usd.lights import LightSet
    from envydepth_usd.preview import PreviewInput, render_panels
    sky = np.full((32, 64, 3), 0.2)
    none = LightSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int),
                    np.zeros(0, int))
    s = sun([0.3, 0.8, 0.2], irr=(30.0, 30.0, 30.0))
    with_sun = render_panels(PreviewInput(sky, sky, none, -1.0, "local", [s]), 64, 40)
    without = render_panels(PreviewInput(sky, sky, none, -1.0, "local"), 64, 40)
    for a, b in zip(with_sun, without):
        assert a.max() > 5 * b.max()              # the spheres' sunlit sides
    # with no local lights the two panels are the same lighting
    np.testing.assert_allclose(with_sun[0], with_sun[1], rtol=0.05, atol=1e-3)
