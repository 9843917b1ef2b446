"""Light-budget reduction (envydepth_usd.lights) against the full VPL set.

The truth is the VPL set itself (``vpl.vpl_irradiance``, an independent
brute-force sum checked against closed forms in test_vpl.py), on the
synthetic box room extracted at 128 x 64.
"""

import warnings

import numpy as np
import pytest

from envydepth_usd import lights as L
from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array
from envydepth_usd.reconstruction import VPLSet
from envydepth_usd.vpl import vpl_irradiance


@pytest.fixture(scope="module")
def room_vpls():
    room = synthetic.box_room()
    rad, _, _ = room.render(64, 128, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(parse_annotations(synthetic.room_annotation(room, window_distance=3.0)),
                      probe=probe_from_array(rad))
    sets = [lr.vpls for lr in rec.local_layers if len(lr.vpls)]
    pts, nrm = L.receivers_in_front(sets, 128)
    centre_n = L.fibonacci_directions(128)
    E_c = sum(vpl_irradiance(v, np.zeros(3), centre_n) for v in sets)
    E_r = sum(vpl_irradiance(v, pts, nrm) for v in sets)
    return sets, pts, nrm, centre_n, E_c, E_r


def _reduce(sets, budget):
    shares = L.allocate_budget(sets, budget)
    return L.LightSet.concatenate([L.reduce_vpls(v, b) for v, b in zip(sets, shares)])


@pytest.mark.parametrize("budget, centre_max, receiver_max", [
    (256, 0.10, 0.12),      # measured 0.073 / 0.080 at this resolution
    (1024, 0.01, 0.015),    # measured 0.0049 / 0.0085
])
def test_reduction_matches_the_vpls_in_front_of_the_surfaces(room_vpls, budget, centre_max,
                                                              receiver_max):
    sets, pts, nrm, centre_n, E_c, E_r = room_vpls
    assert len(pts) >= 64                  # the receivers really fill the room
    r = np.linalg.norm(pts, axis=1)
    assert r.min() >= 0.3 and r.max() <= 1.5
    lights = _reduce(sets, budget)
    assert len(lights) == budget
    c_max, c_rms = L.relative_errors(L.light_irradiance(lights, np.zeros(3), centre_n), E_c)
    r_max, r_rms = L.relative_errors(L.light_irradiance(lights, pts, nrm), E_r)
    assert c_max < centre_max and r_max < receiver_max
    assert c_rms < centre_max / 3 and r_rms < receiver_max / 3


def test_the_yardstick_matters(room_vpls):
    """Lights emitting uniformly into the front hemisphere (a SphereLight whose
    focus is ignored) with the same intensities are far off away from the
    centre: the cosine lobe is what makes the match."""
    sets, pts, nrm, centre_n, E_c, E_r = room_vpls
    lights = _reduce(sets, 1024)
    r_max, _ = L.relative_errors(L.light_irradiance(lights, pts, nrm, lobe="hemisphere"), E_r)
    assert r_max > 0.3
    # and total power is not preserved by design: the cluster intensity follows
    # the light toward the probe, so tilted clusters differ from sum(I)
    total = sum(v.intensity.sum(0) for v in sets)
    assert not np.allclose(lights.intensity.sum(0), total, rtol=1e-3)


def test_more_lights_is_better(room_vpls):
    sets, pts, nrm, _, _, E_r = room_vpls
    errs = [L.relative_errors(L.light_irradiance(_reduce(sets, b), pts, nrm), E_r)[1]
            for b in (64, 256, 1024)]
    assert errs[0] > errs[1] > errs[2]


def test_reduction_is_deterministic_and_a_partition(room_vpls):
    v = room_vpls[0][2]                        # the floor
    a = L.reduce_vpls(v, 100)
    b = L.reduce_vpls(VPLSet(**{k: np.array(getattr(v, k)) for k in v.__dataclass_fields__}), 100)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    assert len(a) == 100 and a.counts.sum() == len(v)
    np.testing.assert_array_equal(np.bincount(a.labels), a.counts)
    np.testing.assert_allclose(np.linalg.norm(a.axes, axis=1), 1.0)


def test_small_sets_and_degenerate_input():
    assert len(L.reduce_vpls(VPLSet.empty(), 10)) == 0
    one = VPLSet(positions=np.array([[0.0, -1.0, 0.0]] * 3), normals=np.array([[0, 1.0, 0]] * 3),
                 intensity=np.ones((3, 3)), radiance=np.ones((3, 3)), solid_angle=np.ones(3),
                 distance=np.ones(3), pixels=np.zeros((3, 2), int))
    lights = L.reduce_vpls(one, 10)          # identical VPLs cannot be split
    assert len(lights) == 1
    np.testing.assert_allclose(lights.intensity, [[3.0, 3.0, 3.0]])
    np.testing.assert_allclose(lights.positions, [[0.0, -1.0, 0.0]])


def test_allocate_budget():
    def vs(n, scale):
        p = np.tile([[0.0, -1.0, 0.0]], (n, 1))
        return VPLSet(p, np.tile([[0, 1.0, 0]], (n, 1)), np.full((n, 3), scale), np.ones((n, 3)),
                      np.ones(n), np.ones(n), np.zeros((n, 2), int))
    sets = [vs(1000, 1.0), vs(1000, 3.0), vs(5, 100.0), VPLSet.empty()]
    out = L.allocate_budget(sets, 400)
    assert sum(out) == 400 and out[3] == 0
    assert out[2] == 5                       # capped at its VPL count
    assert abs(out[1] - 3 * out[0]) <= 2     # otherwise by irradiance at the centre
    assert L.allocate_budget(sets, 2) == [1, 1, 1, 0]      # one per non-empty layer at least
    assert L.allocate_budget(sets, 10 ** 6) == [1000, 1000, 5, 0]


def test_palette_keeps_luminance(room_vpls):
    lights = _reduce(room_vpls[0], 300)
    pal = L.palette(lights, 0.05, size=4)
    assert len(np.unique(pal.colours, axis=0)) <= 4
    q = L.LEVEL_RATIO
    assert np.all(pal.scales >= q ** -0.5 - 1e-9) and np.all(pal.scales <= q ** 0.5 + 1e-9)
    got = pal.intensity(0.05)
    np.testing.assert_allclose(got @ L.LUMINANCE, lights.intensity @ L.LUMINANCE, rtol=1e-9)
    # colour is approximated: a few prototypes are close but not exact
    def chroma(x):
        return x / x.sum(1, keepdims=True)

    assert np.abs(chroma(got) - chroma(lights.intensity)).max() < 0.1
    # a renderer that ignores the scale: each light within a factor q, the total ~exact
    flat = got / (pal.scales ** 2)[:, None]
    ratio = (flat @ L.LUMINANCE) / (lights.intensity @ L.LUMINANCE)
    assert ratio.min() >= 1 / q - 1e-9 and ratio.max() <= q + 1e-9
    assert (flat @ L.LUMINANCE).sum() / (lights.intensity @ L.LUMINANCE).sum() == \
        pytest.approx(1.0, abs=0.03)


def test_cosine_lobe_closed_form():
    lights = L.LightSet(np.array([[0.0, 2.0, 0.0]]), np.array([[0.0, -1.0, 0.0]]),
                        np.array([[4.0, 4.0, 4.0]]), np.ones(1, int), np.zeros(0, int))
    x = np.array([[1.0, 0.0, 0.0]])
    cos = 2.0 / np.sqrt(5.0)
    np.testing.assert_allclose(L.light_irradiance(lights, x, [[0, 1.0, 0]])[0, 0],
                               4.0 * cos * cos / 5.0)
    np.testing.assert_allclose(L.light_irradiance(lights, x, [[0, 1.0, 0]], lobe="hemisphere")[0, 0],
                               4.0 * cos / 5.0)
    np.testing.assert_allclose(L.light_irradiance(lights, x, [[0, -1.0, 0]]), 0.0)


def test_far_grazing_ground_keeps_its_light():
    """A ground patch 30-60 m away is seen at cos(theta) ~ 0.03-0.05; a cluster
    of it must still give the centre its full irradiance (a fixed clamp on
    cos(theta_c) used to halve it)."""
    az = np.linspace(-0.3, 0.3, 40)
    dist = np.linspace(30.0, 60.0, 30)
    A, D = np.meshgrid(az, dist)
    p = np.stack([D.ravel() * np.sin(A.ravel()), np.full(A.size, -1.6),
                  D.ravel() * np.cos(A.ravel())], axis=1)
    n = np.tile([0.0, 1.0, 0.0], (len(p), 1))
    v = VPLSet(p, n, np.ones((len(p), 3)) * 50.0, np.ones((len(p), 3)), np.ones(len(p)),
               np.linalg.norm(p, axis=1), np.zeros((len(p), 2), int))
    for budget in (1, 8):
        lights = L.reduce_vpls(v, budget)
        d = np.linalg.norm(lights.positions, axis=1)
        cos = -np.einsum("ij,ij->i", lights.axes, lights.positions) / d
        got = (lights.intensity[:, 0] * cos / d ** 2).sum()
        dv = np.linalg.norm(p, axis=1)
        want = (50.0 * (1.6 / dv) / dv ** 2).sum()
        assert got == pytest.approx(want, rel=1e-9)


def test_cluster_radii_are_their_surface_area(room_vpls):
    v = room_vpls[0][2]                                   # the floor
    one_each = L.reduce_vpls(v, len(v))
    d = np.linalg.norm(v.positions, axis=1)
    cos = -np.einsum("ij,ij->i", v.normals, v.positions) / d
    area = v.solid_angle * d * d / cos
    np.testing.assert_allclose(np.sort(np.pi * one_each.radii ** 2), np.sort(area), rtol=1e-9)
    few = L.reduce_vpls(v, 10)
    assert np.pi * (few.radii ** 2).sum() == pytest.approx(area.sum(), rel=1e-9)
