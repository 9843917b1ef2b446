"""The annotation document: load, validate and save (docs/formats/annotations.md).

An annotation document is everything a user decided about one probe: the
strokes, the propagation parameters and the primitive of each layer. This
module loads, validates and saves it; it knows nothing of images or USD.

Validation happens once, up front, and every error is an
:class:`~envydepth_usd.errors.AnnotationError` whose ``where`` is the field
path (``layers[2].primitive.height``) and whose message names the bad value.
Loading then saving gives back the same document: fields the user left out
(optional selection parameters, ``max_distance``) stay out.
"""

from __future__ import annotations

import json
import math
import re
import reprlib
from pathlib import Path

from .document import (FORMAT, PRIMITIVE_TYPES, READ_VERSIONS, SELECTION_DEFAULTS,  # noqa: F401
                       SELECTION_VERSION_2, STROKE_MODES, VERSION, Annotations, Layer, Primitive,
                       SelectionParams, Stroke, SunParams, SunSource)
from .errors import AnnotationError, InputError

__all__ = ["FORMAT", "VERSION", "READ_VERSIONS", "PRIMITIVE_TYPES", "SELECTION_DEFAULTS", "SELECTION_RANGES",
           "LENGTH_RANGE", "MAX_RADIUS_DEG", "MAX_DOCUMENT_BYTES", "MAX_LAYERS",
           "MAX_STROKES_PER_LAYER", "MAX_POINTS_PER_STROKE", "MAX_POINTS",
           "MAX_STROKE_SAMPLES", "MAX_STROKE_LENGTH",
           "MAX_NAME_LENGTH", "MAX_PATH_LENGTH",
           "SUN_ANGLE_RANGE", "Stroke", "Primitive", "Layer", "SelectionParams", "SunSource",
           "SunParams", "Annotations",
           "load_annotations", "parse_annotations", "parse_primitive", "save_annotations",
           "decode_json",
           "sanitize_prim_name"]


# Ranges and limits: limits.py (re-exported here).
from .limits import (LENGTH_RANGE, MAX_DOCUMENT_BYTES, MAX_LAYERS, MAX_NAME_LENGTH, MAX_PATH_LENGTH,  # noqa: E402
                     MAX_POINTS, MAX_POINTS_PER_STROKE, MAX_RADIUS_DEG, MAX_STROKE_LENGTH,
                     MAX_STROKE_SAMPLES, MAX_STROKES_PER_LAYER, SELECTION_RANGES, SUN_ANGLE_RANGE)

_repr = reprlib.Repr()
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlist = 6
_repr.maxdict = 6
_repr.maxlevel = 3


def _show(value) -> str:
    """A short repr for messages: long strings and lists cut, deep nesting
    and integers of thousands of digits summarised."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 30:
        return f"an integer of about {int(abs(value).bit_length() * 0.30103) + 1} digits"
    try:
        return _repr.repr(value)
    except (ValueError, RecursionError):
        return f"a {type(value).__name__}"


# --------------------------------------------------------------------------
# validation helpers

def _fail(where: str, message: str):
    raise AnnotationError(message, where)


def _check_keys(obj: dict, where: str, allowed: tuple[str, ...]):
    extra = [k for k in obj if k not in allowed]
    if extra:
        _fail(where, f"unknown field(s) {', '.join(_show(k) for k in extra[:5])}; "
                     f"allowed: {', '.join(allowed)}")


def _number(value, where: str, *, positive=False, nonzero=False, integer=False,
            between=None, below=None):
    """A finite number (int or float, not bool) with the checks asked for;
    ``between=(lo, hi)`` bounds its magnitude, ``below`` excludes ``hi``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f"expected a number, found {_show(value)}")
    # Integers of any size are valid JSON; compare before any float().
    if isinstance(value, int) and abs(value) > 1e300:
        _fail(where, f"expected an ordinary number, found {_show(value)}")
    if not math.isfinite(value):
        _fail(where, f"expected a finite number, found {_show(value)}")
    if integer and (not float(value).is_integer()):
        _fail(where, f"expected a whole number, found {_show(value)}")
    if positive and not value > 0:
        _fail(where, f"must be greater than 0, found {_show(value)}")
    if nonzero and value == 0:
        _fail(where, f"must not be zero, found {_show(value)}")
    if between is not None:
        lo, hi = between
        mag = abs(value)
        if mag < lo or mag > hi or (below and mag >= hi):
            sign = "the magnitude of " if nonzero else ""
            upper = f"below {hi:g}" if below else f"at most {hi:g}"
            _fail(where, f"{sign}the value must be at least {lo:g} and {upper}, "
                         f"found {_show(value)}")
    return int(value) if integer else value


def _needs_version(version: int, since: int, where: str) -> None:
    """Refuse a field that a document of an earlier ``version`` cannot hold."""
    if version < since:
        _fail(where, f"this field is new in version {since}; the document says version "
                     f"{version}: set \"version\": {since} (the tool still reads {version})")


def _string(value, where: str, what: str, limit: int = MAX_NAME_LENGTH) -> str:
    if not isinstance(value, str) or not value.strip():
        _fail(where, f"expected {what}, found {_show(value)}")
    if len(value) > limit:
        _fail(where, f"at most {limit} characters, found {len(value)}")
    return value


_COLOUR = re.compile(r"#[0-9a-fA-F]{6}")


def _parse_colour(value, where: str, version: int) -> str:
    """A layer's display colour, ``"#rrggbb"`` (version 2), kept as written."""
    _needs_version(version, 2, where)
    if not isinstance(value, str) or not _COLOUR.fullmatch(value):
        _fail(where, f"expected a colour as \"#rrggbb\" (six hex digits), found {_show(value)}")
    return value


def _parse_stroke(obj, where: str) -> Stroke:
    if not isinstance(obj, dict):
        _fail(where, f"expected an object, found {type(obj).__name__}")
    _check_keys(obj, where, ("mode", "radius_deg", "points"))
    for k in ("mode", "radius_deg", "points"):
        if k not in obj:
            _fail(f"{where}.{k}", "missing")
    mode = obj["mode"]
    if not isinstance(mode, str) or mode not in STROKE_MODES:
        _fail(f"{where}.mode", f"expected 'include' or 'exclude', found {_show(mode)}")
    radius = _number(obj["radius_deg"], f"{where}.radius_deg", positive=True)
    if radius > MAX_RADIUS_DEG:
        _fail(f"{where}.radius_deg", f"brush radius must be at most {MAX_RADIUS_DEG:g} "
                                     f"degrees, found {_show(radius)}")
    pts = obj["points"]
    if not isinstance(pts, list) or len(pts) < 1:
        _fail(f"{where}.points", f"expected a list of at least one [u, v] point, "
                                 f"found {_show(pts)}")
    if len(pts) > MAX_POINTS_PER_STROKE:
        _fail(f"{where}.points", f"a stroke has at most {MAX_POINTS_PER_STROKE} points, "
                                 f"found {len(pts)}; split it or simplify it")
    out = []
    for i, p in enumerate(pts):
        pw = f"{where}.points[{i}]"
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            _fail(pw, f"expected [u, v], found {_show(p)}")
        u = _number(p[0], f"{pw}[0]")
        v = _number(p[1], f"{pw}[1]")
        if not 0.0 <= u < 1.0:
            _fail(f"{pw}[0]", f"u must be in [0, 1), found {_show(u)}")
        if not 0.0 <= v <= 1.0:
            _fail(f"{pw}[1]", f"v must be in [0, 1], found {_show(v)}")
        out.append((u, v))
    return Stroke(mode=mode, radius_deg=radius, points=tuple(out))


def _angle(value, where: str, lo: float, hi: float) -> float:
    value = _number(value, where)
    if not lo <= value <= hi:
        _fail(where, f"must be in [{lo:g}, {hi:g}] degrees, found {_show(value)}")
    return value


def _parse_direction(obj, where: str, keys: tuple[str, ...]) -> tuple:
    if not isinstance(obj, dict):
        _fail(where, f"expected an object with {' and '.join(keys)}, found {_show(obj)}")
    _check_keys(obj, where, keys)
    for k in keys:
        if k not in obj:
            _fail(f"{where}.{k}", "missing")
    az = _angle(obj["azimuth"], f"{where}.azimuth", -180.0, 180.0)
    el = _angle(obj["elevation"], f"{where}.elevation", -90.0, 90.0)
    if "angle" not in keys:
        return az, el
    a = _number(obj["angle"], f"{where}.angle", positive=True)
    return az, el, _angle(a, f"{where}.angle", *SUN_ANGLE_RANGE)


def _parse_sun(obj, version: int) -> SunParams:
    """The version-2 ``sun`` object (docs/formats/annotations.md, "sun")."""
    _needs_version(version, 2, "sun")
    if not isinstance(obj, dict):
        _fail("sun", f"expected an object, found {_show(obj)}")
    _check_keys(obj, "sun", ("detect", "sources", "keep_local"))
    detect = obj.get("detect")
    if "detect" in obj and not isinstance(detect, bool):
        _fail("sun.detect", f"expected true or false, found {_show(detect)}")
    for key in ("sources", "keep_local"):
        if key in obj and (not isinstance(obj[key], list) or len(obj[key]) > MAX_LAYERS):
            _fail(f"sun.{key}", f"expected a list of at most {MAX_LAYERS} objects, found "
                                f"{_show(obj[key])}")
    sources = keep = None
    if "sources" in obj:
        sources = []
        for i, so in enumerate(obj["sources"]):
            w = f"sun.sources[{i}]"
            if not isinstance(so, dict) or "strokes" not in so:
                sources.append(SunSource(*_parse_direction(so, w, ("azimuth", "elevation", "angle"))))
                continue
            _check_keys(so, w, ("strokes",))
            st = so["strokes"]
            if not isinstance(st, list) or not st or len(st) > MAX_STROKES_PER_LAYER:
                _fail(f"{w}.strokes", f"expected a list of 1 to {MAX_STROKES_PER_LAYER} "
                                      f"include strokes, found {_show(st)}")
            strokes = tuple(_parse_stroke(s, f"{w}.strokes[{j}]") for j, s in enumerate(st))
            for j, s in enumerate(strokes):
                if s.mode != "include":
                    _fail(f"{w}.strokes[{j}].mode", "a source's strokes paint its pixels: "
                                                    f"expected 'include', found {_show(s.mode)}")
            sources.append(SunSource(strokes=strokes))
        sources = tuple(sources)
    if "keep_local" in obj:
        keep = tuple(_parse_direction(ko, f"sun.keep_local[{i}]", ("azimuth", "elevation"))
                     for i, ko in enumerate(obj["keep_local"]))
    return SunParams(detect=detect, sources=sources, keep_local=keep)


def parse_primitive(obj, where: str = "primitive") -> Primitive:
    """Validate one primitive object (the ``primitive`` of a layer) by the
    document's rules; errors are :class:`AnnotationError` naming ``where``."""
    if not isinstance(obj, dict):
        _fail(where, f"expected an object with a 'type', found {_show(obj)}")
    if "type" not in obj:
        _fail(f"{where}.type", "missing")
    ptype = obj["type"]
    if not isinstance(ptype, str) or ptype not in PRIMITIVE_TYPES:
        _fail(f"{where}.type", f"unknown primitive type {_show(ptype)}; "
                               f"expected one of {', '.join(PRIMITIVE_TYPES)}")
    required, optional = PRIMITIVE_TYPES[ptype]
    _check_keys(obj, where, ("type",) + required + optional)
    params = {}
    for k in required:
        if k not in obj:
            _fail(f"{where}.{k}", f"missing (required by {ptype})")
    for k in required + optional:
        if k not in obj:
            continue
        w = f"{where}.{k}"
        val = obj[k]
        if k == "height":
            val = _number(val, w, nonzero=True, between=LENGTH_RANGE)
        elif k in ("distance", "max_distance"):
            val = _number(val, w, positive=True, between=LENGTH_RANGE)
        elif k == "reference":
            if not isinstance(val, str) or not val:
                _fail(w, f"expected the name of an earlier horizontal_plane layer, "
                         f"found {_show(val)}")
        params[k] = val
    return Primitive(type=ptype, params=params)


def _stroke_work(stroke: Stroke) -> tuple[float, int]:
    """Polyline length (the bound of strokes.sample_polyline) and number of
    brush samples of one stroke. Plain Python: reading a stage validates
    its embedded document, and ``envydepth info`` does not import numpy."""
    pts = stroke.points
    if len(pts) < 2:
        return 0.0, 1
    step = max(math.radians(stroke.radius_deg) * 0.25, 1e-4)
    length, samples = 0.0, 1
    for (u0, v0), (u1, v1) in zip(pts, pts[1:]):
        du = (u1 - u0 + 0.5) % 1.0 - 0.5
        segment = math.hypot(2 * math.pi * du, math.pi * (v1 - v0))
        length += segment
        samples += max(1, math.ceil(segment / step))
    return length, samples


def _check_stroke_work(layers) -> None:
    length = samples = 0
    for lay in layers:
        for st in lay.strokes:
            l, n = _stroke_work(st)
            length += l
            samples += n
    if samples > MAX_STROKE_SAMPLES:
        _fail("layers", f"the strokes need {samples} brush samples, at most "
                        f"{MAX_STROKE_SAMPLES} are allowed (points far apart with a small "
                        "brush); simplify the strokes or use a larger radius")
    if length > MAX_STROKE_LENGTH:
        _fail("layers", f"the strokes are {length:.0f} radians long in all, at most "
                        f"{MAX_STROKE_LENGTH:g}; simplify the strokes")


_PRIM_NAME_BAD = re.compile(r"[^A-Za-z0-9_]")


def sanitize_prim_name(name: str) -> str:
    """A valid USD prim name for a layer name: characters other than ASCII
    letters, digits and ``_`` become ``_``; a leading digit gets a ``_``."""
    s = _PRIM_NAME_BAD.sub("_", name)
    if not s or s[0].isdigit():
        s = "_" + s
    return s


def parse_annotations(doc, source=None) -> Annotations:
    """Validate a decoded JSON document and return :class:`Annotations`.

    Raises
    ------
    AnnotationError
        With the field path and the bad value.
    """
    where0 = str(source) if source is not None else "annotations"
    if not isinstance(doc, dict):
        raise AnnotationError(f"expected a JSON object at the top level, found {type(doc).__name__}", where0)
    if doc.get("format") != FORMAT:
        _fail("format", f"expected {FORMAT!r}, found {_show(doc.get('format'))}; "
                        "is this an EnvyDepth annotation document?")
    version = doc.get("version")
    if type(version) is not int or version not in READ_VERSIONS:
        _fail("version", f"this tool reads versions {' and '.join(map(str, READ_VERSIONS))}, "
                         f"found {_show(version)}")
    _check_keys(doc, "(document)", ("format", "version", "probe", "probe_colorspace",
                                    "selection", "layers", "sun"))
    probe = _string(doc.get("probe"), "probe", "the path of the probe image", MAX_PATH_LENGTH)
    cs = doc.get("probe_colorspace")
    if cs is not None:
        cs = _string(cs, "probe_colorspace", "an OCIO colour space name or null")

    has_sel = "selection" in doc
    sel_obj = doc.get("selection", {})
    if not isinstance(sel_obj, dict):
        _fail("selection", f"expected an object, found {_show(sel_obj)}")
    _check_keys(sel_obj, "selection", tuple(SELECTION_DEFAULTS))
    sel = {}
    for k in SELECTION_DEFAULTS:
        if k in sel_obj:
            if k in SELECTION_VERSION_2:
                _needs_version(version, 2, f"selection.{k}")
            sel[k] = _number(sel_obj[k], f"selection.{k}", positive=True,
                             integer=(k == "iterations"), between=SELECTION_RANGES[k],
                             below=(k == "epsilon"))

    layers_obj = doc.get("layers")
    if not isinstance(layers_obj, list):
        _fail("layers", f"expected a list of layers, found {_show(layers_obj)}")
    if len(layers_obj) > MAX_LAYERS:
        _fail("layers", f"at most {MAX_LAYERS} layers, found {len(layers_obj)}")
    total_points = 0
    for i, lo in enumerate(layers_obj):
        strokes_obj = lo.get("strokes", []) if isinstance(lo, dict) else []
        if isinstance(strokes_obj, list):
            if len(strokes_obj) > MAX_STROKES_PER_LAYER:
                _fail(f"layers[{i}].strokes", f"a layer has at most {MAX_STROKES_PER_LAYER} "
                                              f"strokes, found {len(strokes_obj)}")
            for j, st in enumerate(strokes_obj):
                pts = st.get("points") if isinstance(st, dict) else None
                if isinstance(pts, list):
                    if len(pts) > MAX_POINTS_PER_STROKE:
                        _fail(f"layers[{i}].strokes[{j}].points",
                              f"a stroke has at most {MAX_POINTS_PER_STROKE} points, found "
                              f"{len(pts)}; split it or simplify it")
                    total_points += len(pts)
    if total_points > MAX_POINTS:
        _fail("layers", f"a document has at most {MAX_POINTS} stroke points in all, found "
                        f"{total_points}; simplify the strokes")
    layers: list[Layer] = []
    seen: dict[str, int] = {}
    seen_prim: dict[str, str] = {}
    for i, lo in enumerate(layers_obj):
        w = f"layers[{i}]"
        if not isinstance(lo, dict):
            _fail(w, f"expected an object, found {_show(lo)}")
        _check_keys(lo, w, ("name", "primitive", "strokes", "colour"))
        name = lo.get("name")
        if not isinstance(name, str) or not name.strip():
            _fail(f"{w}.name", f"layer names must be non-empty strings, found {_show(name)}")
        name = _string(name, f"{w}.name", "a layer name")
        if name in seen:
            _fail(f"{w}.name", f"duplicate layer name {_show(name)} (also layers[{seen[name]}])")
        pn = sanitize_prim_name(name)
        if pn in seen_prim:
            _fail(f"{w}.name", f"layer name {_show(name)} becomes USD prim name {_show(pn)}, "
                               f"the same as layer {_show(seen_prim[pn])}; rename one")
        seen[name] = i
        seen_prim[pn] = name
        if "primitive" not in lo:
            _fail(f"{w}.primitive", "missing")
        prim = parse_primitive(lo["primitive"], f"{w}.primitive")
        if prim.type == "extrusion":
            ref = prim.params["reference"]
            rw = f"{w}.primitive.reference"
            if ref == name:
                _fail(rw, f"layer {_show(name)} references itself; an extrusion references "
                          "an earlier horizontal_plane layer")
            later = [j for j, o in enumerate(layers_obj) if isinstance(o, dict) and o.get("name") == ref]
            if ref not in seen:
                if later:
                    _fail(rw, f"reference {_show(ref)} is layers[{later[0]}], which comes later; "
                              "an extrusion must reference an earlier layer")
                _fail(rw, f"no layer named {_show(ref)}; an extrusion references an earlier "
                          "horizontal_plane layer")
            ref_layer = layers[seen[ref]]
            if ref_layer.primitive.type != "horizontal_plane":
                _fail(rw, f"reference {_show(ref)} is a {ref_layer.primitive.type}, "
                          "an extrusion must stand on a horizontal_plane")
        strokes_obj = lo.get("strokes", [])
        if not isinstance(strokes_obj, list):
            _fail(f"{w}.strokes", f"expected a list, found {_show(strokes_obj)}")
        strokes = tuple(_parse_stroke(s, f"{w}.strokes[{j}]") for j, s in enumerate(strokes_obj))
        colour = _parse_colour(lo["colour"], f"{w}.colour", version) if "colour" in lo else None
        layers.append(Layer(name=name, primitive=prim, strokes=strokes, colour=colour))
    sun = _parse_sun(doc["sun"], version) if "sun" in doc else None
    sun_strokes = [s for so in (sun.sources or ()) for s in so.strokes] if sun else []
    _check_stroke_work(layers + [Layer("sun", Primitive("distant"), tuple(sun_strokes))])

    return Annotations(probe=probe, layers=tuple(layers), probe_colorspace=cs,
                       selection=SelectionParams(**sel), has_selection=has_sel,
                       source=Path(source) if source is not None else None, version=version,
                       sun=sun)


def load_annotations(path) -> Annotations:
    """Read and validate an annotation document from a JSON file."""
    path = Path(path)
    if path.is_dir():
        raise InputError("is a folder; expected an annotation document (.json)", str(path))
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise InputError("annotation document not found", str(path)) from None
    except OSError as e:
        raise InputError(f"cannot read the annotation document ({e})", str(path)) from None
    if size > MAX_DOCUMENT_BYTES:
        raise InputError(f"the annotation document is {size / 2**20:.0f} MiB; at most "
                         f"{MAX_DOCUMENT_BYTES // 2**20} MiB are read (is it the right file?)",
                         str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("annotation document not found", str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the annotation document ({e})", str(path)) from None
    doc = decode_json(text, str(path))
    try:
        return parse_annotations(doc, source=path)
    except AnnotationError as e:
        where = e.where if e.where == str(path) else f"{path}: {e.where}"
        raise AnnotationError(e.detail, where) from None


def decode_json(text: str, where: str):
    """``json.loads`` with every failure an InputError naming ``where``:
    invalid JSON, nesting deeper than Python's recursion limit, integers of
    more than 4300 digits."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}",
                         where) from None
    except RecursionError:
        raise InputError("not a usable JSON document: nested too deeply", where) from None
    except ValueError as e:         # int digits limit
        raise InputError(f"not a usable JSON document: a number is too long ({e})",
                         where) from None


def save_annotations(annotations: Annotations, path) -> None:
    """Write the document as JSON, atomically (temp file, then rename)."""
    from .atomic import atomic_write_text
    atomic_write_text(Path(path), annotations.to_json())
