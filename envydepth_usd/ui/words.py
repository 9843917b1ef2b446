"""Messages in the panel's words; no Qt.

The annotation loader's messages name field paths
(``layers[2].primitive.reference``), which is right for a JSON file and
the CLI; the panel shows layers by name and fields by their labels, so
:func:`artist_message` rewrites the path and the layer indices in the text:
``Layer 'walls': reference 'floor' is layer 'floor', which comes later ...``.
"""

from __future__ import annotations

import re

__all__ = ["FIELD_WORDS", "artist_message", "field_words"]

#: A field (or parameter) key -> what the panel calls it.
FIELD_WORDS = {"height": "height", "distance": "distance", "reference": "reference",
               "max_distance": "max distance", "name": "name", "type": "type",
               "colour": "colour", "strokes": "strokes", "primitive": "primitive",
               "radius_deg": "brush radius", "points": "points", "mode": "mode"}

_LAYER = re.compile(r"layers\[(\d+)\]")
_STROKE = re.compile(r"strokes\[(\d+)\]")


def _layer(names, k: int, capital: bool) -> str:
    word = "Layer" if capital else "layer"
    return f"{word} {names[k]!r}" if 0 <= k < len(names) else f"{word} {k + 1}"


def field_words(path: str | None, names=()) -> str:
    """A field path as the panel says it: ``layers[2].primitive.max_distance``
    -> ``Layer 'walls': max distance``; a bare key -> its label."""
    if not path:
        return ""
    m = _LAYER.match(path)
    head, rest = "", path
    if m:
        head = _layer(names, int(m.group(1)), True)
        rest = path[m.end():].lstrip(".")
    parts = []
    for part in rest.split("."):
        if not part or part == "primitive" and rest != "primitive":
            continue
        s = _STROKE.fullmatch(part)
        parts.append(f"stroke {int(s.group(1)) + 1}" if s else FIELD_WORDS.get(part, part))
    tail = " ".join(parts)
    if head:
        return f"{head}: {tail}" if tail else head
    return tail


def artist_message(where: str | None, detail: str, names=()) -> str:
    """``where: detail`` in the panel's words; ``names`` are the layer names
    of the document the path indexes."""
    text = _LAYER.sub(lambda m: _layer(names, int(m.group(1)), False), detail)
    text = text.replace("max_distance", "max distance")
    head = field_words(where, names)
    return f"{head}: {text}" if head else text
