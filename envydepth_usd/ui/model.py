"""The panel's document model: annotations being edited, without Qt.

A :class:`Document` holds what the artist is editing (the probe path, its
colour space, the propagation parameters and an ordered tuple of
:class:`LayerState`) and tells observers when it changes. Views never
change it directly: they build an :class:`Edit` with the pure functions of
this module (:func:`add_stroke`, :func:`rename_layer`, ...), which validate
and return the new layer tuple, and the panel applies it through an undo
stack. An edit is a before/after pair of immutable snapshots, so undo is
exact and cheap (strokes are a few points each).

Validation is the annotation document's own (:func:`~envydepth_usd.annotations.parse_annotations`),
run on the would-be document, so the panel can never hold a document that
``envydepth extract`` would refuse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from collections.abc import Callable

import numpy as np

from ..annotations import (FORMAT, VERSION, PRIMITIVE_TYPES, Annotations, Layer, Primitive, SelectionParams,
                           Stroke, SunParams, parse_annotations, parse_primitive)
from ..errors import AnnotationError
from ..latlong import great_circle_distance, uv_to_direction
from ..strokes import sample_polyline

__all__ = ["LayerState", "Edit", "Document", "PALETTE", "Event",
           "add_stroke", "remove_stroke", "add_layer", "remove_layer", "rename_layer",
           "move_layer", "set_primitive", "set_colour", "parse_primitive_fields",
           "stroke_at", "exclude_strokes_of", "colour_text", "colour_value", "references_to",
           "set_source_local", "replace_layers", "UNCHANGED"]

#: Layer colours (RGB 0-255), reused in order; distinct on a grey probe.
PALETTE = ((230, 80, 60), (60, 160, 230), (90, 200, 90), (240, 200, 40),
           (190, 100, 220), (40, 210, 200), (250, 140, 30), (220, 90, 160))


class Event:
    """A list of callbacks: ``connect(cb)``, ``disconnect(cb)``, ``emit(*args)``."""

    def __init__(self):
        self._callbacks: list[Callable] = []

    def connect(self, cb: Callable) -> None:
        self._callbacks.append(cb)

    def disconnect(self, cb: Callable) -> None:
        self._callbacks.remove(cb)

    def emit(self, *args) -> None:
        for cb in list(self._callbacks):
            cb(*args)


@dataclass(frozen=True)
class LayerState:
    """One layer as the panel holds it: an annotation layer plus its colour."""

    name: str
    primitive: Primitive
    strokes: tuple[Stroke, ...] = ()
    colour: tuple[int, int, int] = PALETTE[0]

    def to_layer(self) -> Layer:
        return Layer(name=self.name, primitive=self.primitive, strokes=self.strokes,
                     colour=colour_text(self.colour))


def colour_text(colour) -> str:
    """``(r, g, b)`` 0-255 as the document writes it, ``"#rrggbb"``."""
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in colour))


def colour_value(text: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` as ``(r, g, b)`` 0-255."""
    return tuple(int(text[i:i + 2], 16) for i in (1, 3, 5))


#: An :class:`Edit`'s ``sun_before`` / ``sun_after`` when it leaves the
#: document's ``sun`` object as it is (every layer edit).
UNCHANGED = "unchanged"


@dataclass(frozen=True)
class Edit:
    """An undoable change: the layers before and after, and its label; an
    edit of the document's ``sun`` object (:func:`set_source_local`) also
    holds that object before and after."""

    label: str
    before: tuple[LayerState, ...]
    after: tuple[LayerState, ...]
    sun_before: SunParams | None | str = UNCHANGED
    sun_after: SunParams | None | str = UNCHANGED


def _validate(layers: tuple[LayerState, ...], sun: SunParams | None = None) -> None:
    """Raise :class:`AnnotationError` (``where`` = field path) if the layers
    (and the ``sun`` object) do not make a valid document."""
    doc = {"format": FORMAT, "version": VERSION, "probe": "probe",
           "layers": [lay.to_layer().to_dict() for lay in layers]}
    if sun is not None:
        doc["sun"] = sun.to_dict()
    parse_annotations(doc)


def _named(layers, err: AnnotationError) -> AnnotationError:
    err.layer_names = [lay.name for lay in layers]
    return err


def _edit(label, before, after) -> Edit:
    try:
        _validate(after)
    except AnnotationError as e:
        e.layer_names = [lay.name for lay in after]     # what the field path indexes
        raise
    return Edit(label, before, tuple(after))


# ------------------------------------------------------------------- edits
# Each takes the current layer tuple and returns an Edit, or raises
# AnnotationError naming the field and value.

def add_stroke(layers, k: int, stroke: Stroke) -> Edit:
    """Append ``stroke`` to layer ``k``."""
    new = list(layers)
    new[k] = replace(new[k], strokes=new[k].strokes + (stroke,))
    return _edit(f"{stroke.mode.capitalize()} stroke on {new[k].name}", layers, new)


def exclude_strokes_of(layers, k: int, source: int) -> Edit:
    """Give layer ``k`` an exclude stroke over each include stroke of layer
    ``source``: where an earlier layer ``k`` (selecting nearly everything)
    takes what ``source`` is painted on, this stops ``k`` there."""
    extra = tuple(replace(s, mode="exclude") for s in layers[source].strokes
                  if s.mode == "include" and replace(s, mode="exclude") not in layers[k].strokes)
    if not extra:
        raise _named(layers, AnnotationError(
            f"{layers[source].name!r} has no include strokes {layers[k].name!r} does not "
            "already exclude", f"layers[{k}].strokes"))
    new = list(layers)
    new[k] = replace(new[k], strokes=new[k].strokes + extra)
    return _edit(f"Exclude {layers[source].name}'s strokes from {layers[k].name}", layers, new)


def remove_stroke(layers, k: int, i: int) -> Edit:
    """Erase stroke ``i`` of layer ``k``."""
    new = list(layers)
    s = new[k].strokes
    new[k] = replace(new[k], strokes=s[:i] + s[i + 1:])
    return _edit(f"Erase stroke on {new[k].name}", layers, new)


def _unique_name(layers, base: str) -> str:
    names = {lay.name for lay in layers}
    if base not in names:
        return base
    i = 2
    while f"{base}_{i}" in names:
        i += 1
    return f"{base}_{i}"


def add_layer(layers, name: str = "layer", primitive: Primitive | None = None,
              index: int | None = None) -> Edit:
    """Insert a new empty layer (default: a floor 1.5 m below the probe)."""
    primitive = primitive or Primitive("horizontal_plane", {"height": -1.5})
    used = {lay.colour for lay in layers}
    colour = next((c for c in PALETTE if c not in used), PALETTE[len(layers) % len(PALETTE)])
    lay = LayerState(_unique_name(layers, name), primitive, (), colour)
    new = list(layers)
    new.insert(len(new) if index is None else index, lay)
    return _edit(f"Add layer {lay.name}", layers, new)


def references_to(layers, k: int) -> list[str]:
    """Names of the extrusion layers that stand on layer ``k``."""
    name = layers[k].name
    return [lay.name for lay in layers if lay.primitive.type == "extrusion"
            and lay.primitive.params.get("reference") == name]


def remove_layer(layers, k: int) -> Edit:
    """Remove layer ``k`` (refused while an extrusion stands on it, naming it)."""
    users = references_to(layers, k)
    if users:
        raise _named(layers, AnnotationError(
            f"used by {', '.join(repr(n) for n in users)} (the extrusion's reference): "
            f"choose another reference for {users[0]!r}, or remove it first", f"layers[{k}]"))
    new = list(layers)
    gone = new.pop(k)
    return _edit(f"Remove layer {gone.name}", layers, new)


def rename_layer(layers, k: int, name: str) -> Edit:
    """Rename layer ``k``; extrusions that reference it follow the new name."""
    old = layers[k].name
    new = []
    for i, lay in enumerate(layers):
        if i == k:
            lay = replace(lay, name=name)
        elif lay.primitive.type == "extrusion" and lay.primitive.params.get("reference") == old:
            lay = replace(lay, primitive=Primitive("extrusion", {**lay.primitive.params,
                                                                 "reference": name}))
        new.append(lay)
    return _edit(f"Rename {old} to {name}", layers, new)


def move_layer(layers, k: int, delta: int) -> Edit:
    """Move layer ``k`` by ``delta`` places (earlier layers win pixels)."""
    j = k + delta
    if not 0 <= j < len(layers):
        raise _named(layers, AnnotationError("cannot move it past the end of the list",
                                             f"layers[{k}]"))
    new = list(layers)
    new.insert(j, new.pop(k))
    return _edit(f"Move layer {layers[k].name}", layers, new)


def set_primitive(layers, k: int, primitive: Primitive) -> Edit:
    new = list(layers)
    new[k] = replace(new[k], primitive=primitive)
    return _edit(f"Set primitive of {new[k].name}", layers, new)


def replace_layers(layers, new_layers, label: str = "Propose layout") -> Edit:
    """All layers at once (annotation :class:`Layer` objects, e.g. a
    proposal's), coloured by position: one undoable edit."""
    new = [LayerState(lay.name, lay.primitive, lay.strokes,
                      colour_value(lay.colour) if lay.colour else PALETTE[i % len(PALETTE)])
           for i, lay in enumerate(new_layers)]
    return _edit(label, layers, new)


def set_colour(layers, k: int, colour) -> Edit:
    new = list(layers)
    new[k] = replace(new[k], colour=tuple(int(c) for c in colour))
    return Edit(f"Colour of {new[k].name}", tuple(layers), tuple(new))


def parse_primitive_fields(ptype: str, fields: dict[str, str]) -> Primitive:
    """A :class:`Primitive` from the text of the editor's fields.

    Parameters
    ----------
    ptype : str
        One of :data:`~envydepth_usd.annotations.PRIMITIVE_TYPES`.
    fields : dict of str to str
        Parameter name -> text typed; empty text leaves an optional
        parameter out.

    Raises
    ------
    AnnotationError
        ``where`` is the parameter name; the message names the text typed.
    """
    if ptype not in PRIMITIVE_TYPES:
        raise AnnotationError(f"unknown primitive type {ptype!r}", "type")
    required, optional = PRIMITIVE_TYPES[ptype]
    obj: dict = {"type": ptype}
    for key in required + optional:
        text = (fields.get(key) or "").strip()
        if not text:
            if key == "reference":
                raise AnnotationError(f"required by {ptype}: choose the horizontal plane it "
                                      "stands on (an earlier layer; add one first if there "
                                      "is none)", key)
            if key in required:
                raise AnnotationError(f"required by {ptype}; type a value", key)
            continue
        if key == "reference":
            obj[key] = text
            continue
        try:
            value = float(text)
        except ValueError:
            raise AnnotationError(f"expected a number in metres, found {text!r}", key) from None
        if not math.isfinite(value):
            raise AnnotationError(f"expected a finite number, found {text!r}", key)
        obj[key] = value
    try:
        return parse_primitive(obj, "primitive")   # the document's own rules
    except AnnotationError as e:
        raise AnnotationError(e.detail, (e.where or "").rsplit(".", 1)[-1]) from None


def set_source_local(layers, sun: SunParams | None, direction, local: bool) -> Edit:
    """Keep the detected distant source at ``direction`` local, or make it a
    distant light again: the document's ``sun.keep_local`` gains its
    (azimuth, elevation), or loses every entry that names it (within
    :data:`~envydepth_usd.sun.KEEP_LOCAL_DEG`). A ``sun`` object left empty
    is dropped, so the document saves as it was read."""
    from ..sun import KEEP_LOCAL_DEG, angles_of_direction, direction_from_angles
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(d))
    if not (math.isfinite(n) and n > 0):
        raise ValueError(f"a source's direction is a non-zero vector, found {d.tolist()}")
    d = d / n
    az, el = angles_of_direction(d)
    old = sun or SunParams()
    keep = tuple(old.keep_local or ())
    if local:
        keep += ((round(az, 2), round(el, 2)),)
        label = f"Keep the source at azimuth {az:.1f}, elevation {el:.1f} local"
    else:
        keep = tuple(k for k in keep if np.degrees(great_circle_distance(
            direction_from_angles(*k), d)) > KEEP_LOCAL_DEG)
        label = f"Make the source at azimuth {az:.1f}, elevation {el:.1f} a distant light"
    new = replace(old, keep_local=keep or None)
    if new == SunParams():
        new = None
    _validate(layers, new)
    return Edit(label, tuple(layers), tuple(layers), sun, new)


def stroke_at(strokes, u: float, v: float, tolerance_deg: float) -> int | None:
    """Index of the stroke whose polyline passes nearest (u, v), if within
    its brush radius plus ``tolerance_deg`` (great-circle angle); else None."""
    p = uv_to_direction(np.asarray([u]), np.asarray([v]))[0]
    best, best_d = None, np.inf
    for i, s in enumerate(strokes):
        samples = sample_polyline(s.points, np.deg2rad(max(s.radius_deg, 0.5)))
        d = great_circle_distance(uv_to_direction(samples[:, 0], samples[:, 1]), p).min()
        d = np.rad2deg(d) - s.radius_deg
        if d <= tolerance_deg and d < best_d:
            best, best_d = i, d
    return best


# ---------------------------------------------------------------- document

@dataclass
class Document:
    """The annotation document being edited.

    Attributes
    ----------
    probe : Path or None
        Absolute path of the probe (None before one is opened).
    layers : tuple of LayerState
    probe_colorspace : str or None
    selection : SelectionParams
    path : Path or None
        Where the annotation document was opened from / last saved.
    stage_path : Path or None
        The output stage it came from or was last exported to.
    revision : int
        Names the content of :attr:`layers`: every change gets a revision
        never used before, and undo (:meth:`set_layers` with ``revision``)
        gives the earlier content its revision back, so
        ``revision == saved_revision`` exactly when the layers are the saved
        ones, however the user got back to them.
    sun : SunParams or None
        The document's ``sun`` object (version 2), None when it has none.
    changed : Event
        ``changed(label)`` after every change of :attr:`layers` (or of
        :attr:`sun`).
    """

    probe: Path | None = None
    layers: tuple[LayerState, ...] = ()
    probe_colorspace: str | None = None
    selection: SelectionParams = SelectionParams()
    has_selection: bool = True
    #: The document's ``sun`` object (version 2), kept as read (None: none).
    sun: SunParams | None = None
    path: Path | None = None
    stage_path: Path | None = None
    revision: int = 0
    saved_revision: int = 0
    sun: SunParams | None = None
    changed: Event = field(default_factory=Event, repr=False, compare=False)
    _last_revision: int = field(default=0, repr=False, compare=False)

    @classmethod
    def from_annotations(cls, ann: Annotations, *, path=None, stage_path=None) -> Document:
        """A document holding ``ann`` (its probe path made absolute)."""
        layers = tuple(LayerState(l.name, l.primitive, l.strokes,
                                  colour_value(l.colour) if l.colour else PALETTE[i % len(PALETTE)])
                       for i, l in enumerate(ann.layers))
        return cls(probe=ann.probe_path().resolve(), layers=layers,
                   probe_colorspace=ann.probe_colorspace, selection=ann.selection,
                   has_selection=ann.has_selection, sun=ann.sun,
                   path=Path(path) if path else None,
                   stage_path=Path(stage_path) if stage_path else None)

    @property
    def dirty(self) -> bool:
        """Whether there are changes since the last save (or open)."""
        return self.revision != self.saved_revision

    def mark_saved(self) -> None:
        self.saved_revision = self.revision

    def new_revision(self) -> int:
        """A revision number no content of this document had before."""
        self._last_revision = max(self._last_revision, self.revision, self.saved_revision) + 1
        return self._last_revision

    def set_layers(self, layers, label: str = "", revision: int | None = None,
                   sun: SunParams | None | str = UNCHANGED) -> None:
        """Replace the layers (what undo commands call) and notify.

        ``revision`` is the revision these layers had (undo, redo); None
        for new content (a new revision). ``sun`` replaces the ``sun``
        object too, unless :data:`UNCHANGED`."""
        self.layers = tuple(layers)
        if sun is not UNCHANGED:
            self.sun = sun
        self.revision = self.new_revision() if revision is None else revision
        self.changed.emit(label)

    def same_content(self, other: Document) -> bool:
        """Whether ``other`` holds what this document holds: probe, colour
        space, selection parameters and layers (strokes and colours)."""
        return (self.probe, self.probe_colorspace, self.selection, self.has_selection,
                self.sun, self.layers) == (other.probe, other.probe_colorspace, other.selection,
                                           other.has_selection, other.sun, other.layers)

    def apply(self, edit: Edit) -> None:
        self.set_layers(edit.after, edit.label, sun=edit.sun_after)

    def to_annotations(self, source=None) -> Annotations:
        """The document as validated :class:`Annotations`.

        The probe path is written relative to ``source``'s folder when
        ``source`` (the file it will be saved as) is given and a relative
        path exists, else absolute.
        """
        probe = str(self.probe) if self.probe else ""
        if source is not None and self.probe is not None:
            import os
            try:
                probe = os.path.relpath(self.probe, Path(source).resolve().parent)
            except ValueError:       # another drive
                probe = str(self.probe)
        doc = {"format": FORMAT, "version": VERSION, "probe": probe,
               "probe_colorspace": self.probe_colorspace,
               "layers": [lay.to_layer().to_dict() for lay in self.layers]}
        if self.has_selection:
            doc["selection"] = self.selection.to_dict()
        if self.sun is not None:
            doc["sun"] = self.sun.to_dict()
        return parse_annotations(doc, source=source)
