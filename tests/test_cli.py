"""The ``envydepth`` command line: exit codes, messages, untouched outputs.

Every bad input must exit 2 with ONE ``error: ...`` line on stderr naming the
file, field and value, without a traceback, and must leave a stage written
earlier (and its residual EXR) byte-identical. Runs on a small synthetic probe
(64x128) so the whole file stays fast.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envydepth_usd.cli import main
from envydepth_usd.imagefile import read_image, write_exr
from envydepth_usd.synthetic import box_room, room_annotation

H, W = 64, 128
STAGE = "out.usda"


def residual_of(stage: Path) -> Path:
    """The residual EXR a stage's DomeLight refers to in the ``lights``
    representation (its name carries a content hash)."""
    from pxr import Sdf
    layer = Sdf.Layer.OpenAsAnonymous(str(stage))
    value = layer.GetAttributeAtPath(
        "/EnvyDepth{representation=lights}Distant.inputs:texture:file").default
    return stage.parent / Path(value.path).name

#: ``name: N px (M VPLs...)`` in the summary line.
LAYER_RE = re.compile(r"(?:^|; )([A-Za-z0-9_]+): (\d+) px \((?:(\d+) VPLs|distant)")


def _run(argv):
    """main(argv) with stdout/stderr captured without capsys (for fixtures
    of module scope)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _write_doc(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def room():
    return box_room()


@pytest.fixture(scope="module")
def radiance(room):
    return room.render(H, W)[0]


@pytest.fixture(scope="module")
def good(tmp_path_factory, room, radiance):
    """A folder with probe.exr, ann.json and a good stage written by the CLI."""
    d = tmp_path_factory.mktemp("good")
    write_exr(d / "probe.exr", radiance)
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0)
    _write_doc(d / "ann.json", doc)
    rc, out, err = _run(["-q", "extract", str(d / "ann.json"), "-o", str(d / STAGE)])
    assert rc == 0, err
    assert (d / STAGE).is_file() and residual_of(d / STAGE).is_file()
    return {"dir": d, "doc": doc, "stdout": out}


class Workspace:
    """A private copy of the good folder; remembers the stage's bytes."""

    def __init__(self, src: Path, dst: Path, doc: dict):
        shutil.copytree(src, dst)
        self.dir = dst
        self.doc = copy.deepcopy(doc)
        self.stage = dst / STAGE
        self.ann = dst / "ann.json"
        self.probe = dst / "probe.exr"
        self._before = None

    @property
    def residual(self) -> Path:
        return residual_of(self.stage)

    def snapshot(self):
        """Call after setting up the bad input, just before the run."""
        self._residual = self.residual
        self._before = (self.stage.read_bytes(), self._residual.read_bytes(),
                        sorted(p.name for p in self.dir.iterdir()))

    def assert_untouched(self):
        stage, residual, names = self._before
        assert self.stage.read_bytes() == stage, "the good stage was changed"
        assert self._residual.read_bytes() == residual, "the good residual EXR was changed"
        now = sorted(p.name for p in self.dir.iterdir())
        assert now == names, f"files appeared or vanished: {set(now) ^ set(names)}"

    def write_doc(self, doc=None) -> Path:
        return _write_doc(self.ann, self.doc if doc is None else doc)

    def extract_argv(self, ann=None, output=None, quiet=False):
        argv = ["-q"] if quiet else []
        return argv + ["extract", str(ann or self.ann), "-o", str(output or self.stage)]


@pytest.fixture
def ws(good, tmp_path):
    return Workspace(good["dir"], tmp_path / "ws", good["doc"])


def assert_bad_input(capsys, ws, argv, *needles):
    """Run main(argv); expect exit 2, one 'error:' line naming every needle,
    no traceback, nothing on stdout, and the good stage untouched."""
    ws.snapshot()
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, f"exit {rc}; stderr:\n{err}"
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
    line = lines[0]
    assert line.startswith("error: "), line
    for n in needles:
        assert n in line, f"{n!r} not in {line!r}"
    assert out == ""
    ws.assert_untouched()
    return line


# --------------------------------------------------------------------------
# the probe

def test_missing_probe(capsys, ws):
    ws.doc["probe"] = "nowhere/missing.exr"
    ws.write_doc()
    assert_bad_input(capsys, ws, ws.extract_argv(), "missing.exr", "not found")


def test_corrupt_probe(capsys, ws):
    ws.probe.write_bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe))


def test_truncated_probe(capsys, ws):
    data = ws.probe.read_bytes()
    ws.probe.write_bytes(data[: len(data) // 3])
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe))


def test_probe_not_2_to_1(capsys, ws):
    write_exr(ws.probe, np.full((70, 100, 3), 0.5, dtype=np.float32))
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe), "100x70", "2:1")


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_pixel(capsys, ws, radiance, value):
    bad = radiance.copy()
    bad[3, 5, 1] = value
    write_exr(ws.probe, bad)
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe), "NaN or infinite",
                     "1 pixel(s)", "row 3", "column 5")


def test_probe_path_is_a_folder(capsys, ws):
    (ws.dir / "probes.exr").mkdir()
    ws.doc["probe"] = "probes.exr"
    ws.write_doc()
    line = assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.dir / "probes.exr"),
                            "is a folder")
    assert "not found" not in line


@pytest.mark.parametrize("h, w, needles", [
    (1, 1, ["1x1", "too small", "8x4"]),
    (2, 5, ["5x2", "too small"]),
    (128, 255, ["255x128", "2:1", "256x128 or 254x127"]),
    (64, 100, ["100x64", "128x64 or 100x50"]),
    (50, 100, None),                       # 2:1: accepted (the suggestions above are 2:1)
])
def test_probe_size_messages_suggest_2_to_1_sizes(capsys, ws, h, w, needles):
    write_exr(ws.probe, np.full((h, w, 3), 0.5, dtype=np.float32))
    if needles is None:
        main(ws.extract_argv(quiet=True))
        _, err = capsys.readouterr()
        assert "2:1" not in err and "too small" not in err
        return
    line = assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe), *needles)
    for size in re.findall(r"(\d+)x(\d+)", line.split("crop it to")[-1]) if "crop" in line else []:
        assert int(size[0]) == 2 * int(size[1])


@pytest.mark.parametrize("kind", ["one-pixel-3e38", "all-zero", "all-negative"])
def test_probe_without_usable_light_is_a_probe_error(capsys, ws, radiance, kind):
    if kind == "one-pixel-3e38":
        bad = radiance.copy()
        bad[7, 9] = 3e38
        needles = ["3e+38", "row 7", "column 9", "exposure"]
    else:
        bad = np.zeros_like(radiance) if kind == "all-zero" else -np.ones_like(radiance)
        needles = ["black"]
    write_exr(ws.probe, bad)
    line = assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe), *needles)
    assert "layers[" not in line and "surrounds" not in line


def test_unknown_colour_space_names_the_document(capsys, ws):
    ws.doc["probe_colorspace"] = "no such space"
    ws.write_doc()
    assert_bad_input(capsys, ws, ws.extract_argv(), f"{ws.ann}: probe_colorspace",
                     "'no such space'")


def test_8_bit_probe_is_read_with_a_warning(capsys, ws, radiance):
    from envydepth_usd.imagefile import write_png
    png = ws.dir / "probe.png"
    write_png(png, (np.clip(radiance, 0, 1) * 255).astype(np.uint8))
    ws.doc["probe"] = "probe.png"
    ws.write_doc()
    rc = main(ws.extract_argv(quiet=True))
    out, err = capsys.readouterr()
    assert rc == 0, err
    warn = [l for l in err.splitlines() if l.startswith("warning:")]
    assert any(str(png) in l and "8-bit" in l and "dynamic range" in l for l in warn), err
    # the EXR probe gives no such warning
    ws.doc["probe"] = "probe.exr"
    ws.write_doc()
    assert main(ws.extract_argv(quiet=True)) == 0
    assert "8-bit" not in capsys.readouterr().err


def test_negative_pixels_are_clamped_with_a_warning(capsys, ws, radiance):
    bad = radiance.copy()
    bad[10:12, 20:24] = -5.0
    write_exr(ws.probe, bad)
    rc = main(ws.extract_argv(quiet=True))
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "Traceback" not in err
    warn = [l for l in err.splitlines() if l.startswith("warning:")]
    assert any("negative" in l and "clamped" in l and str(ws.probe) in l and "8 pixel" in l
               for l in warn), err
    assert "error:" not in err
    assert len(out.splitlines()) == 1 and "VPLs" in out
    residual, _ = read_image(ws.residual)
    assert residual.shape[:2] == (H, W)
    assert residual.min() >= 0.0


# --------------------------------------------------------------------------
# the annotation document

def test_annotation_file_missing(capsys, ws):
    missing = ws.dir / "missing.json"
    assert_bad_input(capsys, ws, ws.extract_argv(ann=missing), str(missing), "not found")


def test_annotation_invalid_json(capsys, ws):
    ws.ann.write_text('{"format": "envydepth-annotations",\n  "version": 1,,\n}', encoding="utf-8")
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann), "not valid JSON", "line 2")


def test_annotation_not_utf8(capsys, ws):
    ws.ann.write_bytes(b"\xff\xfe\x00garbage")
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann))


def test_annotation_path_is_a_folder(capsys, ws):
    folder = ws.dir / "a_folder.json"
    folder.mkdir()
    assert_bad_input(capsys, ws, ws.extract_argv(ann=folder), str(folder))


def test_annotation_top_level_not_object(capsys, ws):
    ws.write_doc([1, 2, 3])
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann), "list")


def _set(doc, path, value):
    obj = doc
    for k in path[:-1]:
        obj = obj[k]
    obj[path[-1]] = value


# (id, edit path, new value, needles in the message)
DOC_CASES = [
    ("unknown-format", ["format"], "blender-scene", ["format", "'blender-scene'"]),
    ("version-3", ["version"], 3, ["version", "found 3"]),
    ("version-string", ["version"], "1", ["version", "'1'"]),
    ("duplicate-name", ["layers", 1, "name"], "window",
     ["layers[1].name", "duplicate", "'window'", "layers[0]"]),
    ("empty-name", ["layers", 1, "name"], "", ["layers[1].name", "''"]),
    ("blank-name", ["layers", 1, "name"], "   ", ["layers[1].name", "'   '"]),
    ("unknown-primitive", ["layers", 0, "primitive"], {"type": "sphere", "radius": 2.0},
     ["layers[0].primitive.type", "'sphere'"]),
    ("zero-height", ["layers", 1, "primitive", "height"], 0,
     ["layers[1].primitive.height", "found 0"]),
    ("height-not-a-number", ["layers", 1, "primitive", "height"], "high",
     ["layers[1].primitive.height", "'high'"]),
    ("zero-distance", ["layers", 0, "primitive", "distance"], 0,
     ["layers[0].primitive.distance", "found 0"]),
    ("negative-distance", ["layers", 0, "primitive", "distance"], -3.0,
     ["layers[0].primitive.distance", "-3.0"]),
    ("missing-distance", ["layers", 0, "primitive"], {"type": "vertical_plane"},
     ["layers[0].primitive.distance", "missing"]),
    ("reference-missing", ["layers", 4, "primitive", "reference"], "ground",
     ["layers[4].primitive.reference", "'ground'"]),
    ("reference-not-horizontal", ["layers", 4, "primitive", "reference"], "window",
     ["layers[4].primitive.reference", "'window'", "vertical_plane"]),
    ("reference-self", ["layers", 4, "primitive", "reference"], "walls",
     ["layers[4].primitive.reference", "'walls'", "itself"]),
    ("u-out-of-range", ["layers", 2, "strokes", 0, "points", 1, 0], 1.25,
     ["layers[2].strokes[0].points[1][0]", "1.25"]),
    ("u-equals-1", ["layers", 2, "strokes", 0, "points", 1, 0], 1.0,
     ["layers[2].strokes[0].points[1][0]", "1.0"]),
    ("v-out-of-range", ["layers", 2, "strokes", 0, "points", 0, 1], -0.1,
     ["layers[2].strokes[0].points[0][1]", "-0.1"]),
    ("no-points", ["layers", 2, "strokes", 1, "points"], [],
     ["layers[2].strokes[1].points", "[]"]),
    ("bad-mode", ["layers", 2, "strokes", 1, "mode"], "erase",
     ["layers[2].strokes[1].mode", "'erase'"]),
    ("zero-radius", ["layers", 2, "strokes", 1, "radius_deg"], 0,
     ["layers[2].strokes[1].radius_deg", "found 0"]),
    ("bad-sigma", ["selection", "sigma_r"], -1, ["selection.sigma_r", "-1"]),
    # values of the wrong JSON type, where a string or a number is due
    ("name-is-a-list", ["layers", 1, "name"], ["lamp"], ["layers[1].name", "['lamp']"]),
    ("name-is-an-object", ["layers", 1, "name"], {"a": 1}, ["layers[1].name", "{'a': 1}"]),
    ("type-is-a-list", ["layers", 0, "primitive", "type"], [], ["layers[0].primitive.type", "[]"]),
    ("type-is-an-object", ["layers", 0, "primitive", "type"], {}, ["layers[0].primitive.type", "{}"]),
    ("mode-is-a-list", ["layers", 2, "strokes", 0, "mode"], ["include"],
     ["layers[2].strokes[0].mode", "['include']"]),
    ("reference-is-a-list", ["layers", 4, "primitive", "reference"], ["floor"],
     ["layers[4].primitive.reference", "['floor']"]),
    ("probe-is-an-object", ["probe"], {"path": "probe.exr"}, ["probe", "{'path': 'probe.exr'}"]),
    ("colorspace-is-a-list", ["probe_colorspace"], ["ACEScg"], ["probe_colorspace", "['ACEScg']"]),
    # ranges (annotations.SELECTION_RANGES, LENGTH_RANGE)
    ("sigma-s-tiny", ["selection", "sigma_s"], 1e-300, ["selection.sigma_s", "1e-300", "1e-08"]),
    ("sigma-s-huge", ["selection", "sigma_s"], 1e6, ["selection.sigma_s", "1000000.0"]),
    ("sigma-r-huge", ["selection", "sigma_r"], 1e300, ["selection.sigma_r", "1e+300"]),
    ("epsilon-1", ["selection", "epsilon"], 1, ["selection.epsilon", "below 1", "found 1"]),
    ("epsilon-2", ["selection", "epsilon"], 2.5, ["selection.epsilon", "below 1", "2.5"]),
    ("epsilon-1e300", ["selection", "epsilon"], 1e300, ["selection.epsilon", "1e+300"]),
    ("iterations-huge", ["selection", "iterations"], 10 ** 6, ["selection.iterations", "1000000"]),
    ("height-1e30", ["layers", 2, "primitive", "height"], 1e30,
     ["layers[2].primitive.height", "1e+30", "100000"]),
    ("height-tiny", ["layers", 2, "primitive", "height"], -1e-9,
     ["layers[2].primitive.height", "-1e-09", "0.001"]),
    ("distance-1e30", ["layers", 0, "primitive", "distance"], 1e30,
     ["layers[0].primitive.distance", "1e+30"]),
    ("max-distance-1e30", ["layers", 0, "primitive", "max_distance"], 1e30,
     ["layers[0].primitive.max_distance", "1e+30"]),
    ("radius-over-90", ["layers", 2, "strokes", 0, "radius_deg"], 91,
     ["layers[2].strokes[0].radius_deg", "91"]),
    # limits (annotations.MAX_*)
    ("stroke-of-20000-points", ["layers", 2, "strokes", 0, "points"],
     [[0.5, 0.5]] * 20000, ["layers[2].strokes[0].points", "at most 10000", "found 20000"]),
    ("too-many-strokes", ["layers", 2, "strokes"],
     [{"mode": "include", "radius_deg": 1.0, "points": [[0.5, 0.9]]}] * 1001,
     ["layers[2].strokes", "at most 1000", "1001"]),
    ("too-many-points-in-all", ["layers", 2, "strokes"],
     [{"mode": "include", "radius_deg": 1.0, "points": [[0.5, 0.9]] * 9000}] * 23,
     ["layers", "at most 200000", "found 2070"]),
    ("strokes-too-long", ["layers", 2, "strokes"],          # 1,800 radians of zig-zag
     [{"mode": "include", "radius_deg": 30.0,
       "points": [[(0.37 * i) % 0.999, 0.5 + 0.45 * (i % 2 * 2 - 1)] for i in range(500)]}],
     ["layers", "radians long", "at most 1000"]),
    ("too-many-brush-samples", ["layers", 2, "strokes"],    # far apart, a tiny brush
     [{"mode": "include", "radius_deg": 0.001,
       "points": [[0.1, 0.2], [0.6, 0.8]] * 20}],
     ["layers", "brush samples", "at most 1000000"]),
    ("too-many-layers", ["layers"],
     [{"name": f"l{i}", "primitive": {"type": "distant"}} for i in range(65)],
     ["layers", "at most 64", "65"]),
    ("huge-layer-name", ["layers", 1, "name"], "x" * 10 ** 6,
     ["layers[1].name", "at most 256 characters", "1000000"]),
]


@pytest.mark.parametrize("path, value, needles", [c[1:] for c in DOC_CASES],
                         ids=[c[0] for c in DOC_CASES])
def test_annotation_field_errors(capsys, ws, path, value, needles):
    # Layer order of room_annotation: window, lamp, floor, ceiling, walls.
    assert [l["name"] for l in ws.doc["layers"]] == ["window", "lamp", "floor", "ceiling", "walls"]
    _set(ws.doc, path, value)
    ws.write_doc()
    line = assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann), *needles)
    assert "(please report" not in line


def _nested(depth):
    return "[" * depth + "]" * depth


# Documents whose JSON text itself is the trouble: (id, edit of the good
# document's text, needles). Each once gave exit 1 with a traceback.
TEXT_CASES = [
    ("nested-100000-deep", lambda t: t.replace('"layers": [', f'"extra": {_nested(10 ** 5)}, "layers": [', 1),
     ["nested too deeply"]),
    ("nested-in-a-point", lambda t: t.replace('"points": [', f'"points": [{_nested(10 ** 5)}, ', 1),
     ["nested too deeply"]),
    ("5000-digit-integer", lambda t: t.replace('"version": 1', '"version": 1' + "0" * 5000, 1),
     ["a number is too long"]),
    ("huge-integer-height", lambda t: re.sub(r'"height": -?[0-9.]+', '"height": 1' + "0" * 400, t, count=1),
     ["layers[1].primitive.height", "an ordinary number", "401 digits"]),
    ("huge-integer-iterations", lambda t: t.replace('"layers": [', '"selection": {"iterations": 1'
                                                    + "0" * 400 + '}, "layers": [', 1),
     ["selection.iterations", "an ordinary number"]),
    ("stroke-of-a-million-points",          # 12 MB of compact JSON
     lambda t: t.replace('"points": [', '"points": [' + "[0.5,0.5]," * 10 ** 6, 1),
     ["layers[0].strokes[0].points", "at most 10000", "found 1000002"]),
    ("nan-literal", lambda t: re.sub(r'"height": -?[0-9.]+', '"height": NaN', t, count=1),
     ["layers[1].primitive.height", "finite", "nan"]),
    ("infinity-literal", lambda t: re.sub(r'"distance": [0-9.]+', '"distance": Infinity', t, count=1),
     ["layers[0].primitive.distance", "finite", "inf"]),
]


@pytest.mark.parametrize("edit, needles", [c[1:] for c in TEXT_CASES],
                         ids=[c[0] for c in TEXT_CASES])
def test_annotation_text_errors(capsys, ws, edit, needles):
    text = ws.ann.read_text(encoding="utf-8")
    bad = edit(text)
    assert bad != text
    ws.ann.write_text(bad, encoding="utf-8")
    line = assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann), *needles)
    assert len(line) < 400


def test_document_too_large(capsys, ws):
    text = ws.ann.read_text(encoding="utf-8")
    ws.ann.write_text(text + " " * (17 * 2 ** 20), encoding="utf-8")
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann), "17 MiB", "at most 16 MiB")


def test_extrusion_reference_later_in_the_list(capsys, ws):
    layers = ws.doc["layers"]
    walls = layers.pop(4)
    layers.insert(2, walls)            # walls now before floor
    ws.write_doc()
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.ann),
                     "layers[2].primitive.reference", "'floor'", "later", "layers[3]")


def test_extrusion_never_touches_its_reference(capsys, ws):
    # The lamp layer is a horizontal_plane holding only the lamp disk, in the
    # middle of the ceiling: the walls never touch it in the image.
    ws.doc["layers"][4]["primitive"]["reference"] = "lamp"
    ws.write_doc()
    assert_bad_input(capsys, ws, ws.extract_argv(quiet=True), "'walls'", "never touches")
    # Without -q the progress lines come first, but still exactly one error
    # line, and it is the last one.
    rc = main(ws.extract_argv())
    _, err = capsys.readouterr()
    assert rc == 2 and "Traceback" not in err
    lines = err.splitlines()
    assert lines[-1].startswith("error: ") and "never touches" in lines[-1]
    assert sum(l.startswith("error:") for l in lines) == 1
    ws.assert_untouched()


def test_empty_selections_warn_and_succeed(capsys, ws):
    ws.doc["layers"] += [
        {"name": "rug", "primitive": {"type": "horizontal_plane", "height": -1.5}, "strokes": []},
        {"name": "shade", "primitive": {"type": "vertical_plane", "distance": 2.0},
         "strokes": [{"mode": "exclude", "radius_deg": 3.0, "points": [[0.5, 0.5], [0.6, 0.5]]}]},
    ]
    ws.write_doc()
    rc = main(ws.extract_argv(quiet=True))
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "Traceback" not in err and "error:" not in err
    warn = [l for l in err.splitlines() if l.startswith("warning:")]
    for name in ("rug", "shade"):
        assert any(f"'{name}'" in l and "empty" in l for l in warn), (name, err)
    assert "rug: 0 px" in out and "shade: 0 px" in out


# --------------------------------------------------------------------------
# the output path

def test_output_folder_missing(capsys, ws):
    target = ws.dir / "no_such_folder" / "out.usda"
    line = assert_bad_input(capsys, ws, ws.extract_argv(output=target),
                            str(ws.dir / "no_such_folder"), "does not exist")
    assert not target.parent.exists()
    assert line


@pytest.mark.parametrize("name", ["out.abc", "out", "out.usdz"])
def test_output_bad_extension(capsys, ws, name):
    target = ws.dir / name
    found = repr(target.suffix) if target.suffix else "no extension"
    assert_bad_input(capsys, ws, ws.extract_argv(output=target), str(target), f"found {found}",
                     ".usda")
    assert not target.exists()


def test_output_is_a_folder(capsys, ws):
    target = ws.dir / "folder.usda"
    target.mkdir()
    assert_bad_input(capsys, ws, ws.extract_argv(output=target), str(target), "folder")
    assert target.is_dir()


def test_residual_name_blocked_by_a_folder(capsys, ws):
    # The new residual's name (its content hash) is learnt from a run into
    # another stage; a folder of that name beside out.usda makes the write
    # fail after the extraction: exit 2, and the good pair stays as it was.
    del ws.doc["layers"][1]                     # the lamp: a different residual
    ws.write_doc()
    rc, _, err = _run(["-q", "extract", str(ws.ann), "-o", str(ws.dir / "other.usda")])
    assert rc == 0, err
    digest = residual_of(ws.dir / "other.usda").name.split(".")[-2]
    for p in ws.dir.glob("other*"):
        p.unlink()
    blocker = ws.dir / f"out_residual.{digest}.exr"
    blocker.mkdir()
    line = assert_bad_input(capsys, ws, ws.extract_argv(quiet=True), "cannot write",
                            str(ws.dir))
    assert "directory" in line
    assert blocker.is_dir()


def _collide_doc_named_usda(ws):
    doc = ws.dir / "ann.usda"
    ws.ann.rename(doc)
    ws.ann = doc
    return doc, "annotation document"


def _collide_relative_path(ws):
    doc, what = _collide_doc_named_usda(ws)
    (ws.dir / "sub").mkdir()
    return ws.dir / "sub" / ".." / "ann.usda", what


def _collide_symlink_to_doc(ws):
    link = ws.dir / "link.usda"
    link.symlink_to(ws.ann)
    return link, "annotation document"


def _collide_hard_link_to_probe(ws):
    link = ws.dir / "hard.usdc"
    os.link(ws.probe, link)
    return link, "probe"


def _collide_probe_named_as_residual(ws):
    probe = ws.dir / "out_residual.0123abcd.exr"
    ws.probe.rename(probe)
    ws.doc["probe"] = probe.name
    ws.write_doc()
    return ws.stage, "probe"


@pytest.mark.parametrize("setup", [_collide_doc_named_usda, _collide_relative_path,
                                   _collide_symlink_to_doc, _collide_hard_link_to_probe,
                                   _collide_probe_named_as_residual],
                         ids=lambda f: f.__name__[len("_collide_"):])
def test_output_that_would_destroy_an_input_is_refused(capsys, ws, monkeypatch, setup):
    import envydepth_usd.pipeline as pipeline

    output, what = setup(ws)
    inputs = {p: p.read_bytes() for p in (ws.ann, ws.dir / ws.doc["probe"])}
    monkeypatch.setattr(pipeline, "extract", lambda *a, **k: pytest.fail("extraction ran"))
    assert_bad_input(capsys, ws, ws.extract_argv(output=output), str(output), what)
    assert {p: p.read_bytes() for p in inputs} == inputs


def test_read_only_folder_is_refused_before_any_work(capsys, ws, monkeypatch):
    import errno

    import envydepth_usd.atomic as atomic
    import envydepth_usd.pipeline as pipeline

    real_open = os.open

    def read_only(path, flags, *args):
        if flags & os.O_CREAT:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(atomic.os, "open", read_only)
    monkeypatch.setattr(pipeline, "extract", lambda *a, **k: pytest.fail("extraction ran"))
    assert_bad_input(capsys, ws, ws.extract_argv(),
                     f"cannot write {ws.dir}: read-only file system")


def test_os_error_while_writing_is_bad_input(capsys, ws, monkeypatch):
    import errno

    from envydepth_usd.usd import author

    def full(layer, tmp, fmt, final):
        tmp.write_bytes(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(author, "_export_layer", full)
    del ws.doc["layers"][1]                     # a new residual would be written
    ws.write_doc()
    assert_bad_input(capsys, ws, ws.extract_argv(quiet=True),
                     f"cannot write {ws.dir}: no space left on device")


def test_not_enough_memory_is_refused_before_any_work(capsys, ws, monkeypatch):
    import envydepth_usd.pipeline as pipeline
    from envydepth_usd.memory import estimate_bytes

    monkeypatch.setenv("ENVYDEPTH_MEMORY_LIMIT", "2M")
    monkeypatch.setattr(pipeline, "extract", lambda *a, **k: pytest.fail("extraction ran"))
    from envydepth_usd.selection import work_shape
    hc, wc = work_shape(H, W, ws.doc["selection"]["sigma_s"])
    need = estimate_bytes(H, W, len(ws.doc["layers"]), hc * wc)
    assert_bad_input(capsys, ws, ws.extract_argv(), str(ws.probe),
                     f"needs about {need / 1e6:.0f} MB", "2 MB available",
                     "use a smaller probe or --work-height")


def test_memory_error_is_bad_input(capsys, ws, monkeypatch):
    import envydepth_usd.pipeline as pipeline

    def oom(*args, **kwargs):
        raise MemoryError("Unable to allocate 7.00 GiB")

    monkeypatch.setattr(pipeline, "extract", oom)
    assert_bad_input(capsys, ws, ws.extract_argv(), "needs about", "available",
                     "use a smaller probe or --work-height")


# --------------------------------------------------------------------------
# success

def test_extract_success(capsys, ws):
    from envydepth_usd.usd import read_stage

    ws.residual.unlink()
    ws.stage.unlink()
    rc = main(ws.extract_argv())
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "Traceback" not in err and "error:" not in err and "warning:" not in err
    lines = out.splitlines()
    assert len(lines) == 1, out
    summary = lines[0]
    names = [l["name"] for l in ws.doc["layers"]]
    for name in names:
        assert f"{name}: " in summary
    assert "VPLs" in summary and "total power" in summary
    assert re.search(r"\| \d+\.\d\d s$", summary), summary

    assert ws.stage.is_file() and ws.residual.is_file()
    contents = read_stage(ws.stage)
    assert [l.name for l in contents.annotations.layers] == names
    assert [l.to_dict() for l in contents.annotations.layers] == ws.doc["layers"]
    assert contents.residual_path == ws.residual.resolve()

    counts = {m.group(1): int(m.group(3)) for m in LAYER_RE.finditer(summary) if m.group(3)}
    assert set(counts) == set(names)           # every layer here is local
    assert {k: len(v) for k, v in contents.layers.items()} == counts
    total = int(re.search(r"\| (\d+) VPLs, total power", summary).group(1))
    assert total == sum(counts.values())


def test_info(capsys, good):
    rc = main(["info", str(good["dir"] / STAGE)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    for lay in good["doc"]["layers"]:
        assert lay["name"] in out
    assert "VPLs" in out and residual_of(good["dir"] / STAGE).name in out


def test_info_missing_stage(capsys, tmp_path):
    missing = tmp_path / "nothing.usda"
    rc = main(["info", str(missing)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and "Traceback" not in err
    assert err.splitlines() == [err.strip()] and err.startswith("error: ")
    assert str(missing) in err and "not found" in err


def test_info_not_a_stage(capsys, good):
    rc = main(["info", str(good["dir"] / "ann.json")])
    _, err = capsys.readouterr()
    assert rc == 2 and "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.startswith("error: ")
    assert "ann.json" in err


NON_FINITE = re.compile(r"(?<![\w.])(-?inf|nan)(?![\w.])", re.IGNORECASE)


@pytest.mark.parametrize("length, peak", [(1e5, None), (1e5, 1e20), (1e-3, 1e20), (1e-3, None)],
                         ids=["far", "far-and-bright", "near-and-bright", "near"])
def test_stages_at_the_range_limits_hold_only_finite_numbers(capsys, ws, radiance, length, peak):
    # Every length at its limit (LENGTH_RANGE) and, for some, the probe's
    # exposure raised until its brightest pixel is at MAX_RADIANCE: the stage
    # is written with finite values throughout (the .usda text holds no inf
    # or nan, in any variant).
    for lay in ws.doc["layers"]:
        p = lay["primitive"]
        if "height" in p:
            p["height"] = math.copysign(length, p["height"])
        if "distance" in p:
            p["distance"] = length
    ws.write_doc()
    if peak is not None:
        write_exr(ws.probe, radiance * np.float32(peak / float(radiance.max()) * 0.999))
    rc = main(ws.extract_argv(quiet=True))
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "RuntimeWarning" not in err
    assert rc == 0, err
    for line in err.splitlines():              # no bare numpy warning: each names a file
        assert line.startswith("warning: ") and str(ws.dir) in line, line
    text = ws.stage.read_text(encoding="utf-8")
    body = re.sub(r"string \"envydepth:annotations\" = '.*?'\n", "", text, flags=re.S)
    assert not NON_FINITE.search(body), NON_FINITE.search(body).group(0)
    from pxr import Sdf
    doc = Sdf.Layer.FindOrOpen(str(ws.stage)).customLayerData["envydepth:annotations"]
    json.loads(doc, parse_constant=lambda c: pytest.fail(f"{c} in the embedded document"))
    assert main(["export-vpls", str(ws.stage), "-o", str(ws.dir / "v.txt")]) == 0
    assert not NON_FINITE.search((ws.dir / "v.txt").read_text())


def _edited_stage(ws, old: str, new: str) -> Path:
    text = ws.stage.read_text(encoding="utf-8")
    assert old in text
    ws.stage.write_text(text.replace(old, new, 1), encoding="utf-8")
    return ws.stage


def _stage_commands(ws):
    return {"info": ["info", str(ws.stage)],
            "export-vpls": ["export-vpls", str(ws.stage), "-o", str(ws.dir / "v.txt")],
            "preview": ["preview", str(ws.stage), "-o", str(ws.dir / "p.png"),
                        "--width", "16", "--height", "16"]}


@pytest.mark.parametrize("command", ["info", "export-vpls", "preview"])
@pytest.mark.parametrize("new", ['"type": []', '"type": {}', '"type": 1e999'])
def test_stage_with_a_malformed_embedded_document(capsys, ws, command, new):
    # The stage reader validates the embedded document as the loader does.
    _edited_stage(ws, '"type": "vertical_plane"', new)    # layers[0], the window
    argv = _stage_commands(ws)[command]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, err
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err
    assert str(ws.stage) in err and "embedded annotation document" in err
    assert "layers[0].primitive.type" in err
    assert not (ws.dir / "v.txt").exists() and not (ws.dir / "p.png").exists()


def test_info_warns_of_an_unknown_light_variant(capsys, ws):
    _edited_stage(ws, 'lightRepresentation = "disks"', 'lightRepresentation = "bogus"')
    rc = main(["info", str(ws.stage)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    warn = [l for l in err.splitlines() if l.startswith("warning:")]
    assert len(warn) == 1 and "'bogus'" in warn[0] and "not one of its variants" in warn[0]
    assert str(ws.stage) in warn[0] and "/Lights" in warn[0]
    assert "bogus (0 SphereLights)" not in out
    assert "not a variant of the stage" in out


@pytest.mark.parametrize("command", ["export-vpls", "preview"])
def test_output_over_the_input_stage_is_refused(capsys, ws, command):
    argv = _stage_commands(ws)[command]
    argv[argv.index("-o") + 1] = str(ws.stage)
    assert_bad_input(capsys, ws, argv, str(ws.stage), "input stage")


@pytest.mark.parametrize("engine, height", [("exact", 32), ("fine", 128)])
def test_extract_selection_engines(capsys, tmp_path, room, engine, height):
    # exact: a probe small enough for the full kernel; fine: one the engine
    # sub-samples (128x256 onto its 48x96 grid), so the fine node model selects
    write_exr(tmp_path / "small.exr", room.render(height, 2 * height)[0])
    _write_doc(tmp_path / "small.json", room_annotation(room, probe="small.exr", window_distance=3.0))
    out_stage = tmp_path / "small.usdc"
    rc = main(["-q", "extract", str(tmp_path / "small.json"), "-o", str(out_stage),
               "--selection", engine])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "Traceback" not in err and "error:" not in err
    assert len(out.splitlines()) == 1 and "VPLs" in out
    assert out_stage.is_file() and residual_of(out_stage).is_file()


def test_unknown_selection_engine_is_a_usage_error(capsys, ws):
    with pytest.raises(SystemExit) as exc:
        main(["extract", str(ws.ann), "-o", str(ws.stage), "--selection", "slow"])
    assert exc.value.code == 2
    _, err = capsys.readouterr()
    assert "slow" in err and "Traceback" not in err


@pytest.mark.parametrize("sub", ["", "inner"], ids=["is-a-file", "under-a-file"])
def test_demo_output_folder_blocked_by_a_file(capsys, tmp_path, sub):
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    folder = blocker / sub if sub else blocker
    rc = main(["-q", "demo", "-o", str(folder)])
    out, err = capsys.readouterr()
    assert rc == 2, err
    assert out == "" and "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.startswith("error: ")
    assert str(folder) in err
    assert blocker.read_text() == "not a folder"


# --------------------------------------------------------------------------
# internal errors

def test_internal_error_exits_1(capsys, ws, monkeypatch):
    import envydepth_usd.pipeline as pipeline

    def boom(*args, **kwargs):
        raise RuntimeError("kaboom in extract")

    monkeypatch.setattr(pipeline, "extract", boom)
    ws.snapshot()
    rc = main(ws.extract_argv(quiet=True))
    out, err = capsys.readouterr()
    assert rc == 1
    assert out == ""
    last = err.splitlines()[-1]
    assert "internal error" in last and "RuntimeError" in last and "kaboom in extract" in last
    assert "error: " not in err.replace("internal error: ", "")   # not dressed up as bad input
    ws.assert_untouched()


# --------------------------------------------------------------------------
# the installed console script

def test_console_script(ws):
    exe = Path(sys.executable).with_name("envydepth")
    if not exe.is_file():
        exe = Path(__file__).resolve().parents[1] / ".venv" / "bin" / "envydepth"
    if not exe.is_file():
        pytest.skip("the envydepth console script is not installed")
    # Bad input: exit status 2, one line.
    ws.doc["layers"][1]["primitive"]["height"] = 0
    ws.write_doc()
    ws.snapshot()
    p = subprocess.run([str(exe), "extract", str(ws.ann), "-o", str(ws.stage)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stdout == ""
    assert p.stderr.splitlines() == [p.stderr.strip()]
    assert p.stderr.startswith("error: ") and "layers[1].primitive.height" in p.stderr
    ws.assert_untouched()
    # Good input: exit status 0, the summary on stdout, progress on stderr.
    ws.doc["layers"][1]["primitive"]["height"] = 1.3
    ws.write_doc()
    p = subprocess.run([str(exe), "extract", str(ws.ann), "-o", str(ws.stage)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert len(p.stdout.splitlines()) == 1 and "VPLs" in p.stdout
    assert "Traceback" not in p.stderr and "error:" not in p.stderr


def test_gui_quit_when_ready_on_a_bad_document_is_bad_input(tmp_path):
    # A subprocess: the window is made (offscreen) and must not wait for anyone.
    # What it shows when all is well: tests/test_wheel_install.py.
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    p = subprocess.run([sys.executable, "-m", "envydepth_usd.cli", "gui", "--quit-when-ready",
                        str(bad)], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and p.stdout == ""
    errors = [l for l in p.stderr.splitlines() if l.startswith("error: ")]
    assert errors == [f"error: {bad}: not valid JSON: Expecting property name enclosed in "
                      "double quotes at line 1 column 2"] and "Traceback" not in p.stderr
    assert sorted(f.name for f in tmp_path.iterdir()) == ["bad.json"]


def test_quiet_flag_works_after_the_subcommand(tmp_path, capsys):
    from envydepth_usd.cli import build_parser
    args = build_parser().parse_args(["extract", "a.json", "-o", "s.usda", "-q"])
    assert args.quiet is True
    args = build_parser().parse_args(["extract", "a.json", "-o", "s.usda"])
    assert args.quiet is False
