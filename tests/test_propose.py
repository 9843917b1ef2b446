"""``propose``: a whole annotation document from the probe and the camera
height, against scenes of known geometry (:mod:`envydepth_usd.synthetic`)
and on blender-data's real probes."""

import json
import warnings

import numpy as np
import pytest

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.errors import EnvyDepthWarning, InputError
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array, read_probe
from envydepth_usd.propose import decide_scene, propose
from envydepth_usd.vpl import envmap_irradiance, vpl_irradiance

H, W = 256, 512
AXES = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]], float)
#: Receivers 0.3 to 1.5 m from the probe, inside every room below.
RECEIVERS = np.array([(0.3, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, -0.5, 0.8), (-0.6, 0.3, -0.6),
                      (0.3, 0.2, 0.9), (-0.7, -0.4, 0.4), (1.2, -0.3, -0.6), (-0.2, 0.6, 1.2),
                      (0.9, -0.9, 0.6), (0.0, 0.9, -0.4)])


def proposed(scene, h=H, rad=None):
    """Render the scene (unless ``rad``), propose with its true camera
    height, extract."""
    if rad is None:
        rad, _, _ = scene.render(h, 2 * h, supersample=2)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always", EnvyDepthWarning)
        prop = propose(rad, -scene.floor_y)
        rec = extract(parse_annotations(prop.document), probe=probe_from_array(rad))
    messages = [str(w.message) for w in record]
    return prop, rec, messages


def stage_irradiance(rec, x, normals):
    E = envmap_irradiance(rec.residual, normals)
    for lr in rec.layers:
        if len(lr.vpls):
            E = E + vpl_irradiance(lr.vpls, x, normals)
    for s in rec.suns:          # a DistantLight: irradiance times the cosine
        E = E + np.maximum(normals @ np.asarray(s.direction), 0.0)[:, None] * np.asarray(s.irradiance)
    return E


def errors(scene, rec, receivers=RECEIVERS, truth_height=128):
    """Mean absolute irradiance error over the six axes at each receiver:
    the stage's and plain IBL's."""
    assert (np.linalg.norm(receivers, axis=1) >= 0.3).all()
    assert (np.linalg.norm(receivers, axis=1) <= 1.5).all()
    E_ibl = envmap_irradiance(rec.radiance, AXES)
    out = []
    for x in np.asarray(receivers, dtype=np.float64):
        E_true = scene.irradiance(x, AXES, height=truth_height)
        out.append((np.abs(stage_irradiance(rec, x, AXES) - E_true).mean(),
                    np.abs(E_ibl - E_true).mean()))
    return np.array(out)


@pytest.fixture(scope="module")
def box():
    scene = synthetic.box_room()
    return (scene,) + proposed(scene)


def test_box_room_proposal_beats_ibl_by_half(box):
    scene, prop, rec, messages = box
    assert prop.scene == "interior"
    err = errors(scene, rec)
    assert err[:, 0].sum() <= 0.5 * err[:, 1].sum(), err
    assert (err[:, 0] <= err[:, 1]).all(), err


def test_box_room_floor_is_the_given_height_and_the_ceiling_within_ten_percent(box):
    scene, prop, rec, messages = box
    layers = {lay["name"]: lay for lay in prop.document["layers"]}
    assert layers["floor"]["primitive"] == {"type": "horizontal_plane", "height": scene.floor_y}
    c = layers["ceiling"]["primitive"]["height"]
    assert c == prop.ceiling.height
    assert abs(c - scene.ceiling_y) <= 0.1 * scene.ceiling_y, c
    assert prop.ceiling.low <= scene.ceiling_y <= prop.ceiling.high
    # and the warning says so, with the range
    said = [m for m in messages if m.startswith("ceiling: estimated")]
    assert len(said) == 1 and f"{c:.2f} m" in said[0] and f"{prop.ceiling.low:.2f}-" in said[0]
    assert layers["walls"]["primitive"] == {"type": "extrusion", "reference": "floor"}


def test_cli_writes_a_valid_document_beside_nothing_else(tmp_path):
    from envydepth_usd.cli import main
    from envydepth_usd.probe import write_probe_exr
    rad, _, _ = synthetic.box_room().render(64, 128)
    probe = tmp_path / "probes" / "room.exr"
    probe.parent.mkdir()
    write_probe_exr(probe, rad)
    out = tmp_path / "docs" / "room.json"
    out.parent.mkdir()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        assert main(["-q", "propose", str(probe), "--camera-height", "1.5", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["probe"] == "../probes/room.exr"
    ann = parse_annotations(doc, source=str(out))
    assert ann.probe_path().resolve() == probe.resolve()
    assert [lay.name for lay in ann.layers] == ["floor", "ceiling", "walls"]
    assert sorted(p.name for p in out.parent.iterdir()) == ["room.json"]


@pytest.mark.parametrize("args, what", [
    (["--camera-height", "0"], "--camera-height"),
    (["--camera-height", "nan"], "--camera-height"),
    (["--camera-height", "1.5", "-o", "PROBE"], "the output is the probe"),
    (["--camera-height", "1.5", "-o", "x.usda"], "ending in .json"),
])
def test_cli_bad_input_is_one_error_line(tmp_path, capsys, args, what):
    from envydepth_usd.cli import main
    from envydepth_usd.probe import write_probe_exr
    probe = tmp_path / "room.exr"
    write_probe_exr(probe, synthetic.box_room().render(32, 64)[0])
    args = [str(probe) if a == "PROBE" else str(tmp_path / a) if a.endswith(".usda") else a
            for a in args]
    assert main(["-q", "propose", str(probe)] + args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and what in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["room.exr"]


@pytest.fixture(scope="module")
def polygon():
    scene = synthetic.polygon_room()
    return (scene,) + proposed(scene)


def test_polygon_room_walls_are_extruded_to_the_true_outline(polygon):
    """The pentagonal room needs the extrusion: the walls' foot follows the
    true outline within 3 %, and the lighting beats IBL by half."""
    scene, prop, rec, messages = polygon
    walls = next(lr for lr in rec.layers if lr.name == "walls")
    assert walls.layer.primitive.type == "extrusion"
    az = walls.geometry["foot_azimuths"].astype(float)
    rho = walls.geometry["foot_distances"].astype(float)
    d = np.stack([np.sin(az), np.zeros_like(az), np.cos(az)], axis=-1)
    truth, _, _ = synthetic.Room(floor_y=-1e9, ceiling_y=1e9, wall_xz=scene.wall_xz).trace(np.zeros(3), d)
    assert len(az) > 0.9 * W
    assert np.percentile(np.abs(rho - truth) / truth, 95) < 0.03
    err = errors(scene, rec)
    assert err[:, 0].sum() <= 0.5 * err[:, 1].sum(), err
    assert (err[:, 0] <= err[:, 1]).all(), err


def test_polygon_room_heights(polygon):
    scene, prop, rec, messages = polygon
    floor, ceiling = (lr.layer.primitive.params["height"] for lr in rec.layers[:2])
    assert floor == scene.floor_y
    assert abs(ceiling - scene.ceiling_y) <= 0.1 * scene.ceiling_y, ceiling


def test_street_canyon_proposal_beats_ibl():
    """Outdoors: ground, facades on it, the sky distant, the sun a
    DistantLight (no stroke touches it); the error at every receiver that
    sees the sun (a metre toward +X the sunlit facade hides it; the stage's
    proxies would too, the irradiance sum here does not) is below plain
    IBL's. The sun's disk is a pixel wide: the probe is rendered with 4 x 4
    rays a pixel and the truth at 512 rows."""
    canyon = synthetic.canyon_probe(H)
    scene = canyon.scene
    prop, rec, messages = proposed(scene, rad=canyon.radiance)
    assert prop.scene == "exterior" and prop.ceiling is None
    assert [lr.name for lr in rec.layers] == ["ground", "facades", "sky"]
    assert rec.layers[0].layer.primitive.params["height"] == scene.floor_y
    assert len(rec.suns) == 1
    np.testing.assert_allclose(rec.suns[0].direction, scene.sun.unit(), atol=0.01)
    err = errors(scene, rec, receivers=[(-0.3, 0, 0), (-1.5, 0, 0), (0.5, 0, 0), (0, 1.5, 0),
                                        (0, -1.0, 0), (0, 0, 1.0), (0, 0, -1.5), (-0.7, 0.7, 0.7)],
                 truth_height=512)
    assert (err[:, 0] < err[:, 1]).all(), err
    assert err[:, 0].sum() < 0.5 * err[:, 1].sum(), err


@pytest.mark.parametrize("name, scene, layers", [
    ("interior.exr", "interior", ["floor", "ceiling", "walls"]),
    ("courtyard.exr", "exterior", ["ground", "roof", "facades", "sky"]),
])
def test_real_probes_give_documents_that_extract_without_empty_layers(name, scene, layers):
    """blender-data's probes (1024 x 512): the rule tells the hotel room from
    the courtyard (whose porch roof is over the probe), and every proposed
    layer owns pixels (the extraction at 512 x 256)."""
    from conftest import blender_world
    probe = read_probe(blender_world(name))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always", EnvyDepthWarning)
        prop = propose(probe.radiance, 1.5, probe=name)
    assert prop.scene == scene and decide_scene(probe.radiance)[0] == scene
    assert [lay["name"] for lay in prop.document["layers"]] == layers
    assert [str(w.message).split(":")[0] for w in record] == [layers[1]]     # the ceiling's, the roof's
    assert prop.ceiling.low <= prop.ceiling.height <= prop.ceiling.high
    small = probe.radiance.reshape(256, 2, 512, 2, 3).mean(axis=(1, 3))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always", EnvyDepthWarning)
        rec = extract(parse_annotations(prop.document), probe=probe_from_array(small))
    said = [str(w.message) for w in record]
    assert not [m for m in said if "empty" in m], said
    for lr in rec.layers:
        assert lr.selection.sum() > 0.01 * small.shape[0] * small.shape[1], lr.name
    if scene == "interior":
        # its lamps, which the sun rule finds, stay local: a cap of the layer around each
        from envydepth_usd.sun import candidate_regions
        lamps = candidate_regions(small)
        assert lamps and rec.suns == []
        assert all((rec.owner[m] >= 0).mean() > 0.9 for m in lamps)


def test_the_scene_can_be_forced():
    rad, _, _ = synthetic.box_room().render(64, 128)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        prop = propose(rad, 1.5, scene="exterior")
    assert prop.scene == "exterior" and decide_scene(rad)[0] == "interior"
    assert prop.document["layers"][0]["name"] == "ground"
    with pytest.raises(InputError, match="--scene"):
        propose(rad, 1.5, scene="garden")


def test_row_runs_are_the_wrapped_runs():
    from envydepth_usd.propose.painting import row_runs
    rng = np.random.default_rng(5)
    for _ in range(200):
        row = rng.random(int(rng.integers(1, 30))) < rng.random()
        runs = row_runs(row)
        covered = np.zeros(row.size, dtype=int)
        for start, length in runs:
            covered[(start + np.arange(length)) % row.size] += 1
        np.testing.assert_array_equal(covered, row.astype(int))      # each True once
        # maximal: no run is followed or preceded by a True pixel
        if not row.all():
            for start, length in runs:
                assert not row[(start - 1) % row.size] and not row[(start + length) % row.size]


@pytest.mark.parametrize("centre", [(0.3, 0.5), (0.01, 0.3), (0.6, 0.93)])
def test_region_strokes_stay_inside_by_the_margin_and_cover_the_inside(centre):
    """A cap of 30 degrees (across the seam, near the pole): the rasterised
    strokes stay ``margin`` inside it (less a pixel), and cover every pixel
    deeper than ``margin + 1.75 radius``."""
    from envydepth_usd.latlong import great_circle_distance, pixel_directions, uv_to_direction
    from envydepth_usd.propose.painting import region_strokes
    from envydepth_usd.strokes import rasterize_strokes
    from envydepth_usd.annotations import parse_annotations as parse
    h, w = 128, 256
    c = uv_to_direction(*centre)
    ang = np.degrees(great_circle_distance(pixel_directions(h, w), c))
    region = ang <= 30.0
    strokes = region_strokes(region, "include", 2.0, 2.0)
    doc = parse({"format": "envydepth-annotations", "version": 1, "probe": "p.exr",
                 "layers": [{"name": "a", "primitive": {"type": "distant"}, "strokes": strokes}]})
    painted = rasterize_strokes(doc.layers[0].strokes, h, w) > 0
    depth = 30.0 - ang                 # the cap's own depth, analytic
    pixel = 180.0 / h
    assert painted.any() and (depth[painted] >= 2.0 - pixel).all()
    assert painted[depth >= 2.0 + 1.75 * 2.0 + pixel].all()


def test_latitude_ring_goes_all_the_way_round():
    from envydepth_usd.annotations import parse_annotations as parse
    from envydepth_usd.latlong import row_latitudes
    from envydepth_usd.propose.painting import latitude_ring
    from envydepth_usd.strokes import rasterize_strokes
    h, w = 90, 180
    doc = parse({"format": "envydepth-annotations", "version": 1, "probe": "p.exr",
                 "layers": [{"name": "a", "primitive": {"type": "distant"},
                             "strokes": [latitude_ring("exclude", 2.0, -6.0)]}]})
    painted = rasterize_strokes(doc.layers[0].strokes, h, w) < 0
    lat = np.degrees(row_latitudes(h))
    np.testing.assert_array_equal(painted.all(axis=1), np.abs(lat + 6.0) <= 2.0)
    np.testing.assert_array_equal(painted.any(axis=1), np.abs(lat + 6.0) <= 2.0)


@pytest.mark.parametrize("room", [synthetic.box_room(), synthetic.polygon_room(),
                                  synthetic.box_room(ceiling_y=2.4, half_x=4.0)])
def test_the_ceiling_estimate_from_the_true_regions(room):
    """On the true floor, wall and ceiling pixels the estimate is the true
    height (within the contacts' half-row quantisation) and its range holds it."""
    from envydepth_usd.propose import estimate_ceiling
    _, _, sid = room.render(128, 256)
    est = estimate_ceiling(sid >= 2, sid == synthetic.FLOOR, sid == synthetic.CEILING, -room.floor_y)
    assert not est.assumed and est.columns == 256
    assert abs(est.height - room.ceiling_y) <= 0.03 * room.ceiling_y, est
    assert est.low - 0.01 <= room.ceiling_y <= est.high + 0.01, est


def test_demo_runs_the_sample_from_its_proposal(tmp_path, capsys):
    """``envydepth demo --propose``: the room from its proposal (the camera
    height from its hand annotation's floor), beside what the hand
    annotation's run writes."""
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.cli import main
    from envydepth_usd.propose.files import camera_height_of
    from envydepth_usd.resources import sample_annotations
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        assert main(["-q", "demo", "--propose", "--no-preview", "-o", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    textures = ("room_proposal_residual.", "room_proposal_filled.", "room_proposal_emissive.")
    assert [n for n in names if not n.startswith(textures)] == [
        "room_proposal.json", "room_proposal.usdc", "room_proposal_distance.png",
        "room_proposal_selections.png"]
    assert all(any(n.startswith(t) for n in names) for t in textures)
    doc = load_annotations(tmp_path / "room_proposal.json")
    hand = load_annotations(sample_annotations("room"))
    assert doc.probe_path().resolve() == hand.probe_path().resolve()
    assert doc.layers[0].primitive.params["height"] == -camera_height_of(hand) == -1.5
    out = capsys.readouterr().out
    assert "room_proposal.usdc" in out
    n = sum(n.startswith(textures[1:]) for n in names)          # filled dome + layers
    assert f"(and the {n} textures of the emissive representation)" in out


def test_a_surface_the_probe_does_not_show_is_no_layer():
    """A uniform grey probe outdoors: nothing is sky, so no sky layer (it
    would be empty); every layer left has an include stroke and owns pixels."""
    rad = np.full((64, 128, 3), 0.5, np.float32)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always", EnvyDepthWarning)
        prop = propose(rad, 1.5, scene="exterior")
        rec = extract(parse_annotations(prop.document), probe=probe_from_array(rad))
    names = [lay["name"] for lay in prop.document["layers"]]
    assert "sky" not in names and names[0] == "ground"
    assert not [w for w in record if "empty" in str(w.message)]
    assert all(lr.selection.any() for lr in rec.layers)


def test_a_probe_whose_size_is_no_multiple_of_the_work_grid():
    """1000 x 500 is reduced to 332 x 166 (2:1, like the probe)."""
    room = synthetic.box_room()
    rad, _, _ = room.render(500, 1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        prop = propose(rad, 1.5)
    assert prop.labels.shape == (166, 332)
    assert abs(prop.ceiling.height - room.ceiling_y) <= 0.1 * room.ceiling_y
