"""VPL radiometry (docs/formats/output-stage.md) against closed forms."""

import numpy as np
import pytest

from envydepth_usd.reconstruction import VPLSet
from envydepth_usd.vpl import envmap_irradiance, make_vpls, vpl_irradiance


def test_energy_compensation_is_exact_at_the_centre_for_a_tilted_surface():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = -d + 0.4 * rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[(n * -d).sum(1) < 0.1] = -d[(n * -d).sum(1) < 0.1]      # facing the probe
    t = rng.uniform(0.5, 5, 50)
    L = rng.uniform(0, 3, (50, 3))
    dw = rng.uniform(1e-4, 1e-3, 50)
    v = make_vpls(d, t, n, L, dw, np.zeros((50, 2), int))
    cos = (n * -d).sum(1)
    np.testing.assert_allclose(v.intensity, L * (dw * t * t / cos)[:, None])
    # irradiance at the centre, any normal: the same as the pixels' own
    normals = rng.normal(size=(20, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    want = np.maximum(normals @ d.T, 0) @ (L * dw[:, None])
    np.testing.assert_allclose(vpl_irradiance(v, np.zeros(3), normals), want, rtol=1e-10)


def test_single_vpl_irradiance_is_the_inverse_square_cosine_law():
    v = VPLSet(positions=np.array([[0.0, 2.0, 0.0]]), normals=np.array([[0.0, -1.0, 0.0]]),
               intensity=np.array([[4.0, 4.0, 4.0]]), radiance=np.ones((1, 3)),
               solid_angle=np.ones(1), distance=np.ones(1), pixels=np.zeros((1, 2), int))
    x = np.array([[1.0, 0.0, 0.0]])
    up = np.array([[0.0, 1.0, 0.0]])
    d2 = 5.0
    cos = 2.0 / np.sqrt(5.0)
    np.testing.assert_allclose(vpl_irradiance(v, x, up)[0, 0], 4.0 * cos * cos / d2)
    np.testing.assert_allclose(vpl_irradiance(v, x, -up), 0.0)          # facing away


def test_uniform_dome_irradiance_is_pi_L():
    rad = np.full((64, 128, 3), 2.0)
    E = envmap_irradiance(rad, [[0, 1, 0], [1, 0, 0]])
    np.testing.assert_allclose(E, np.pi * 2.0, rtol=1e-3)


def test_point_light_factors_are_the_inverse_square_law():
    from envydepth_usd.vpl import point_light_factors
    x = np.zeros((1, 3))
    nx = np.array([[0.0, 1.0, 0.0]])
    d, tilt = 2.5, 0.6
    # a light straight above, facing down: 1 / d^2
    y = np.array([[0.0, d, 0.0]])
    down = np.array([[0.0, -1.0, 0.0]])
    assert point_light_factors(x, nx, y, down)[0, 0] == pytest.approx(1 / d ** 2)
    # off the normal by tilt, its axis tilted by tilt again from the receiver
    y = np.array([[d * np.sin(tilt), d * np.cos(tilt), 0.0]])
    axis = np.array([[-np.sin(2 * tilt), -np.cos(2 * tilt), 0.0]])
    want = np.cos(tilt) * np.cos(tilt) / d ** 2
    assert point_light_factors(x, nx, y, axis)[0, 0] == pytest.approx(want)
    assert point_light_factors(x, nx, y, axis, "hemisphere")[0, 0] == pytest.approx(
        np.cos(tilt) / d ** 2)
    # facing away: nothing from the one-sided lobes, 1 / d^2 cos from the isotropic one
    assert point_light_factors(x, nx, y, -axis)[0, 0] == 0.0
    assert point_light_factors(x, nx, y, -axis, "hemisphere")[0, 0] == 0.0
    assert point_light_factors(x, nx, y, -axis, "isotropic")[0, 0] == pytest.approx(
        np.cos(tilt) / d ** 2)
    # below the receiver's horizon: nothing
    assert point_light_factors(x, nx, -y, axis, "isotropic")[0, 0] == 0.0
    with pytest.raises(ValueError, match="unknown lobe"):
        point_light_factors(x, nx, y, axis, "spot")
