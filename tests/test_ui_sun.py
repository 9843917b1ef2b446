"""The panel's distant sources: marked on the probe, toggled as one undoable
edit of the document's ``sun`` object, drawn in the 3D preview.

The probe is synthetic: a sky, a ground and a sun disk of known direction
and size, so what the marks say is checked against where the sun was put.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from envydepth_usd.annotations import SunParams, parse_annotations
from envydepth_usd.latlong import direction_to_uv, great_circle_distance, pixel_directions
from envydepth_usd.sun import angles_of_direction, direction_from_angles
from envydepth_usd.ui import model as m
from envydepth_usd.ui.suns import detect, source_marks

H, W = 128, 256
SUN = direction_from_angles(-40.0, 35.0)
SUN_ANGLE = 4.0


def sunny_probe():
    dirs = pixel_directions(H, W)
    rad = np.where(dirs[..., 1:2] > 0, [0.6, 0.8, 1.0], [0.3, 0.28, 0.25]).astype(np.float32)
    disk = great_circle_distance(dirs, SUN) <= np.radians(SUN_ANGLE / 2)
    rad[disk] = [3000.0, 2800.0, 2500.0]
    return rad


def annotations(layers=(), sun=None):
    doc = {"format": "envydepth-annotations", "version": 2, "probe": "p.exr",
           "layers": list(layers)}
    if sun is not None:
        doc["sun"] = sun
    return parse_annotations(doc)


GROUND = {"name": "ground", "primitive": {"type": "horizontal_plane", "height": -1.5},
          "strokes": [{"mode": "include", "radius_deg": 3.0, "points": [[0.2, 0.8], [0.8, 0.8]]}]}


@pytest.fixture(scope="module")
def detected():
    return detect(sunny_probe())


def test_the_sun_is_detected_where_it_was_put(detected):
    (s,) = detected
    assert np.degrees(great_circle_distance(np.asarray(s.direction), SUN)) < 0.5
    assert np.degrees(great_circle_distance(np.asarray(s.centroid), SUN)) < 0.5
    assert 0.1 < s.power_share < 1.0
    (mark,) = source_marks(annotations([GROUND]), detected)
    assert mark.distant and mark.why == "a DistantLight"
    u, v = direction_to_uv(SUN)
    assert (mark.u, mark.v) == pytest.approx((float(u), float(v)), abs=0.005)


def test_what_the_document_makes_of_it(detected):
    az, el = angles_of_direction(SUN)
    kept = source_marks(annotations([GROUND], {"keep_local": [{"azimuth": az + 1.0,
                                                               "elevation": el}]}), detected)
    assert not kept[0].distant and "keep_local" in kept[0].why
    off = source_marks(annotations([GROUND], {"detect": False}), detected)
    assert not off[0].distant and "detect" in off[0].why
    u, v = direction_to_uv(SUN)
    lamp = dict(GROUND, name="lamp", primitive={"type": "horizontal_plane", "height": 3.0},
                strokes=[{"mode": "include", "radius_deg": 1.0, "points": [[float(u), float(v)]]}])
    claimed = source_marks(annotations([GROUND, lamp]), detected)
    assert not claimed[0].distant and "'lamp'" in claimed[0].why
    # a distant layer's stroke over it does not keep it
    sky = dict(lamp, name="sky", primitive={"type": "distant"})
    assert source_marks(annotations([GROUND, sky]), detected)[0].distant
    pinned = source_marks(annotations([GROUND, lamp], {"sources": [
        {"azimuth": az, "elevation": el, "angle": SUN_ANGLE}]}), detected)
    assert pinned[0].distant and "sun.sources[0]" in pinned[0].why


def test_set_source_local_edits_keep_local_and_back():
    layers = (m.LayerState("ground", annotations([GROUND]).layers[0].primitive),)
    e = m.set_source_local(layers, None, SUN, True)
    assert e.before == e.after == layers and e.sun_before is None
    ((az, el),) = e.sun_after.keep_local
    assert np.degrees(great_circle_distance(direction_from_angles(az, el), SUN)) < 0.01
    # and back: the entry goes, an empty sun object with it
    back = m.set_source_local(layers, e.sun_after, SUN, False)
    assert back.sun_after is None
    # other settings stay
    kept = m.set_source_local(layers, SunParams(detect=True), SUN, True)
    assert kept.sun_after.detect is True
    assert m.set_source_local(layers, kept.sun_after, SUN, False).sun_after == SunParams(detect=True)


def test_the_document_holds_its_sun_object_through_edits_and_saves(tmp_path):
    src = tmp_path / "doc.json"
    doc_json = {"format": "envydepth-annotations", "version": 2, "probe": "p.exr",
                "layers": [GROUND], "sun": {"detect": True}}
    src.write_text(json.dumps(doc_json))
    from envydepth_usd.annotations import load_annotations
    doc = m.Document.from_annotations(load_annotations(src), path=src)
    assert doc.sun == SunParams(detect=True)
    e = m.set_source_local(doc.layers, doc.sun, SUN, True)
    doc.apply(e)
    assert doc.sun.keep_local and doc.to_annotations().sun == doc.sun
    other = m.Document.from_annotations(doc.to_annotations(), path=src)
    assert other.same_content(doc)
    doc.set_layers(e.before, "undo", sun=e.sun_before)
    assert doc.sun == SunParams(detect=True) and not other.same_content(doc)
    # a layer edit leaves the sun object alone
    doc.apply(m.set_colour(doc.layers, 0, (1, 2, 3)))
    assert doc.sun == SunParams(detect=True)


def test_an_invalid_direction_is_refused():
    with pytest.raises(ValueError, match="non-zero"):
        m.set_source_local((), None, [0.0, 0.0, 0.0], True)


# ------------------------------------------------------------------ Qt

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")


@pytest.fixture
def sunny_doc(tmp_path):
    from envydepth_usd.probe import write_probe_exr
    write_probe_exr(tmp_path / "sunny.exr", sunny_probe())
    path = tmp_path / "sunny.json"
    path.write_text(json.dumps({"format": "envydepth-annotations", "version": 1,
                                "probe": "sunny.exr", "layers": [GROUND]}))
    return path


@pytest.fixture(autouse=True)
def recovery_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("ENVYDEPTH_RECOVERY_DIR", str(tmp_path / "recovery"))


WAIT_MS = 120_000


def wait_3d(qtbot, panel):
    qtbot.waitUntil(lambda: panel.generations.latest == panel.preview3d_gen
                    and bool(panel.view.sources), timeout=WAIT_MS)


def test_the_probe_view_marks_the_sun_and_ctrl_click_toggles_it(qtbot, sunny_doc):
    from envydepth_usd.ui.panel import EnvyDepthPanel
    from envydepth_usd.ui.qt import Qt
    p = EnvyDepthPanel(preview_width=W, autosave_ms=100000)
    p.ask = lambda kind, text: "cancel"
    qtbot.addWidget(p)
    p.resize(1100, 560)
    p.show()
    try:
        assert p.open_path(str(sunny_doc)), p.last_error
        wait_3d(qtbot, p)
        (mark,) = p.view.sources
        assert mark.distant
        (sun,) = p.preview3d.suns                     # the 3D preview's DistantLight
        assert np.degrees(great_circle_distance(np.asarray(sun.direction), SUN)) < 1.0
        # drawn: yellow on the probe at the sun, a line toward it in 3D
        pos = p.view.pos_at(mark.u, mark.v)
        img = p.view.grab().toImage()
        ring = [img.pixelColor(int(pos.x() + dx), int(pos.y() + dy))
                for dx in range(-40, 41) for dy in range(-40, 41)]
        assert any(c.red() > 230 and c.green() > 200 and c.blue() < 80 for c in ring)
        (seg,) = p.preview3d.sun_segments(p.preview3d.width(), p.preview3d.height())
        assert seg is not None and np.hypot(*(seg[1] - seg[0])) > 10

        # hovering it says what it is and what Ctrl+click does
        qtbot.mouseMove(p.view, pos=pos.toPoint())
        assert "a DistantLight" in p.view.toolTip() and "keep it local" in p.view.toolTip()
        # a plain click paints; a Ctrl+click on the mark toggles the source instead
        n_strokes = sum(len(lay.strokes) for lay in p.doc.layers)
        qtbot.mouseClick(p.view, Qt.LeftButton, Qt.ControlModifier, pos.toPoint())
        assert sum(len(lay.strokes) for lay in p.doc.layers) == n_strokes
        assert p.doc.sun is not None and len(p.doc.sun.keep_local) == 1
        qtbot.waitUntil(lambda: p.generations.latest == p.preview3d_gen
                        and not p.view.sources[0].distant, timeout=WAIT_MS)
        assert p.preview3d.suns == ()                 # kept local: no DistantLight
        assert "keep_local" in p.view.sources[0].why

        # one undo step gives it back
        p.undo.undo()
        assert p.doc.sun is None
        qtbot.waitUntil(lambda: p.generations.latest == p.preview3d_gen
                        and p.view.sources[0].distant, timeout=WAIT_MS)
        assert len(p.preview3d.suns) == 1
        p.undo.redo()
        assert p.doc.sun.keep_local
        # a Ctrl+click away from the mark does nothing (and paints nothing)
        far = p.view.pos_at((mark.u + 0.3) % 1.0, 0.3).toPoint()
        qtbot.mouseClick(p.view, Qt.LeftButton, Qt.ControlModifier, far)
        assert p.undo.count() == 1
    finally:
        p.shutdown()
