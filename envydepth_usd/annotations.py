"""The annotation document, format 1 (docs/formats/annotations.md).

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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .errors import AnnotationError, InputError

__all__ = ["FORMAT", "VERSION", "PRIMITIVE_TYPES", "SELECTION_DEFAULTS",
           "Stroke", "Primitive", "Layer", "SelectionParams", "Annotations",
           "load_annotations", "parse_annotations", "parse_primitive", "save_annotations",
           "sanitize_prim_name"]

FORMAT = "envydepth-annotations"
VERSION = 1

#: Primitive type -> (required parameters, optional parameters).
PRIMITIVE_TYPES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "horizontal_plane": (("height",), ("max_distance",)),
    "vertical_plane": (("distance",), ("max_distance",)),
    "extrusion": (("reference",), ("max_distance",)),
    "distant": ((), ()),
}

#: The project's documented defaults (paper, section 4.1). ``sigma_r`` divides
#: the squared range distance (log10 radiance, see selection/exact.py) and
#: ``sigma_s`` the squared great-circle distance in radians, as in eq. 8.
SELECTION_DEFAULTS = {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200,
                      "epsilon": 1e-4}

STROKE_MODES = ("include", "exclude")


@dataclass(frozen=True)
class Stroke:
    """One painted polyline: ``points`` are ``(u, v)`` texture coordinates,
    ``radius_deg`` the brush radius as a great-circle angle."""

    mode: str
    radius_deg: float
    points: tuple[tuple[float, float], ...]

    def to_dict(self) -> dict:
        return {"mode": self.mode, "radius_deg": self.radius_deg,
                "points": [list(p) for p in self.points]}


@dataclass(frozen=True)
class Primitive:
    """A primitive type and its parameters, exactly as written."""

    type: str
    params: dict = field(default_factory=dict)

    @property
    def is_local(self) -> bool:
        return self.type != "distant"

    @property
    def max_distance(self) -> float | None:
        return self.params.get("max_distance")

    def to_dict(self) -> dict:
        return {"type": self.type, **self.params}


@dataclass(frozen=True)
class Layer:
    name: str
    primitive: Primitive
    strokes: tuple[Stroke, ...] = ()

    def to_dict(self) -> dict:
        return {"name": self.name, "primitive": self.primitive.to_dict(),
                "strokes": [s.to_dict() for s in self.strokes]}


@dataclass(frozen=True)
class SelectionParams:
    """Propagation parameters as written; ``None`` means "not given"."""

    sigma_r: float | None = None
    sigma_s: float | None = None
    iterations: int | None = None
    epsilon: float | None = None

    def resolved(self) -> dict:
        """The parameters with the documented defaults filled in."""
        out = dict(SELECTION_DEFAULTS)
        for k in out:
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in SELECTION_DEFAULTS
                if getattr(self, k) is not None}


@dataclass(frozen=True)
class Annotations:
    """A validated annotation document.

    ``source`` is the path it was loaded from (not serialised); the probe
    path resolves against its folder.
    """

    probe: str
    layers: tuple[Layer, ...]
    probe_colorspace: str | None = None
    selection: SelectionParams = SelectionParams()
    has_selection: bool = True
    source: Path | None = None

    def probe_path(self) -> Path:
        p = Path(self.probe)
        if not p.is_absolute() and self.source is not None:
            p = Path(self.source).parent / p
        return p

    def layer(self, name: str) -> Layer:
        for lay in self.layers:
            if lay.name == name:
                return lay
        raise KeyError(name)

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"format": FORMAT, "version": VERSION,
                             "probe": self.probe,
                             "probe_colorspace": self.probe_colorspace}
        if self.has_selection:
            d["selection"] = self.selection.to_dict()
        d["layers"] = [lay.to_dict() for lay in self.layers]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def with_source(self, source) -> Annotations:
        return replace(self, source=Path(source) if source is not None else None)


# --------------------------------------------------------------------------
# validation helpers

def _fail(where: str, message: str):
    raise AnnotationError(message, where)


def _check_keys(obj: dict, where: str, allowed: tuple[str, ...]):
    extra = [k for k in obj if k not in allowed]
    if extra:
        _fail(where, f"unknown field(s) {', '.join(repr(k) for k in extra)}; "
                     f"allowed: {', '.join(allowed)}")


def _number(value, where: str, *, positive=False, nonzero=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f"expected a number, found {value!r}")
    if not math.isfinite(value):
        _fail(where, f"expected a finite number, found {value!r}")
    if integer and (not float(value).is_integer()):
        _fail(where, f"expected a whole number, found {value!r}")
    if positive and not value > 0:
        _fail(where, f"must be greater than 0, found {value!r}")
    if nonzero and value == 0:
        _fail(where, f"must not be zero, found {value!r}")
    return int(value) if integer else value


def _parse_stroke(obj, where: str) -> Stroke:
    if not isinstance(obj, dict):
        _fail(where, f"expected an object, found {type(obj).__name__}")
    _check_keys(obj, where, ("mode", "radius_deg", "points"))
    for k in ("mode", "radius_deg", "points"):
        if k not in obj:
            _fail(f"{where}.{k}", "missing")
    mode = obj["mode"]
    if mode not in STROKE_MODES:
        _fail(f"{where}.mode", f"expected 'include' or 'exclude', found {mode!r}")
    radius = _number(obj["radius_deg"], f"{where}.radius_deg", positive=True)
    if radius > 90:
        _fail(f"{where}.radius_deg", f"brush radius must be at most 90 degrees, found {radius!r}")
    pts = obj["points"]
    if not isinstance(pts, list) or len(pts) < 1:
        _fail(f"{where}.points", f"expected a list of at least one [u, v] point, found {pts!r}")
    out = []
    for i, p in enumerate(pts):
        pw = f"{where}.points[{i}]"
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            _fail(pw, f"expected [u, v], found {p!r}")
        u = _number(p[0], f"{pw}[0]")
        v = _number(p[1], f"{pw}[1]")
        if not 0.0 <= u < 1.0:
            _fail(f"{pw}[0]", f"u must be in [0, 1), found {u!r}")
        if not 0.0 <= v <= 1.0:
            _fail(f"{pw}[1]", f"v must be in [0, 1], found {v!r}")
        out.append((u, v))
    return Stroke(mode=mode, radius_deg=radius, points=tuple(out))


def parse_primitive(obj, where: str = "primitive") -> Primitive:
    """Validate one primitive object (the ``primitive`` of a layer) by the
    document's rules; errors are :class:`AnnotationError` naming ``where``."""
    if not isinstance(obj, dict):
        _fail(where, f"expected an object with a 'type', found {obj!r}")
    if "type" not in obj:
        _fail(f"{where}.type", "missing")
    ptype = obj["type"]
    if ptype not in PRIMITIVE_TYPES:
        _fail(f"{where}.type", f"unknown primitive type {ptype!r}; "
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
            val = _number(val, w, nonzero=True)
        elif k == "distance":
            val = _number(val, w, positive=True)
        elif k == "max_distance":
            val = _number(val, w, positive=True)
        elif k == "reference":
            if not isinstance(val, str) or not val:
                _fail(w, f"expected the name of an earlier horizontal_plane layer, found {val!r}")
        params[k] = val
    return Primitive(type=ptype, params=params)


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
        _fail("format", f"expected {FORMAT!r}, found {doc.get('format')!r}; "
                        "is this an EnvyDepth annotation document?")
    if type(doc.get("version")) is not int or doc.get("version") != VERSION:
        _fail("version", f"this tool reads version {VERSION}, found {doc.get('version')!r}")
    _check_keys(doc, "(document)", ("format", "version", "probe", "probe_colorspace",
                                    "selection", "layers"))
    probe = doc.get("probe")
    if not isinstance(probe, str) or not probe:
        _fail("probe", f"expected the path of the probe image, found {probe!r}")
    cs = doc.get("probe_colorspace")
    if cs is not None and (not isinstance(cs, str) or not cs):
        _fail("probe_colorspace", f"expected an OCIO colour space name or null, found {cs!r}")

    has_sel = "selection" in doc
    sel_obj = doc.get("selection", {})
    if not isinstance(sel_obj, dict):
        _fail("selection", f"expected an object, found {sel_obj!r}")
    _check_keys(sel_obj, "selection", tuple(SELECTION_DEFAULTS))
    sel = {}
    for k in SELECTION_DEFAULTS:
        if k in sel_obj:
            sel[k] = _number(sel_obj[k], f"selection.{k}", positive=True,
                             integer=(k == "iterations"))
    if sel.get("iterations", 1) > 100000:
        _fail("selection.iterations", f"at most 100000, found {sel['iterations']!r}")

    layers_obj = doc.get("layers")
    if not isinstance(layers_obj, list):
        _fail("layers", f"expected a list of layers, found {layers_obj!r}")
    layers: list[Layer] = []
    seen: dict[str, int] = {}
    seen_prim: dict[str, str] = {}
    for i, lo in enumerate(layers_obj):
        w = f"layers[{i}]"
        if not isinstance(lo, dict):
            _fail(w, f"expected an object, found {lo!r}")
        _check_keys(lo, w, ("name", "primitive", "strokes"))
        name = lo.get("name")
        if not isinstance(name, str) or not name.strip():
            _fail(f"{w}.name", f"layer names must be non-empty strings, found {name!r}")
        if name in seen:
            _fail(f"{w}.name", f"duplicate layer name {name!r} (also layers[{seen[name]}])")
        pn = sanitize_prim_name(name)
        if pn in seen_prim:
            _fail(f"{w}.name", f"layer name {name!r} becomes USD prim name {pn!r}, "
                               f"the same as layer {seen_prim[pn]!r}; rename one")
        seen[name] = i
        seen_prim[pn] = name
        if "primitive" not in lo:
            _fail(f"{w}.primitive", "missing")
        prim = parse_primitive(lo["primitive"], f"{w}.primitive")
        if prim.type == "extrusion":
            ref = prim.params["reference"]
            rw = f"{w}.primitive.reference"
            if ref == name:
                _fail(rw, f"layer {name!r} references itself; an extrusion references "
                          "an earlier horizontal_plane layer")
            later = [j for j, o in enumerate(layers_obj) if isinstance(o, dict) and o.get("name") == ref]
            if ref not in seen:
                if later:
                    _fail(rw, f"reference {ref!r} is layers[{later[0]}], which comes later; "
                              "an extrusion must reference an earlier layer")
                _fail(rw, f"no layer named {ref!r}; an extrusion references an earlier "
                          "horizontal_plane layer")
            ref_layer = layers[seen[ref]]
            if ref_layer.primitive.type != "horizontal_plane":
                _fail(rw, f"reference {ref!r} is a {ref_layer.primitive.type}, "
                          "an extrusion must stand on a horizontal_plane")
        strokes_obj = lo.get("strokes", [])
        if not isinstance(strokes_obj, list):
            _fail(f"{w}.strokes", f"expected a list, found {strokes_obj!r}")
        strokes = tuple(_parse_stroke(s, f"{w}.strokes[{j}]") for j, s in enumerate(strokes_obj))
        layers.append(Layer(name=name, primitive=prim, strokes=strokes))

    return Annotations(probe=probe, layers=tuple(layers), probe_colorspace=cs,
                       selection=SelectionParams(**sel), has_selection=has_sel,
                       source=Path(source) if source is not None else None)


def load_annotations(path) -> Annotations:
    """Read and validate an annotation document from a JSON file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("annotation document not found", str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the annotation document ({e})", str(path)) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}",
                         str(path)) from None
    try:
        return parse_annotations(doc, source=path)
    except AnnotationError as e:
        where = e.where if e.where == str(path) else f"{path}: {e.where}"
        raise AnnotationError(e.detail, where) from None


def save_annotations(annotations: Annotations, path) -> None:
    """Write the document as JSON, atomically (temp file, then rename)."""
    from .atomic import atomic_write_text
    atomic_write_text(Path(path), annotations.to_json())
