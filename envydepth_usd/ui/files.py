"""Opening inputs and the recovery file; no Qt.

The panel opens three kinds of file (:func:`open_input`): a probe image
(a new document with one floor layer), an annotation document, or an output
stage, which continues from the annotation document the stage embeds
(``customLayerData["envydepth:annotations"]``, through
:func:`envydepth_usd.usd.read_stage`).

Recovery: while a document has unsaved changes the panel writes it every
few seconds to a recovery file (:func:`write_recovery`), keyed on the file
it belongs to (the document, the stage or the probe). A clean save or close
removes it, and so does undoing back to the saved state; one found on the
next open of the same input is offered if it differs from what was opened
(:func:`find_recovery`). The folder is ``$ENVYDEPTH_RECOVERY_DIR``, else
``$XDG_STATE_HOME/envydepth/recovery``, else
``~/.local/state/envydepth/recovery``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..annotations import Primitive, load_annotations, parse_annotations
from ..atomic import atomic_write_text
from ..errors import EnvyDepthWarning, InputError
from ..probe import Probe, read_probe
from .model import Document, LayerState, PALETTE

__all__ = ["Opened", "open_input", "read_document_probe", "STAGE_SUFFIXES",
           "DOCUMENT_SUFFIXES", "recovery_dir", "recovery_path", "write_recovery",
           "find_recovery", "load_recovery", "discard_recovery", "RECOVERY_FORMAT"]

STAGE_SUFFIXES = (".usd", ".usda", ".usdc")
DOCUMENT_SUFFIXES = (".json",)
RECOVERY_FORMAT = "envydepth-recovery"


@dataclass
class Opened:
    """A document and its probe, ready for the panel; ``warnings`` are
    messages for the status bar (clamped pixels, unknown metadata)."""

    document: Document
    probe: Probe
    kind: str                       # "probe", "annotations" or "stage"
    warnings: list[str] = field(default_factory=list)


def read_document_probe(doc: Document) -> tuple[Probe, list[str]]:
    """Read the document's probe; warnings come back as messages."""
    if doc.probe is None:
        raise InputError("the document names no probe", "probe")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EnvyDepthWarning)
        probe = read_probe(doc.probe, doc.probe_colorspace)
    return probe, [str(w.message) for w in caught if issubclass(w.category, EnvyDepthWarning)]


def open_input(path) -> Opened:
    """Open a probe image, an annotation document (``.json``) or an output
    stage (``.usd``, ``.usda``, ``.usdc``).

    Raises
    ------
    InputError
        Naming the file (and field) at fault.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in DOCUMENT_SUFFIXES:
        ann = load_annotations(path)
        doc = Document.from_annotations(ann, path=path.resolve())
        kind = "annotations"
    elif suffix in STAGE_SUFFIXES:
        from .. import usd
        contents = usd.read_stage(path)
        doc = Document.from_annotations(contents.annotations, stage_path=contents.stage_path)
        kind = "stage"
    else:
        if not path.is_file():
            raise InputError("file not found", str(path))
        doc = Document(probe=path.resolve(), layers=(
            LayerState("floor", Primitive("horizontal_plane", {"height": -1.5}), (), PALETTE[0]),))
        kind = "probe"
    probe, msgs = read_document_probe(doc)
    return Opened(doc, probe, kind, msgs)


# ------------------------------------------------------------------ recovery

def recovery_dir() -> Path:
    env = os.environ.get("ENVYDEPTH_RECOVERY_DIR")
    if env:
        return Path(env)
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state) / "envydepth" / "recovery"


def _key(doc_or_path) -> str:
    if isinstance(doc_or_path, Document):
        d = doc_or_path
        key_path = d.path or d.stage_path or d.probe
    else:
        key_path = doc_or_path
    key = str(Path(key_path).resolve()) if key_path else "untitled"
    return hashlib.sha1(key.encode("utf-8")).hexdigest()[:16]


def recovery_path(doc_or_path) -> Path:
    """The recovery file of a document, or of the input at a path."""
    return recovery_dir() / f"{_key(doc_or_path)}.json"


def write_recovery(doc: Document) -> Path:
    """Write the document (absolute probe path, layer colours) atomically."""
    path = recovery_path(doc)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": RECOVERY_FORMAT, "written": time.time(),
               "document_path": str(doc.path) if doc.path else None,
               "stage_path": str(doc.stage_path) if doc.stage_path else None,
               "colours": [list(l.colour) for l in doc.layers],
               "annotations": doc.to_annotations().to_dict()}
    atomic_write_text(path, json.dumps(payload, indent=1) + "\n")
    return path


def find_recovery(input_path, document: Document | None = None) -> Path | None:
    """The recovery file left for this input, if newer than the input.

    With ``document`` (the input as just opened), a recovery file holding
    the same content (:meth:`~.model.Document.same_content`, e.g. changes
    the user undid before the autosave could follow) is not worth offering:
    it is removed and None returned. One that cannot be read is returned
    (opening it says why)."""
    p = recovery_path(input_path)
    if not p.is_file():
        return None
    try:
        if Path(input_path).is_file() and p.stat().st_mtime < Path(input_path).stat().st_mtime:
            return None
    except OSError:
        return None
    if document is not None:
        try:
            same = load_recovery(p).same_content(document)
        except InputError:
            return p
        if same:
            discard_recovery(input_path)
            return None
    return p


def load_recovery(path) -> Document:
    """The document a recovery file holds (marked unsaved).

    Raises
    ------
    InputError
        The recovery file is unreadable or invalid.
    """
    path = Path(path)
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read the recovery file ({e})", str(path)) from None
    if not isinstance(payload, dict) or payload.get("format") != RECOVERY_FORMAT:
        raise InputError("not an EnvyDepth recovery file", str(path))
    ann = parse_annotations(payload.get("annotations"), source=None)
    doc = Document.from_annotations(ann, path=payload.get("document_path"),
                                    stage_path=payload.get("stage_path"))
    colours = payload.get("colours") or []
    if len(colours) == len(doc.layers):
        doc.layers = tuple(replace(l, colour=tuple(int(c) for c in col))
                           for l, col in zip(doc.layers, colours))
    doc.revision = 1            # unsaved until the user saves it
    return doc


def discard_recovery(doc_or_path) -> None:
    try:
        recovery_path(doc_or_path).unlink()
    except FileNotFoundError:
        pass
