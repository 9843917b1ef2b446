"""The annotation document's data: its constants and frozen dataclasses.

:mod:`.annotations` validates a decoded JSON document into these and saves
them (docs/formats/annotations.md); nothing here validates, reads or writes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

__all__ = ["FORMAT", "VERSION", "READ_VERSIONS", "PRIMITIVE_TYPES", "SELECTION_DEFAULTS",
           "SELECTION_VERSION_2", "STROKE_MODES", "Stroke", "Primitive", "Layer",
           "SelectionParams", "SunSource", "SunParams", "Annotations"]

FORMAT = "envydepth-annotations"
#: The version this tool writes.
VERSION = 2
#: The versions it reads: a version-1 document reads as version 2 with none of
#: version 2's fields (docs/formats/annotations.md, "Format history").
READ_VERSIONS = (1, 2)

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
#: ``guard_ratio`` (version 2) is the brightness guard's ratio
#: (selection/guard.py, its GUARD_RATIO).
SELECTION_DEFAULTS = {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200,
                      "epsilon": 1e-4, "guard_ratio": 1000.0}

#: Selection parameters new in version 2.
SELECTION_VERSION_2 = ("guard_ratio",)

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
    """One layer; ``colour`` is how the panel shows it (``"#rrggbb"`` as
    written, or None: not given, the panel picks one by position)."""

    name: str
    primitive: Primitive
    strokes: tuple[Stroke, ...] = ()
    colour: str | None = None

    def to_dict(self) -> dict:
        d = {"name": self.name, "primitive": self.primitive.to_dict(),
             "strokes": [s.to_dict() for s in self.strokes]}
        if self.colour is not None:
            d["colour"] = self.colour
        return d


@dataclass(frozen=True)
class SelectionParams:
    """Propagation parameters as written; ``None`` means "not given"."""

    sigma_r: float | None = None
    sigma_s: float | None = None
    iterations: int | None = None
    epsilon: float | None = None
    guard_ratio: float | None = None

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
class SunSource:
    """A compact distant source the document declares (version 2): by
    direction (``azimuth``, ``elevation``, ``angle`` in degrees, see
    :func:`envydepth_usd.latlong.direction_from_angles`) or by include ``strokes``."""

    azimuth: float | None = None
    elevation: float | None = None
    angle: float | None = None
    strokes: tuple[Stroke, ...] = ()

    def to_dict(self) -> dict:
        if self.strokes:
            return {"strokes": [s.to_dict() for s in self.strokes]}
        return {"azimuth": self.azimuth, "elevation": self.elevation, "angle": self.angle}


@dataclass(frozen=True)
class SunParams:
    """The document's ``sun`` object (version 2); ``None`` means "not given"
    (``detect`` then defaults to true). ``keep_local`` holds (azimuth,
    elevation) pairs in degrees."""

    detect: bool | None = None
    sources: tuple[SunSource, ...] | None = None
    keep_local: tuple[tuple[float, float], ...] | None = None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {}
        if self.detect is not None:
            d["detect"] = self.detect
        if self.sources is not None:
            d["sources"] = [s.to_dict() for s in self.sources]
        if self.keep_local is not None:
            d["keep_local"] = [{"azimuth": a, "elevation": e} for a, e in self.keep_local]
        return d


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
    #: The version the document was read with; a document saves as that version, or as the
    #: lowest later one that holds the fields it uses, so a version-1 document round-trips.
    version: int = VERSION
    #: The ``sun`` object (version 2), None when the document has none.
    sun: SunParams | None = None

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

    def required_version(self) -> int:
        """The lowest version that holds every field this document uses."""
        if self.sun is not None or any(getattr(self.selection, k) is not None
                                       for k in SELECTION_VERSION_2):
            return 2
        return 2 if any(lay.colour is not None for lay in self.layers) else 1

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"format": FORMAT,
                             "version": max(self.version, self.required_version()),
                             "probe": self.probe,
                             "probe_colorspace": self.probe_colorspace}
        if self.has_selection:
            d["selection"] = self.selection.to_dict()
        d["layers"] = [lay.to_dict() for lay in self.layers]
        if self.sun is not None:
            d["sun"] = self.sun.to_dict()
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def with_source(self, source) -> Annotations:
        return replace(self, source=Path(source) if source is not None else None)
