"""The whole extraction against synthetic scenes of known geometry.

The truth comes from :mod:`envydepth_usd.synthetic`, which renders a probe by
ray casting known surfaces and can render the same scene from any other point
(so the true irradiance away from the probe centre is known).
"""

import warnings

import numpy as np
import pytest

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.errors import EnvyDepthWarning, InputError
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array
from envydepth_usd.vpl import envmap_irradiance, vpl_irradiance

H, W = 256, 512
AXES = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]], float)


def run(room, doc, h=H, w=W, **kw):
    rad, t, sid = room.render(h, w, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(parse_annotations(doc), probe=probe_from_array(rad), **kw)
    return rec, t, sid


@pytest.fixture(scope="module")
def box():
    room = synthetic.box_room()
    rec, t, sid = run(room, synthetic.room_annotation(room, window_distance=3.0))
    return room, rec, t, sid


@pytest.fixture(scope="module")
def polygon():
    room = synthetic.polygon_room()
    rec, t, sid = run(room, synthetic.room_annotation(room))
    return room, rec, t, sid


def stage_irradiance(rec, points, normals):
    E = envmap_irradiance(rec.residual, normals)
    for lr in rec.layers:
        if len(lr.vpls):
            E = E + vpl_irradiance(lr.vpls, points, normals)
    return E


def rel_dist_err(lr, t):
    r, c = lr.vpls.pixels.T
    return np.abs(lr.vpls.distance - t[r, c]) / t[r, c], r, c


def test_plane_vpls_sit_on_the_true_surface(box):
    room, rec, t, sid = box
    truth = {"floor": synthetic.FLOOR, "ceiling": synthetic.CEILING, "lamp": synthetic.CEILING,
             "window": 2 + room.windows[0].wall}
    for name, surf in truth.items():
        lr = next(l for l in rec.layers if l.name == name)
        err, r, c = rel_dist_err(lr, t)
        on = sid[r, c] == surf
        assert on.mean() > 0.97, name                      # the selection found the surface
        assert err[on].max() < 1e-9, name                  # exact where the surface is right
        assert np.percentile(err, 99) < 0.01, name         # within 1% for 99% of all VPLs


def test_selections_match_the_true_regions(box):
    room, rec, t, sid = box
    for name, truth in [("floor", sid == synthetic.FLOOR), ("walls", sid >= 2)]:
        lr = next(l for l in rec.layers if l.name == name)
        iou = (lr.selection & truth).sum() / (lr.selection | truth).sum()
        assert iou > 0.9, (name, iou)


def test_centre_irradiance_is_the_probes_for_any_normal(box):
    room, rec, t, sid = box
    rng = np.random.default_rng(3)
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    E_probe = envmap_irradiance(rec.radiance, n)
    E_stage = stage_irradiance(rec, np.zeros(3), n)
    np.testing.assert_allclose(E_stage, E_probe, rtol=1e-4, atol=1e-6 * E_probe.max())


@pytest.mark.parametrize("point", [(0.5, 0.0, 0.0), (0.0, -0.5, 0.8), (-0.6, 0.3, -0.6),
                                   (0.3, 0.2, 0.9), (-0.7, -0.4, 0.4)])
def test_local_lighting_beats_ibl_away_from_the_centre(box, point):
    room, rec, t, sid = box
    x = np.asarray(point)
    assert 0.5 <= np.linalg.norm(x) <= 1.2
    E_true = room.irradiance(x, AXES, height=256)
    E_ibl = envmap_irradiance(rec.radiance, AXES)
    E_local = stage_irradiance(rec, x, AXES)
    err_ibl = np.abs(E_ibl - E_true).mean()
    err_local = np.abs(E_local - E_true).mean()
    assert err_local <= err_ibl / 3.0, (err_local, err_ibl)


def true_wall_distance(room, azimuth):
    """Horizontal distance to the room's polygon along an azimuth."""
    d = np.stack([np.sin(azimuth), np.zeros_like(azimuth), np.cos(azimuth)], axis=-1)
    t, sid, _ = synthetic.Room(floor_y=-1e9, ceiling_y=1e9, wall_xz=room.wall_xz).trace(np.zeros(3), d)
    return t


def test_extrusion_recovers_a_non_rectangular_room(polygon):
    room, rec, t, sid = polygon
    walls = next(l for l in rec.layers if l.name == "walls")
    az = walls.geometry["foot_azimuths"].astype(float)
    rho = walls.geometry["foot_distances"].astype(float)
    truth = true_wall_distance(room, az)
    err = np.abs(rho - truth) / truth
    assert len(az) > 0.9 * W                      # a foot at nearly every azimuth
    assert err.max() < 0.03, err.max()
    e, r, c = rel_dist_err(walls, t)
    on = sid[r, c] >= 2
    assert on.mean() > 0.97
    assert np.percentile(e[on], 99) < 0.03


def test_outdoor_ground_and_distant_sky():
    room = synthetic.outdoor_scene()
    doc = synthetic.room_annotation(room)
    rec, t, sid = run(room, doc, 128, 256)
    ground, sky = rec.layers
    assert ground.name == "floor" and sky.name == "sky" and not sky.is_local
    err, r, c = rel_dist_err(ground, t)
    assert (sid[r, c] == synthetic.FLOOR).mean() > 0.97
    assert np.median(err) < 1e-9
    # The residual holds the sky and nothing of the ground's VPLs.
    assert (rec.residual[ground.local] == 0).all()
    np.testing.assert_array_equal(rec.residual[~ground.local], rec.radiance[~ground.local])


def annotated(layers, probe="p.exr"):
    return parse_annotations({"format": "envydepth-annotations", "version": 1, "probe": probe,
                              "layers": layers})


def test_missed_rays_and_max_distance_go_back_to_the_distant_part():
    rad, _, _ = synthetic.box_room().render(64, 128)
    # The whole lower half as a floor, with a max distance that cuts the far part.
    ann = annotated([{"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5,
                                                     "max_distance": 3.0},
                      "strokes": [{"mode": "include", "radius_deg": 40,
                                   "points": [[0.25, 0.75], [0.75, 0.75]]}]}])
    with pytest.warns(EnvyDepthWarning, match="miss the horizontal_plane or lie beyond max_distance"):
        rec = extract(ann, probe=probe_from_array(rad))
    lr = rec.layers[0]
    assert lr.missed > 0 and lr.missed == lr.selection.sum() - len(lr.vpls)
    assert lr.vpls.distance.max() <= 3.0
    missed = lr.selection & ~lr.local
    np.testing.assert_array_equal(rec.residual[missed], rec.radiance[missed])


def test_empty_selection_warns():
    rad, _, _ = synthetic.box_room().render(32, 64)
    ann = annotated([{"name": "ghost", "primitive": {"type": "horizontal_plane", "height": -1},
                      "strokes": [{"mode": "exclude", "radius_deg": 5, "points": [[0.5, 0.9]]}]}])
    with pytest.warns(EnvyDepthWarning, match=r"'ghost'.*empty.*no include stroke"):
        rec = extract(ann, probe=probe_from_array(rad))
    assert rec.vpl_count() == 0
    np.testing.assert_array_equal(rec.residual, rec.radiance)


def test_extrusion_without_contact_is_an_error():
    rad, _, _ = synthetic.box_room().render(64, 128)
    ann = annotated([
        {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5},
         "strokes": [{"mode": "include", "radius_deg": 2, "points": [[0.5, 0.97]]},
                     {"mode": "exclude", "radius_deg": 10, "points": [[0.1, 0.8], [0.9, 0.8]]}]},
        {"name": "walls", "primitive": {"type": "extrusion", "reference": "floor"},
         "strokes": [{"mode": "include", "radius_deg": 2, "points": [[0.2, 0.5], [0.3, 0.5]]},
                     {"mode": "exclude", "radius_deg": 3,
                      "points": [[0.01, 0.6], [0.5, 0.6], [0.99, 0.6]]}]}])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        with pytest.raises(InputError, match=r"layers\[1\] \('walls'\).*never touches its reference"):
            extract(ann, probe=probe_from_array(rad))


def test_vertical_plane_around_the_probe_is_an_error():
    rad = np.full((32, 64, 3), 0.5, np.float32)
    ann = annotated([{"name": "ring", "primitive": {"type": "vertical_plane", "distance": 2},
                      "strokes": [{"mode": "include", "radius_deg": 3, "points": [[0.1, 0.5]]}]}])
    with pytest.raises(InputError, match=r"'ring'.*surrounds the probe"):
        extract(ann, probe=probe_from_array(rad))


def test_real_probe_ground_plane_and_distant_sky(courtyard_exr):
    """Debian blender-data's CC0 courtyard through the pipeline."""
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.probe import read_probe
    from envydepth_usd.resources import sample_annotations
    ann = load_annotations(sample_annotations("courtyard"))
    probe = read_probe(courtyard_exr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(ann, probe=probe)
    ground = rec.layers[0]
    h, w = rec.owner.shape
    rows = np.nonzero(ground.local)[0]
    # The paving is the lower part of the image; the ground never rises above the horizon.
    assert ground.local[int(0.8 * h):].mean() > 0.9
    assert rows.min() >= h // 2
    assert np.allclose(ground.vpls.positions[:, 1], -1.6)
    # Energy at the centre is conserved for the real probe too.
    n = AXES
    np.testing.assert_allclose(stage_irradiance(rec, np.zeros(3), n),
                               envmap_irradiance(rec.radiance, n), rtol=1e-4)


def test_exact_engine_on_a_large_probe_is_a_clear_input_error():
    rad = np.full((128, 256, 3), 0.5, np.float32)
    ann = annotated([{"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1},
                      "strokes": [{"mode": "include", "radius_deg": 3, "points": [[0.5, 0.9]]}]}])
    with pytest.raises(InputError, match=r"--selection exact.*256x128.*sub-sampled"):
        extract(ann, probe=probe_from_array(rad), engine="exact")


def test_extrusion_can_hang_from_a_ceiling(polygon):
    room, _, _, _ = polygon
    doc = synthetic.room_annotation(room)
    for lay in doc["layers"]:
        if lay["name"] == "walls":
            lay["primitive"]["reference"] = "ceiling"
    rec, t, sid = run(room, doc)
    walls = next(l for l in rec.layers if l.name == "walls")
    az = walls.geometry["foot_azimuths"].astype(float)
    rho = walls.geometry["foot_distances"].astype(float)
    truth = true_wall_distance(room, az)
    assert len(az) > 0.9 * W
    assert (np.abs(rho - truth) / truth).max() < 0.03
    e, r, c = rel_dist_err(walls, t)
    on = sid[r, c] >= 2
    assert np.percentile(e[on], 99) < 0.03
