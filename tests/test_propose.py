"""``propose``: a whole annotation document from the probe and the camera
height, against scenes of known geometry (:mod:`envydepth_usd.synthetic`)
and on blender-data's real probes."""

import json
import warnings

import numpy as np
import pytest

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array
from envydepth_usd.propose import propose
from envydepth_usd.vpl import envmap_irradiance, vpl_irradiance

H, W = 256, 512
AXES = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]], float)
#: Receivers 0.3 to 1.5 m from the probe, inside every room below.
RECEIVERS = np.array([(0.3, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, -0.5, 0.8), (-0.6, 0.3, -0.6),
                      (0.3, 0.2, 0.9), (-0.7, -0.4, 0.4), (1.2, -0.3, -0.6), (-0.2, 0.6, 1.2),
                      (0.9, -0.9, 0.6), (0.0, 0.9, -0.4)])


def proposed(scene, h=H):
    """Render the scene, propose with its true camera height, extract."""
    rad, t, sid = scene.render(h, 2 * h, supersample=2)
    with pytest.warns(EnvyDepthWarning) as record:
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


def errors(scene, rec):
    """Mean absolute irradiance error over the six axes at each receiver:
    the stage's and plain IBL's."""
    assert (np.linalg.norm(RECEIVERS, axis=1) >= 0.3).all()
    assert (np.linalg.norm(RECEIVERS, axis=1) <= 1.5).all()
    E_ibl = envmap_irradiance(rec.radiance, AXES)
    out = []
    for x in RECEIVERS:
        E_true = scene.irradiance(x, AXES, height=128)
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
