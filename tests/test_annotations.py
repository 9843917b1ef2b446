"""The annotation document contract (docs/formats/annotations.md)."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import pytest

from envydepth_usd.annotations import (SELECTION_DEFAULTS, SelectionParams,
                                       load_annotations, parse_annotations,
                                       sanitize_prim_name, save_annotations)
from envydepth_usd.errors import AnnotationError, InputError

# A format-1 document with every primitive type and both stroke modes.
SPEC_EXAMPLE_JSON = """
{
  "format": "envydepth-annotations",
  "version": 1,
  "probe": "probes/room.exr",
  "probe_colorspace": null,
  "selection": {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200, "epsilon": 1e-4},
  "layers": [
    {"name": "floor",
     "primitive": {"type": "horizontal_plane", "height": -1.5},
     "strokes": [
       {"mode": "include", "radius_deg": 2.0, "points": [[0.10, 0.80], [0.30, 0.82]]},
       {"mode": "exclude", "radius_deg": 1.0, "points": [[0.10, 0.55], [0.30, 0.56]]}
     ]},
    {"name": "wall_east", "primitive": {"type": "vertical_plane", "distance": 2.2}, "strokes": []},
    {"name": "walls", "primitive": {"type": "extrusion", "reference": "floor"}, "strokes": []},
    {"name": "sky", "primitive": {"type": "distant"}, "strokes": []}
  ]
}
"""


@pytest.fixture
def doc() -> dict:
    return json.loads(SPEC_EXAMPLE_JSON)


def _minimal(**layer_overrides) -> dict:
    layer = {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5},
             "strokes": []}
    layer.update(layer_overrides)
    return {"format": "envydepth-annotations", "version": 1, "probe": "p.exr",
            "layers": [layer]}


def _raises(d, *fragments):
    """parse_annotations(d) must raise AnnotationError whose message has every
    fragment (regex-escaped)."""
    with pytest.raises(AnnotationError) as ei:
        parse_annotations(d)
    msg = str(ei.value)
    for f in fragments:
        assert re.search(re.escape(f), msg), f"{f!r} not in {msg!r}"
    return ei.value


# ---------------------------------------------------------------- the example

def test_spec_example_parses(doc):
    a = parse_annotations(doc)
    assert a.probe == "probes/room.exr"
    assert a.probe_colorspace is None
    assert [lay.name for lay in a.layers] == ["floor", "wall_east", "walls", "sky"]
    assert [lay.primitive.type for lay in a.layers] == [
        "horizontal_plane", "vertical_plane", "extrusion", "distant"]
    floor = a.layer("floor")
    assert floor.primitive.params == {"height": -1.5}
    assert floor.primitive.is_local and not a.layer("sky").primitive.is_local
    assert floor.primitive.max_distance is None
    assert [s.mode for s in floor.strokes] == ["include", "exclude"]
    assert floor.strokes[0].radius_deg == 2.0
    assert floor.strokes[0].points == ((0.10, 0.80), (0.30, 0.82))
    assert a.layer("walls").primitive.params == {"reference": "floor"}
    assert a.selection.resolved() == {"sigma_r": 0.05, "sigma_s": 0.02,
                                      "iterations": 200, "epsilon": 1e-4}
    with pytest.raises(KeyError):
        a.layer("nope")


def test_spec_example_round_trips_unchanged(doc):
    original = copy.deepcopy(doc)
    assert parse_annotations(doc).to_dict() == original
    assert doc == original                      # parsing does not mutate its input


def test_save_load_round_trip(doc, tmp_path):
    a = parse_annotations(doc)
    path = tmp_path / "doc.json"
    save_annotations(a, path)
    on_disk = json.loads(path.read_text(encoding="utf-8"))
    assert on_disk == doc
    b = load_annotations(path)
    assert b.to_dict() == doc
    assert b.source == path
    # and again: saving what was loaded gives the same JSON object
    path2 = tmp_path / "doc2.json"
    save_annotations(b, path2)
    assert json.loads(path2.read_text(encoding="utf-8")) == on_disk
    assert list(tmp_path.iterdir()) and all(not p.name.startswith(".") for p in tmp_path.iterdir())


def test_omitted_optional_fields_stay_omitted():
    d = _minimal()                               # no "selection", no max_distance
    out = parse_annotations(copy.deepcopy(d)).to_dict()
    assert "selection" not in out
    assert "max_distance" not in out["layers"][0]["primitive"]

    d["selection"] = {"iterations": 50}          # partial selection
    out = parse_annotations(copy.deepcopy(d)).to_dict()
    assert out["selection"] == {"iterations": 50}

    d["selection"] = {}
    assert parse_annotations(copy.deepcopy(d)).to_dict()["selection"] == {}

    d["layers"][0]["primitive"]["max_distance"] = 12.5
    out = parse_annotations(copy.deepcopy(d)).to_dict()
    assert out["layers"][0]["primitive"] == {"type": "horizontal_plane", "height": -1.5,
                                             "max_distance": 12.5}
    assert parse_annotations(d).layers[0].primitive.max_distance == 12.5


def test_selection_params_resolved_defaults():
    assert SelectionParams().resolved() == {"sigma_r": 0.05, "sigma_s": 0.02,
                                            "iterations": 200, "epsilon": 1e-4}
    assert SelectionParams().resolved() == SELECTION_DEFAULTS
    r = SelectionParams(sigma_s=0.1, iterations=7).resolved()
    assert r == {"sigma_r": 0.05, "sigma_s": 0.1, "iterations": 7, "epsilon": 1e-4}
    d = _minimal()
    d["selection"] = {"sigma_r": 0.2}
    assert parse_annotations(d).selection.resolved()["sigma_r"] == 0.2
    assert parse_annotations(d).selection.resolved()["iterations"] == 200
    assert parse_annotations(_minimal()).selection.resolved() == SELECTION_DEFAULTS


def test_probe_path_relative_to_document_folder(doc, tmp_path):
    sub = tmp_path / "shots" / "a"
    sub.mkdir(parents=True)
    path = sub / "doc.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    a = load_annotations(path)
    assert a.probe_path() == sub / "probes" / "room.exr"
    # absolute probe paths are kept as they are
    absolute = tmp_path / "elsewhere" / "x.exr"
    doc["probe"] = str(absolute)
    path.write_text(json.dumps(doc), encoding="utf-8")
    assert load_annotations(path).probe_path() == absolute
    # without a source the path is as written
    assert parse_annotations(json.loads(SPEC_EXAMPLE_JSON)).probe_path() == Path("probes/room.exr")


def test_with_source_changes_probe_resolution(doc, tmp_path):
    a = parse_annotations(doc).with_source(tmp_path / "x" / "d.json")
    assert a.probe_path() == tmp_path / "x" / "probes" / "room.exr"


# ---------------------------------------------------------------- format / version / probe

@pytest.mark.parametrize("fmt", ["envydepth", "EnvyDepth-Annotations", None, 1])
def test_unknown_format(doc, fmt):
    doc["format"] = fmt
    e = _raises(doc, "format", repr(fmt))
    assert e.where == "format"


def test_missing_format(doc):
    del doc["format"]
    _raises(doc, "format", "None")


@pytest.mark.parametrize("version", [3, "1", 0, None, True, 2.0])
def test_unknown_version(doc, version):
    doc["version"] = version
    e = _raises(doc, "version", f"found {version!r}")
    assert e.where == "version"


@pytest.mark.parametrize("version", [1, 2])
def test_each_read_version_round_trips_as_itself(doc, version):
    doc["version"] = version
    ann = parse_annotations(copy.deepcopy(doc))
    assert ann.version == version
    assert ann.to_dict() == doc


@pytest.mark.parametrize("probe", ["", None, 3])
def test_bad_probe(doc, probe):
    doc["probe"] = probe
    _raises(doc, "probe", f"found {probe!r}")


def test_missing_probe(doc):
    del doc["probe"]
    _raises(doc, "probe", "None")


def test_bad_probe_colorspace(doc):
    doc["probe_colorspace"] = ""
    _raises(doc, "probe_colorspace", "''")
    doc["probe_colorspace"] = 5
    _raises(doc, "probe_colorspace", "5")
    doc["probe_colorspace"] = "ACEScg"
    assert parse_annotations(doc).probe_colorspace == "ACEScg"
    assert parse_annotations(doc).to_dict()["probe_colorspace"] == "ACEScg"


def test_unknown_top_level_field(doc):
    doc["layer"] = []
    _raises(doc, "(document)", "'layer'")


# ---------------------------------------------------------------- layers

def test_layers_not_a_list(doc):
    doc["layers"] = {"floor": 1}
    _raises(doc, "layers", "{'floor': 1}")
    del doc["layers"]
    _raises(doc, "layers", "None")


def test_layer_not_an_object(doc):
    doc["layers"][1] = "wall"
    _raises(doc, "layers[1]", "'wall'")


def test_duplicate_layer_names(doc):
    doc["layers"][3]["name"] = "wall_east"
    e = _raises(doc, "layers[3].name", "duplicate", "'wall_east'", "layers[1]")
    assert e.where == "layers[3].name"


@pytest.mark.parametrize("name", ["", "  ", None, 7])
def test_empty_or_bad_layer_name(doc, name):
    doc["layers"][1]["name"] = name
    _raises(doc, "layers[1].name", repr(name))


def test_names_that_sanitize_to_the_same_prim_name():
    d = _minimal(name="a b")
    d["layers"].append({"name": "a_b", "primitive": {"type": "distant"}, "strokes": []})
    _raises(d, "layers[1].name", "'a_b'", "'a b'")


def test_unknown_layer_field(doc):
    doc["layers"][0]["stroke"] = []
    _raises(doc, "layers[0]", "'stroke'")


def test_missing_primitive(doc):
    del doc["layers"][2]["primitive"]
    _raises(doc, "layers[2].primitive", "missing")


# ---------------------------------------------------------------- primitives

def test_unknown_primitive_type(doc):
    doc["layers"][1]["primitive"]["type"] = "sphere"
    _raises(doc, "layers[1].primitive.type", "'sphere'")


def test_primitive_not_an_object(doc):
    doc["layers"][1]["primitive"] = "distant"
    _raises(doc, "layers[1].primitive", "'distant'")


def test_missing_primitive_type(doc):
    del doc["layers"][1]["primitive"]["type"]
    _raises(doc, "layers[1].primitive.type", "missing")


def test_missing_height(doc):
    del doc["layers"][0]["primitive"]["height"]
    _raises(doc, "layers[0].primitive.height", "missing")


def test_zero_height(doc):
    doc["layers"][0]["primitive"]["height"] = 0
    _raises(doc, "layers[0].primitive.height", "found 0")
    doc["layers"][0]["primitive"]["height"] = 0.0
    _raises(doc, "layers[0].primitive.height", "found 0.0")


def test_positive_height_is_a_ceiling(doc):
    doc["layers"][0]["primitive"]["height"] = 2.5
    assert parse_annotations(doc).layers[0].primitive.params["height"] == 2.5


@pytest.mark.parametrize("dist", [0, -1, -0.5])
def test_non_positive_distance(doc, dist):
    doc["layers"][1]["primitive"]["distance"] = dist
    _raises(doc, "layers[1].primitive.distance", f"found {dist!r}")


def test_missing_distance(doc):
    del doc["layers"][1]["primitive"]["distance"]
    _raises(doc, "layers[1].primitive.distance", "missing")


@pytest.mark.parametrize("md", [0, -3.0])
def test_non_positive_max_distance(doc, md):
    doc["layers"][1]["primitive"]["max_distance"] = md
    _raises(doc, "layers[1].primitive.max_distance", f"found {md!r}")


def test_distant_takes_no_parameters(doc):
    doc["layers"][3]["primitive"]["max_distance"] = 10
    _raises(doc, "layers[3].primitive", "'max_distance'")


def test_extrusion_reference_missing(doc):
    doc["layers"][2]["primitive"]["reference"] = "ground"
    e = _raises(doc, "layers[2].primitive.reference", "'ground'", "no layer named")
    assert "later" not in str(e)


def test_extrusion_reference_later(doc):
    # move the extrusion ahead of the floor it references
    doc["layers"].insert(0, doc["layers"].pop(2))
    e = _raises(doc, "layers[0].primitive.reference", "'floor'", "later", "layers[1]")
    assert "no layer named" not in str(e)


def test_extrusion_reference_not_horizontal_plane(doc):
    doc["layers"][2]["primitive"]["reference"] = "wall_east"
    e = _raises(doc, "layers[2].primitive.reference", "'wall_east'", "vertical_plane",
                "horizontal_plane")
    assert "later" not in str(e) and "no layer named" not in str(e)


def test_extrusion_references_itself(doc):
    doc["layers"][2]["primitive"]["reference"] = "walls"
    _raises(doc, "layers[2].primitive.reference", "'walls'", "itself")


@pytest.mark.parametrize("ref", ["", 3, None])
def test_extrusion_reference_not_a_name(doc, ref):
    doc["layers"][2]["primitive"]["reference"] = ref
    _raises(doc, "layers[2].primitive.reference", repr(ref))


def test_misspelt_field(doc):
    doc["layers"][0]["primitive"] = {"type": "horizontal_plane", "hieght": -1.5}
    e = _raises(doc, "layers[0].primitive", "'hieght'")
    assert "unknown" in str(e)


# ---------------------------------------------------------------- strokes

def _stroke(**kw):
    s = {"mode": "include", "radius_deg": 2.0, "points": [[0.1, 0.5]]}
    s.update(kw)
    return s


def _with_stroke(**kw):
    return _minimal(strokes=[_stroke(), _stroke(**kw)])


@pytest.mark.parametrize("mode", ["add", "Include", "", None])
def test_bad_stroke_mode(mode):
    _raises(_with_stroke(mode=mode), "layers[0].strokes[1].mode", repr(mode))


@pytest.mark.parametrize("r", [0, -1.0, 0.0])
def test_non_positive_radius(r):
    _raises(_with_stroke(radius_deg=r), "layers[0].strokes[1].radius_deg", f"found {r!r}")


def test_radius_over_90():
    _raises(_with_stroke(radius_deg=91), "layers[0].strokes[1].radius_deg", "91")


@pytest.mark.parametrize("key", ["mode", "radius_deg", "points"])
def test_missing_stroke_field(key):
    d = _with_stroke()
    del d["layers"][0]["strokes"][1][key]
    _raises(d, f"layers[0].strokes[1].{key}", "missing")


def test_stroke_not_an_object():
    d = _minimal(strokes=["x"])
    _raises(d, "layers[0].strokes[0]", "str")


def test_strokes_not_a_list():
    _raises(_minimal(strokes={"mode": "include"}), "layers[0].strokes", "'mode'")


@pytest.mark.parametrize("u", [1.0, -0.1, 1.5])
def test_u_out_of_range(u):
    _raises(_with_stroke(points=[[0.2, 0.5], [u, 0.5]]),
            "layers[0].strokes[1].points[1][0]", f"found {u!r}")


@pytest.mark.parametrize("v", [1.1, -0.01])
def test_v_out_of_range(v):
    _raises(_with_stroke(points=[[0.2, v]]), "layers[0].strokes[1].points[0][1]", f"found {v!r}")


def test_v_endpoints_and_u_zero_accepted():
    a = parse_annotations(_with_stroke(points=[[0.0, 0.0], [0.999, 1.0]]))
    assert a.layers[0].strokes[1].points == ((0.0, 0.0), (0.999, 1.0))


def test_empty_points():
    _raises(_with_stroke(points=[]), "layers[0].strokes[1].points", "[]")


@pytest.mark.parametrize("p", [[0.1], [0.1, 0.2, 0.3], 0.5, "ab"])
def test_point_not_a_pair(p):
    _raises(_with_stroke(points=[[0.2, 0.5], p]), "layers[0].strokes[1].points[1]", repr(p))


def test_points_not_a_list():
    _raises(_with_stroke(points="0.1,0.2"), "layers[0].strokes[1].points", "'0.1,0.2'")


@pytest.mark.parametrize("bad", ["0.5", None, True, False, float("nan"), float("inf"), [0.5]])
def test_non_numeric_point_coordinate(bad):
    _raises(_with_stroke(points=[[0.2, bad]]), "layers[0].strokes[1].points[0][1]", repr(bad))


@pytest.mark.parametrize("bad", ["2", True, float("nan"), None])
def test_non_numeric_radius(bad):
    _raises(_with_stroke(radius_deg=bad), "layers[0].strokes[1].radius_deg", repr(bad))


@pytest.mark.parametrize("bad", ["-1.5", True, float("nan"), float("-inf")])
def test_non_numeric_height(doc, bad):
    doc["layers"][0]["primitive"]["height"] = bad
    _raises(doc, "layers[0].primitive.height", repr(bad))


def test_unknown_stroke_field():
    _raises(_with_stroke(radius=2.0), "layers[0].strokes[1]", "'radius'")


# ---------------------------------------------------------------- selection

@pytest.mark.parametrize("key, bad", [("sigma_r", 0), ("sigma_s", -0.1), ("iterations", 0),
                                      ("iterations", 2.5), ("epsilon", "small"),
                                      ("iterations", True), ("sigma_r", float("nan"))])
def test_bad_selection_values(doc, key, bad):
    doc["selection"][key] = bad
    _raises(doc, f"selection.{key}", repr(bad))


def test_unknown_selection_field(doc):
    doc["selection"]["sigma"] = 1
    _raises(doc, "selection", "'sigma'")


def test_selection_not_an_object(doc):
    doc["selection"] = [1]
    _raises(doc, "selection", "[1]")


# ---------------------------------------------------------------- files

def test_file_not_found(tmp_path):
    p = tmp_path / "missing.json"
    with pytest.raises(InputError, match=re.escape(str(p)) + ".*not found"):
        load_annotations(p)


def test_invalid_json_reports_line_and_column(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{\n  "format": "envydepth-annotations",\n  "version": 1,,\n}\n', encoding="utf-8")
    with pytest.raises(InputError, match=r"line 3 column 16") as ei:
        load_annotations(p)
    assert str(p) in str(ei.value) and "JSON" in str(ei.value)


def test_top_level_not_an_object(tmp_path):
    p = tmp_path / "list.json"
    p.write_text("[1, 2]", encoding="utf-8")
    with pytest.raises(AnnotationError, match="object.*found list") as ei:
        load_annotations(p)
    # the file path is named once, not twice
    assert str(ei.value).count(str(p)) == 1
    with pytest.raises(AnnotationError, match="found str"):
        parse_annotations("x")


def test_field_errors_from_a_file_name_the_file_and_field(doc, tmp_path):
    doc["layers"][1]["primitive"]["distance"] = -1
    p = tmp_path / "doc.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(AnnotationError,
                       match=re.escape(f"{p}: layers[1].primitive.distance") + ".*found -1") as ei:
        load_annotations(p)
    assert ei.value.where == f"{p}: layers[1].primitive.distance"


def test_nan_in_file_is_refused(doc, tmp_path):
    text = json.dumps(doc).replace('"height": -1.5', '"height": NaN')
    assert "NaN" in text
    p = tmp_path / "nan.json"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(AnnotationError, match=re.escape("layers[0].primitive.height") + ".*nan"):
        load_annotations(p)


def test_not_utf8_is_an_input_error(tmp_path):
    p = tmp_path / "latin1.json"
    p.write_bytes(b'{"probe": "\xe9t\xe9.exr"}')
    with pytest.raises(InputError, match=re.escape(str(p))):
        load_annotations(p)


def test_input_errors_are_value_errors():
    assert issubclass(AnnotationError, InputError) and issubclass(InputError, ValueError)


# ---------------------------------------------------------------- prim names

@pytest.mark.parametrize("name, expected", [
    ("floor", "floor"),
    ("wall_east", "wall_east"),
    ("a b", "a_b"),
    ("wall-east.2", "wall_east_2"),
    ("2nd_floor", "_2nd_floor"),
    ("Ceiling", "Ceiling"),
    ("café", "caf_"),
    ("", "_"),
    ("_x", "_x"),
])
def test_sanitize_prim_name(name, expected):
    assert sanitize_prim_name(name) == expected


def test_sanitized_names_are_valid_usd_identifiers():
    from pxr import Sdf
    for name in ["a b", "2nd", "wall-east", "café", "x/y", "ok"]:
        assert Sdf.Path.IsValidIdentifier(sanitize_prim_name(name))


# --------------------------------------------------------------------------
# the sun object (version 2)

SUN = {"detect": False,
       "sources": [{"azimuth": -36.0, "elevation": 47.8, "angle": 1.5},
                   {"strokes": [{"mode": "include", "radius_deg": 1.0, "points": [[0.6, 0.23]]}]}],
       "keep_local": [{"azimuth": 120, "elevation": 10}]}


@pytest.mark.parametrize("sun", [SUN, {}, {"detect": True}, {"keep_local": []},
                                 {"sources": [SUN["sources"][1]]}])
def test_the_sun_object_round_trips_and_needs_version_2(doc, sun):
    doc["version"] = 2
    doc["sun"] = copy.deepcopy(sun)
    ann = parse_annotations(copy.deepcopy(doc))
    assert ann.required_version() == 2
    assert ann.to_dict() == doc                       # what was left out stays out
    assert json.loads(ann.to_json()) == doc


def test_a_version_1_document_refuses_the_sun_object(doc):
    doc["sun"] = {"detect": False}
    e = _raises(doc, "sun", "new in version 2", '"version": 2')
    assert e.where == "sun"


def test_without_a_sun_object_none_is_written(doc):
    ann = parse_annotations(copy.deepcopy(doc))
    assert ann.sun is None and ann.required_version() == 1
    assert "sun" not in ann.to_dict()


@pytest.mark.parametrize("sun, where, fragments", [
    ([], "sun", ["expected an object", "[]"]),
    ({"detekt": True}, "sun", ["unknown field", "'detekt'"]),
    ({"detect": 1}, "sun.detect", ["true or false", "1"]),
    ({"detect": "no"}, "sun.detect", ["true or false", "'no'"]),
    ({"sources": {}}, "sun.sources", ["a list", "{}"]),
    ({"keep_local": "here"}, "sun.keep_local", ["a list", "'here'"]),
    ({"sources": [[0, 0]]}, "sun.sources[0]", ["expected an object", "[0, 0]"]),
    ({"sources": [{"azimuth": 0, "elevation": 0}]}, "sun.sources[0].angle", ["missing"]),
    ({"sources": [{"azimuth": 0, "elevation": 0, "angle": 1, "x": 1}]}, "sun.sources[0]",
     ["unknown field", "'x'"]),
    ({"sources": [{"azimuth": 181, "elevation": 0, "angle": 1}]}, "sun.sources[0].azimuth",
     ["[-180, 180]", "181"]),
    ({"sources": [{"azimuth": 0, "elevation": -90.5, "angle": 1}]}, "sun.sources[0].elevation",
     ["[-90, 90]", "-90.5"]),
    ({"sources": [{"azimuth": "east", "elevation": 0, "angle": 1}]}, "sun.sources[0].azimuth",
     ["expected a number", "'east'"]),
    ({"sources": [{"azimuth": 0, "elevation": 0, "angle": 0}]}, "sun.sources[0].angle",
     ["greater than 0", "0"]),
    ({"sources": [{"azimuth": 0, "elevation": 0, "angle": 12}]}, "sun.sources[0].angle",
     ["[0.01, 10]", "12"]),
    ({"sources": [{"azimuth": 0, "elevation": float("nan"), "angle": 1}]},
     "sun.sources[0].elevation", ["finite", "nan"]),
    ({"sources": [{"strokes": []}]}, "sun.sources[0].strokes", ["include strokes", "[]"]),
    ({"sources": [{"strokes": [{"mode": "exclude", "radius_deg": 1, "points": [[0.5, 0.5]]}]}]},
     "sun.sources[0].strokes[0].mode", ["expected 'include'", "'exclude'"]),
    ({"sources": [{"strokes": [{"mode": "include", "radius_deg": 1, "points": [[1.5, 0.5]]}]}]},
     "sun.sources[0].strokes[0].points[0][0]", ["[0, 1)", "1.5"]),
    ({"sources": [{"strokes": [], "azimuth": 0}]}, "sun.sources[0]", ["unknown field", "'azimuth'"]),
    ({"keep_local": [{"azimuth": 0}]}, "sun.keep_local[0].elevation", ["missing"]),
    ({"keep_local": [{"azimuth": 0, "elevation": 0, "angle": 1}]}, "sun.keep_local[0]",
     ["unknown field", "'angle'"]),
    ({"keep_local": [3]}, "sun.keep_local[0]", ["expected an object", "3"]),
])
def test_bad_sun_fields_name_the_field_and_the_value(doc, sun, where, fragments):
    doc["version"] = 2
    doc["sun"] = sun
    e = _raises(doc, *fragments)
    assert e.where == where


def test_sun_strokes_count_toward_the_stroke_work(doc):
    doc["version"] = 2
    doc["sun"] = {"sources": [{"strokes": [{"mode": "include", "radius_deg": 1e-3,
                                             "points": [[0.0, 0.0], [0.99, 1.0]] * 20}]}]}
    _raises(doc, "brush samples")
