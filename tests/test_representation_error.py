"""The two representations' irradiance error at receivers 0.3-1.5 m from
the probe against the synthetic scenes' truth (Room.irradiance): the street
canyon (facades, open sky, a low sun) and the box room."""

import numpy as np
import pytest

from envydepth_usd.emissive import EmissiveRepresentation
from envydepth_usd.lights import relative_errors
from envydepth_usd.representation_error import receivers, representation_errors, scene_case

from proxy_scenes import true_proxies

HEIGHT = 128


_CACHE = {}


def measure(name):
    """The case, its receivers and both representations' errors (computed
    once per module)."""
    if name not in _CACHE:
        import warnings
        with warnings.catch_warnings():
            # a few grazing facade pixels miss their plane (expected, counted)
            warnings.simplefilter("ignore")
            case = scene_case(name, HEIGHT)
        pts, nrm = receivers(case, 16)
        _CACHE[name] = case, pts, nrm, representation_errors(case, pts, nrm)
    return _CACHE[name]


@pytest.fixture(scope="module", params=["canyon", "room"])
def measured(request):
    return measure(request.param)


def test_receivers_spread_around_the_centre_in_the_clear(measured):
    case, pts, nrm, _ = measured
    r = np.linalg.norm(pts, axis=1)
    assert len(pts) == 16 and r.min() >= 0.3 and r.max() <= 1.5
    assert pts[:, 1].min() < -0.2 < 0.2 < pts[:, 1].max()      # below and above the centre
    assert (pts[:, 1] > case.scene.floor_y + 0.2).all()
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0)


def test_emissive_halves_the_lights_error_outdoors():
    """In the street canyon the emissive representation's RMS error is at
    most half the lights' (the sky through the parallax gaps beside the
    facades, the proxies' occlusion)."""
    _, _, _, res = measure("canyon")
    assert res.lights_error[1] > 0.002          # there is an error to halve
    assert res.emissive_error[1] <= 0.5 * res.lights_error[1], (res.emissive_error,
                                                                 res.lights_error)


@pytest.mark.xfail(strict=True, reason="in the closed room, its meshes welded, the emissive "
                   "representation's error is still 1.2-1.4x the lights' small one (0.3-0.5 % "
                   "RMS) at this probe's 256x128 (at 512x256 with 512-row truth: 0.95x): the "
                   "textures' resolution at the window's and the lamp's bright edges; "
                   "benchmarks/README.md, 'Welding the layers' meshes'")
def test_emissive_is_no_worse_in_the_room():
    _, _, _, res = measure("room")
    assert res.emissive_error[1] <= res.lights_error[1], (res.emissive_error, res.lights_error)


def test_true_geometry_proxies_are_within_half_a_percent(measured):
    """The measurement itself: proxies through the scene's true hits (one
    surface, no cracks), textured with the probe, the dome the true sky
    behind them (the scene without its facades): the tracer, the quadrature
    and the truth agree to 0.5 % RMS, well below the representations'
    differences; outdoors they halve the lights' error too."""
    case, pts, nrm, res = measured
    rep, _ = true_proxies(case.scene, HEIGHT)
    if case.name == "canyon":
        from dataclasses import replace
        sky = replace(case.scene, wall_xz=np.zeros((0, 2)), floor_y=case.scene.floor_y)
        behind = sky.render(HEIGHT, 2 * HEIGHT, supersample=2)[0]
        # the sun is the stage's DistantLight: take its pixels out of the dome
        sun = case.recon.suns[0].pixels if case.recon.suns else np.zeros(behind.shape[:2], bool)
        behind[sun] = case.recon.residual[sun]
        dome = np.where(rep.surfaces[0].pixels[..., None], behind, rep.dome)
        dome[sun] = case.recon.residual[sun]
        rep = EmissiveRepresentation(rep.surfaces, dome.astype(np.float32), rep.surfaces[0].pixels)
    ideal = representation_errors(case, pts, nrm, emissive=rep)
    np.testing.assert_allclose(ideal.truth, res.truth)
    print(case.name, "ideal", ideal.emissive_error, "emissive", res.emissive_error,
          "lights", res.lights_error)
    assert ideal.emissive_error[1] < 0.005, ideal.emissive_error
    if case.name == "canyon":
        assert ideal.emissive_error[1] <= 0.5 * res.lights_error[1]
    assert relative_errors(ideal.emissive, res.truth)[1] == ideal.emissive_error[1]


@pytest.mark.parametrize("name", ["canyon", "room"])
def test_the_traced_representation_is_the_probe_at_the_centre(name):
    """Traced from the probe centre through the probe's own pixel centres
    (nearest texels), the extracted emissive representation gives the
    probe's irradiance (its suns as DistantLights) for 512 normals within
    1e-3."""
    from envydepth_usd.emissive import emissive_representation
    from envydepth_usd.lights import fibonacci_directions
    from envydepth_usd.proxy_light import proxy_irradiance, proxy_scene
    from envydepth_usd.vpl import envmap_irradiance
    case, _, _, _ = measure(name)
    rec = case.recon
    probe = np.array(rec.radiance, dtype=np.float64)
    for s in rec.suns:
        probe[s.pixels] = s.fill
    nrm = fibonacci_directions(512)
    want = envmap_irradiance(probe, nrm)
    for s in rec.suns:
        want += np.maximum(nrm @ s.direction, 0)[:, None] * s.irradiance[None]
    scene = proxy_scene(emissive_representation(rec), filtering="nearest")
    got = proxy_irradiance(scene, np.zeros((1, 3)), nrm[None], suns=rec.suns, height=HEIGHT,
                           sun_samples=1)[0]
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-3 * want.max())
