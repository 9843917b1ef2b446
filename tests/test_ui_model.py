"""The panel's Qt-free parts: document edits, validation, recovery files,
display transform, the propagation engine. No QApplication here."""

from __future__ import annotations

import json

import numpy as np
from pathlib import Path

import pytest

from envydepth_usd import colour, synthetic
from envydepth_usd.annotations import Primitive, Stroke, parse_annotations
from envydepth_usd.errors import AnnotationError, InputError
from envydepth_usd.latlong import pixel_solid_angles
from envydepth_usd.probe import write_probe_exr
from envydepth_usd.selection import partition
from envydepth_usd.selection import SelectionSession
from envydepth_usd.ui import display, files
from envydepth_usd.ui import model as m
from envydepth_usd.ui import words
from envydepth_usd.ui.engine import PropagationEngine

FLOOR = Primitive("horizontal_plane", {"height": -1.5})


def layers(*names):
    return tuple(m.LayerState(n, FLOOR, (), m.PALETTE[i]) for i, n in enumerate(names))


def test_edits_are_before_after_snapshots_and_validated():
    ls = layers("floor")
    e = m.add_stroke(ls, 0, Stroke("include", 2.0, ((0.1, 0.8),)))
    assert e.before == ls and len(e.after[0].strokes) == 1
    e2 = m.add_layer(e.after)
    assert [l.name for l in e2.after] == ["floor", "layer"]
    assert e2.after[1].colour != e2.after[0].colour
    with pytest.raises(AnnotationError, match="duplicate layer name 'floor'") as err:
        m.rename_layer(e2.after, 1, "floor")
    assert err.value.where == "layers[1].name"
    with pytest.raises(AnnotationError, match="becomes USD prim name"):
        m.rename_layer(layers("a b", "c"), 1, "a_b")
    with pytest.raises(AnnotationError, match="past the end"):
        m.move_layer(ls, 0, -1)
    ext = m.set_primitive(e2.after, 1, Primitive("extrusion", {"reference": "floor"})).after
    with pytest.raises(AnnotationError, match="comes later"):
        m.move_layer(ext, 1, -1)
    with pytest.raises(AnnotationError, match="used by 'layer'") as err:
        m.remove_layer(ext, 0)         # the layer standing on it is named
    assert words.artist_message(err.value.where, err.value.detail, err.value.layer_names) \
        .startswith("Layer 'floor': used by 'layer' (the extrusion's reference)")
    renamed = m.rename_layer(ext, 0, "ground").after
    assert renamed[1].primitive.params == {"reference": "ground"}


def test_primitive_fields_are_parsed_with_the_documents_rules():
    assert m.parse_primitive_fields("horizontal_plane", {"height": " -2 ", "max_distance": ""}) == \
        Primitive("horizontal_plane", {"height": -2.0})
    assert m.parse_primitive_fields("vertical_plane", {"distance": "3", "max_distance": "9"}) == \
        Primitive("vertical_plane", {"distance": 3.0, "max_distance": 9.0})
    assert m.parse_primitive_fields("distant", {"height": "junk"}) == Primitive("distant", {})
    for ptype, fields, where, text in (
            ("horizontal_plane", {"height": "0"}, "height", "must not be zero"),
            ("horizontal_plane", {"height": ""}, "height", "required by horizontal_plane"),
            ("vertical_plane", {"distance": "-1"}, "distance", "greater than 0"),
            ("vertical_plane", {"distance": "inf"}, "distance", "finite"),
            ("vertical_plane", {"distance": "1", "max_distance": "x"}, "max_distance", "'x'")):
        with pytest.raises(AnnotationError, match=text) as err:
            m.parse_primitive_fields(ptype, fields)
        assert err.value.where == where


def test_stroke_at_measures_on_the_sphere():
    near_pole = Stroke("include", 2.0, ((0.1, 0.01), (0.12, 0.01)))
    equator = Stroke("include", 2.0, ((0.5, 0.5), (0.52, 0.5)))
    # at v = 0.01 (1.8 degrees from the pole) u = 0.6, half the world away in u, is 3.6 degrees off
    assert m.stroke_at([equator, near_pole], 0.6, 0.01, tolerance_deg=2.0) == 1
    assert m.stroke_at([equator, near_pole], 0.51, 0.5, tolerance_deg=0.5) == 0
    assert m.stroke_at([equator], 0.6, 0.5, tolerance_deg=1.0) is None


def test_document_probe_path_is_relative_to_where_it_is_saved(tmp_path):
    doc = m.Document(probe=tmp_path / "probes" / "a.exr", layers=layers("floor"))
    ann = doc.to_annotations(source=tmp_path / "docs" / "a.json")
    assert ann.probe == "../probes/a.exr"
    assert ann.probe_path().resolve() == (tmp_path / "probes" / "a.exr").resolve()
    assert doc.to_annotations().probe == str(tmp_path / "probes" / "a.exr")
    seen = []
    doc.changed.connect(seen.append)
    doc.apply(m.add_layer(doc.layers))
    assert seen == ["Add layer layer"] and doc.dirty


def test_recovery_round_trip_keeps_strokes_and_colours(tmp_path, monkeypatch):
    monkeypatch.setenv("ENVYDEPTH_RECOVERY_DIR", str(tmp_path / "rec"))
    probe = tmp_path / "p.exr"
    write_probe_exr(probe, np.ones((8, 16, 3), np.float32))
    doc = m.Document(probe=probe, layers=layers("floor", "sky"))
    doc.apply(m.add_stroke(doc.layers, 1, Stroke("exclude", 1.5, ((0.3, 0.2),))))
    doc.apply(m.set_colour(doc.layers, 0, (1, 2, 3)))
    path = files.write_recovery(doc)
    assert files.find_recovery(probe) == path
    back = files.load_recovery(path)
    assert back.layers == doc.layers and back.probe == probe.resolve()
    (tmp_path / "bad.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(InputError, match="not an EnvyDepth recovery file"):
        files.load_recovery(tmp_path / "bad.json")
    files.discard_recovery(doc)
    assert files.find_recovery(probe) is None


def test_revisions_name_contents_so_undo_returns_to_the_saved_one():
    doc = m.Document(probe=None, layers=layers("floor"))
    saved = doc.revision
    doc.mark_saved()
    edit = m.add_stroke(doc.layers, 0, Stroke("include", 2.0, ((0.1, 0.8),)))
    doc.apply(edit)
    edited = doc.revision
    assert doc.dirty and edited != saved
    doc.set_layers(edit.before, "undo", saved)            # what undo does
    assert not doc.dirty and doc.layers == layers("floor")
    other = m.add_layer(doc.layers)
    doc.apply(other)                                      # a new edit after the undo
    assert doc.dirty and doc.revision not in (saved, edited)
    doc.set_layers(other.before, "undo", saved)
    doc.set_layers(edit.after, "redo", edited)
    assert doc.dirty and doc.revision == edited


def test_recovery_holding_the_opened_content_is_not_offered(tmp_path, monkeypatch):
    monkeypatch.setenv("ENVYDEPTH_RECOVERY_DIR", str(tmp_path / "rec"))
    probe = tmp_path / "p.exr"
    write_probe_exr(probe, np.ones((8, 16, 3), np.float32))
    stroke = Stroke("include", 1.5, ((0.3, 0.8), (0.4, 0.8)))
    opened = m.Document(probe=probe.resolve(), layers=layers("floor"))
    opened.apply(m.add_stroke(opened.layers, 0, stroke))
    # the same content (e.g. a stroke erased, autosaved, then undone): removed
    path = files.write_recovery(opened)
    assert files.find_recovery(probe, opened) is None
    assert not path.exists()
    # a stroke fewer, or another colour: offered
    erased = m.Document(probe=probe.resolve(), layers=layers("floor"))
    files.write_recovery(erased)
    assert files.find_recovery(probe, opened) == path
    recoloured = m.Document(probe=probe.resolve(), layers=opened.layers)
    recoloured.apply(m.set_colour(recoloured.layers, 0, (1, 2, 3)))
    files.write_recovery(recoloured)
    assert files.find_recovery(probe, opened) == path
    # an unreadable one is offered (opening it says why), not removed
    path.write_text("{")
    assert files.find_recovery(probe, opened) == path and path.exists()


def test_display_is_reinhard_then_the_ocio_view():
    rad, _, _ = synthetic.box_room().render(32, 64)
    disp = display.default_display()
    img = display.display_image(rad, 0.0, disp, "Un-tone-mapped", reinhard=True)
    ref = colour.tonemapped_preview(rad, 0.0, solid_angle=pixel_solid_angles(32, 64))
    assert np.abs(img.astype(int) - ref.astype(int)).max() <= 1      # same operator, same curve
    brighter = display.display_image(rad, 1.0, disp, "Un-tone-mapped")
    assert brighter.mean() > img.mean() + 5
    aces = display.display_image(rad, 0.0, disp, display.default_view(disp, reinhard=False),
                                 reinhard=False)
    assert aces.shape == img.shape and not np.array_equal(aces, img)
    assert display.default_view(disp, True) == "Un-tone-mapped"
    assert display.decimate(np.ones((800, 1600, 3), np.float32), 512).shape == (200, 400, 3)


def test_engine_follows_edits_like_a_fresh_session():
    rad, _, _ = synthetic.box_room().render(48, 96)
    params = {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200, "epsilon": 1e-4}
    eng = PropagationEngine(rad, params, preview_width=96)
    a = Stroke("include", 4.0, ((0.2, 0.85), (0.4, 0.85)))
    b = Stroke("exclude", 4.0, ((0.2, 0.5), (0.4, 0.5)))
    c = Stroke("include", 4.0, ((0.5, 0.15),))

    def fresh(strokes):
        ses = SelectionSession(rad, len(strokes), params, preview_width=96)
        for k, s in enumerate(strokes):
            ses.set_strokes(k, s)
        return partition(ses.update())

    for state in ([(a,)], [(a, b)], [(a,)], [(a,), (c,)], [(c,), (a,)], [(c,)]):
        np.testing.assert_array_equal(eng.owner(state), fresh(state), err_msg=str(state))
    assert (eng.owner([]) == -1).all()
    ann = parse_annotations({"format": "envydepth-annotations", "version": 1, "probe": "x",
                             "layers": [{"name": "floor", "primitive": FLOOR.to_dict(),
                                         "strokes": [a.to_dict(), b.to_dict()]}]})
    res = eng.preview3d(ann, eng.preview([(a, b)]))
    assert len(res.points) > 50 and res.point_colour.dtype == np.uint8
    np.testing.assert_allclose(res.points[:, 1], -1.5, atol=1e-4)
    assert res.outlines and np.allclose(res.outlines[0].points[:, 1], -1.5)


def test_messages_name_layers_and_fields_as_the_panel_shows_them():
    names = ["floor", "ceiling", "walls"]
    assert words.field_words("layers[2].primitive.reference", names) == "Layer 'walls': reference"
    assert words.field_words("layers[1].primitive.max_distance", names) == \
        "Layer 'ceiling': max distance"
    assert words.field_words("layers[0].strokes[3].radius_deg", names) == \
        "Layer 'floor': stroke 4 brush radius"
    assert words.field_words("layers[7]", names) == "Layer 8"            # beyond the list
    assert words.field_words("max_distance") == "max distance"
    assert words.field_words(None) == ""
    assert words.artist_message("layers[2].primitive.reference",
                                "reference 'ceiling' is layers[1], which comes later", names) == \
        "Layer 'walls': reference: reference 'ceiling' is layer 'ceiling', which comes later"
    # an edit's error carries the names of the document its path indexes
    ls = layers("floor", "walls")
    ext = m.set_primitive(ls, 1, Primitive("extrusion", {"reference": "floor"})).after
    with pytest.raises(AnnotationError) as err:
        m.move_layer(ext, 1, -1)
    assert err.value.where == "layers[0].primitive.reference"       # the loader's own path
    text = words.artist_message(err.value.where, err.value.detail, err.value.layer_names)
    assert text.startswith("Layer 'walls': reference: reference 'floor' is layer 'floor', "
                           "which comes later"), text
    assert "layers[" not in text


def test_layer_colours_go_into_the_document_and_come_back():
    ls = (m.LayerState("floor", FLOOR, (), (18, 52, 86)),)
    assert ls[0].to_layer().colour == "#123456"
    doc = m.Document(probe=Path("/tmp/p.exr"), layers=ls)
    ann = doc.to_annotations()
    assert ann.layers[0].colour == "#123456" and ann.required_version() == 2
    back = m.Document.from_annotations(ann)
    assert back.layers[0].colour == (18, 52, 86)
    # a document without colours gets the palette by position
    plain = m.Document.from_annotations(ann.__class__(probe="p.exr", layers=(
        ann.layers[0].__class__("a", FLOOR), ann.layers[0].__class__("b", FLOOR))))
    assert [lay.colour for lay in plain.layers] == [m.PALETTE[0], m.PALETTE[1]]


def test_exclude_strokes_of_another_layer():
    inc = Stroke("include", 2.0, ((0.1, 0.1), (0.2, 0.1)))
    exc = Stroke("exclude", 1.0, ((0.5, 0.5),))
    ls = (m.LayerState("floor", FLOOR, (Stroke("include", 3.0, ((0.1, 0.9),)),), m.PALETTE[0]),
          m.LayerState("ceiling", FLOOR, (inc, exc), m.PALETTE[1]))
    e = m.exclude_strokes_of(ls, 0, 1)
    assert e.after[0].strokes[1:] == (Stroke("exclude", 2.0, inc.points),)   # includes only
    assert e.after[1] == ls[1]
    with pytest.raises(AnnotationError, match="already exclude"):
        m.exclude_strokes_of(e.after, 0, 1)                 # twice adds nothing


def test_the_stroke_tile_fills_exactly_the_seeded_pixels_with_a_ring_around():
    from envydepth_usd.strokes import stroke_mask
    from envydepth_usd.ui.geometry import footprint_block, paint_footprints
    h, w = 100, 200
    strokes = [Stroke("include", 4.0, ((0.9, 0.5), (1.05, 0.5))),       # across the seam
               Stroke("exclude", 6.0, ((0.3, 0.05),)),                  # holds the pole
               Stroke("include", 2.0, ((0.5, 0.7), (0.6, 0.75)))]
    for s in strokes:
        mask = stroke_mask(s, h, w)
        r0, c0, m = footprint_block(s, h, w)
        whole = np.zeros((h, w), bool)
        whole[r0:r0 + m.shape[0], c0:c0 + m.shape[1]] = m
        np.testing.assert_array_equal(whole, mask)
        rgba = paint_footprints(np.zeros((h, w, 4), np.uint8),
                                [((r0, c0, m), (10, 20, 30), 150, 200, s.mode == "exclude")])
        filled = (rgba[..., :3] == (10, 20, 30)).all(axis=2) & (rgba[..., 3] == 150)
        ring = (rgba[..., :3] == 0).all(axis=2) & (rgba[..., 3] == 200)
        if s.mode == "include":
            np.testing.assert_array_equal(filled, mask)
        else:                                           # hatched: about half, inside it
            assert (filled <= mask).all() and 0.3 < filled.sum() / mask.sum() < 0.7
        # the ring: outside the mask, each pixel beside it, all around it
        assert not (ring & mask).any()
        from scipy.ndimage import binary_dilation
        cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)
        outer = binary_dilation(mask, cross) & ~mask
        inside_block = np.zeros((h, w), bool)
        inside_block[max(r0 - 1, 0):r0 + m.shape[0] + 1, max(c0 - 1, 0):c0 + m.shape[1] + 1] = True
        np.testing.assert_array_equal(ring, outer & inside_block)


def test_the_document_keeps_the_sun_object(tmp_path):
    doc = {"format": "envydepth-annotations", "version": 2, "probe": "p.exr",
           "sun": {"detect": False, "keep_local": [{"azimuth": 10, "elevation": 20}]},
           "layers": [{"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5},
                       "strokes": []}]}
    ann = parse_annotations(doc, source=tmp_path / "d.json")
    d = m.Document.from_annotations(ann)
    again = d.to_annotations(source=tmp_path / "d.json")
    assert again.sun == ann.sun and again.to_dict()["sun"] == doc["sun"]
    assert not d.same_content(m.Document.from_annotations(parse_annotations(
        {**doc, "sun": {"detect": True}}, source=tmp_path / "d.json")))
