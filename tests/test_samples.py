"""The bundled samples: documents that validate, extractions that select
what their annotations say."""

import json
import warnings

import numpy as np
import pytest

from envydepth_usd.annotations import load_annotations
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.pipeline import extract
from envydepth_usd.resources import SAMPLE_NAMES, sample_annotations, sample_dir


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_every_sample_document_validates_and_names_its_probe(name):
    ann = load_annotations(sample_annotations(name))
    assert ann.probe_path().is_file()
    assert ann.probe_path().parent == sample_dir(name)
    assert len(ann.layers) >= 3


def test_the_samples_with_a_captured_probe_carry_its_licence():
    for name in ("courtyard", "city"):
        text = (sample_dir(name) / "LICENSE.txt").read_text()
        assert "CC0" in text


@pytest.fixture(scope="module")
def city():
    """The city sample extracted as ``envydepth demo --sample city`` does,
    with every warning recorded."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EnvyDepthWarning)
        rec = extract(load_annotations(sample_annotations("city")))
    return rec, [str(w.message) for w in caught if issubclass(w.category, EnvyDepthWarning)]


def test_city_layers_are_all_non_empty_and_where_the_strokes_put_them(city):
    rec, caught = city
    assert not [m for m in caught if "selection is empty" in m], caught
    # the only warnings: pixels at the horizon beyond a layer's max_distance
    assert all("miss the" in m for m in caught), caught
    h, w = rec.owner.shape
    by_name = {lr.name: lr for lr in rec.layers}
    assert list(by_name) == ["ground", "buildings", "sky"]
    ground, buildings, sky = by_name.values()
    # the pad fills the lower part of the probe and never rises above the horizon
    assert ground.local[int(0.6 * h):].mean() > 0.97
    assert np.nonzero(ground.local)[0].min() >= int(0.49 * h)
    assert np.allclose(ground.vpls.positions[:, 1], -1.7)
    # the facades stand along the horizon, the sky holds the zenith
    rows = np.nonzero(buildings.local)[0]
    assert int(0.2 * h) <= rows.min() and rows.max() <= int(0.56 * h)
    assert sky.selection[: int(0.1 * h)].mean() > 0.97
    assert len(buildings.vpls) > 0.1 * h * w


def test_city_document_keeps_its_strokes_away_from_the_sun():
    """No stroke of the city sample comes within 8 degrees of the probe's
    brightest pixel (the sun), so no layer asks for it."""
    from envydepth_usd.imagefile import read_image
    from envydepth_usd.latlong import uv_to_direction
    doc = json.loads(sample_annotations("city").read_text())
    L, _ = read_image(sample_dir("city") / "city.exr")
    Y = L[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
    r, c = np.unravel_index(Y.argmax(), Y.shape)
    h, w = Y.shape
    sun = uv_to_direction((c + 0.5) / w, (r + 0.5) / h)
    for layer in doc["layers"]:
        for s in layer["strokes"]:
            pts = np.asarray(s["points"], float)
            if len(pts) > 1:            # along the segments too (none crosses the seam)
                t = np.linspace(0, 1, 20)[:, None, None]
                pts = (pts[:-1] * (1 - t) + pts[1:] * t).reshape(-1, 2)
            d = uv_to_direction(pts[:, 0], pts[:, 1])
            gap = np.degrees(np.arccos(np.clip(d @ sun, -1, 1))) - s["radius_deg"]
            assert gap.min() > 8.0, (layer["name"], s)


def test_city_sun_is_a_distant_light_that_no_layer_holds(city, tmp_path):
    """The city's sun (no stroke near it) comes out as the stage's
    DistantLight, within a degree of the brightest region, and none of
    its pixels is in a local layer."""
    from envydepth_usd import usd
    rec, _ = city
    (sun,) = rec.suns
    assert sun.origin == "detected" and 0.15 < sun.power_share < 0.4
    for lr in rec.local_layers:
        assert not (lr.local & sun.pixels).any(), lr.name
    Y = rec.radiance @ np.array([0.2126, 0.7152, 0.0722])
    h, w = Y.shape
    from envydepth_usd.latlong import great_circle_distance, pixel_directions
    r, c = np.unravel_index(Y.argmax(), Y.shape)
    assert np.degrees(great_circle_distance(pixel_directions(h, w)[r, c], sun.direction)) < 1.0
    stage = usd.write_stage(rec, tmp_path / "city.usdc", lights=64)
    (back,) = usd.read_stage(stage).suns
    np.testing.assert_allclose(back.direction, sun.direction, atol=1e-5)
    np.testing.assert_allclose(back.irradiance, sun.irradiance, rtol=1e-5)
    assert back.angle == pytest.approx(sun.angle, rel=1e-5)
