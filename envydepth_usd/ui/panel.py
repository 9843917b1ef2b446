"""``EnvyDepthPanel``: the probe view, layers, 3D preview, files and undo.

One ``QWidget`` that works as the central widget of ``envydepth gui`` and as
a dock inside usdview. It owns the :class:`~.model.Document`, a
``QUndoStack`` (every edit of the layers is one command holding the
before/after snapshots), the propagation worker and the autosave timer. Its
parts: the :class:`~.toolbar.ToolBar`, the :class:`~.probe_view.ProbeView`,
the :class:`~.layers_panel.LayersPanel` and the :class:`~.preview3d.Preview3D`.

Questions (save changes? recover?) go through :meth:`EnvyDepthPanel.ask`
and errors through :meth:`EnvyDepthPanel.show_error` (:mod:`.dialogs`);
both are methods so a host (or a test) can answer them, and an error never
ends the work: the document in the panel is left as it was.
"""

from __future__ import annotations

from pathlib import Path

from .. import annotations as _ann
from ..errors import AnnotationError, InputError
from . import dialogs, files
from . import model as m
from .keys import panel_shortcuts
from .display import display_image
from .layers_panel import LayersPanel
from .preview3d import Preview3D
from .probe_view import ProbeView, overlay_image
from .qt import QtCore, QtWidgets, QUndoCommand, QUndoStack, Qt, Signal
from .ownership import hover_text
from .toolbar import ToolBar
from .widgets import ElidedLabel, wrap_tooltips
from .words import artist_message
from .worker import ExportWorker, LatestJobThread, LatestWins, PreviewRequest, PropagationWorker

__all__ = ["EnvyDepthPanel", "LayersCommand", "AUTOSAVE_MS"]

#: How often unsaved changes go to the recovery file.
AUTOSAVE_MS = 5000


class LayersCommand(QUndoCommand):
    """One undoable edit of the document's layers (a :class:`~.model.Edit`);
    undo and redo give each content its own revision back."""

    def __init__(self, doc: m.Document, edit: m.Edit):
        super().__init__(edit.label)
        self.doc, self.edit = doc, edit
        self.before_revision = doc.revision
        self.after_revision = None

    def redo(self):
        if self.after_revision is None:
            self.after_revision = self.doc.new_revision()
        self.doc.set_layers(self.edit.after, self.edit.label, self.after_revision,
                            sun=self.edit.sun_after)

    def undo(self):
        self.doc.set_layers(self.edit.before, f"Undo {self.edit.label}", self.before_revision,
                            sun=self.edit.sun_before)


class EnvyDepthPanel(QtWidgets.QWidget):
    """The annotation panel (see the module docstring).

    Signals
    -------
    previewApplied(int)
        The partition of this generation is on screen.
    preview3dApplied(int)
        Its 3D preview too.
    exported(str)
        A stage was written (its path).
    documentReplaced()
        Another document was opened.
    """

    previewApplied = Signal(int)
    preview3dApplied = Signal(int)
    exported = Signal(str)
    exportFailed = Signal(str)
    documentReplaced = Signal()

    def __init__(self, parent=None, preview_width: int = 800, autosave_ms: int = AUTOSAVE_MS):
        super().__init__(parent)
        # pxr is imported now, before any of the panel's threads runs:
        # imported by the export thread (or on the UI thread) while the
        # propagation thread ran the 3D preview, the import of pxr.Tf hung
        # both threads (1 run in 4 of tests/test_ui.py alone). The writer
        # and the reader too: the package imports them on first use.
        # The export reports a failed import.
        try:
            from ..usd import author, read  # noqa: F401
        except ImportError:
            pass
        self.doc: m.Document | None = None
        self.probe = None
        self.current_layer = 0
        self.last_error = ""
        self.last_result = None
        self.hidden: set[str] = set()       # layers not shown over the probe (view state)
        self._applied_gen = 0
        self.preview3d_gen = 0
        self._expects_preview3d = False
        self.undo = QUndoStack(self)
        self.generations = LatestWins()
        self.worker = PropagationWorker(self, preview_width=preview_width)
        self.worker.resultReady.connect(self._on_result)
        self.worker.preview3dReady.connect(self._on_preview3d)
        self.worker.failed.connect(self._on_worker_failed)
        self.worker.progress.connect(self._on_progress)
        self._export: ExportWorker | None = None
        self.display_worker = LatestJobThread(self)
        self.image_generations = LatestWins()
        self.display_worker.done.connect(self._on_image)
        self.display_worker.failed.connect(self._on_image_failed)
        self._recovered = False
        self._autosaved_revision = -1
        self._errors = dialogs.ErrorDialogs(self)
        self._build()
        self._shortcuts()
        self._connect_sources()
        self.autosave_timer = QtCore.QTimer(self)
        self.autosave_timer.setInterval(autosave_ms)
        self.autosave_timer.timeout.connect(self.autosave)
        self.autosave_timer.start()
        self.undo.cleanChanged.connect(self._on_clean_changed)

    # ------------------------------------------------------------------ UI
    def _build(self):
        outer = QtWidgets.QVBoxLayout(self)
        outer.setContentsMargins(4, 4, 4, 4)
        self.toolbar = ToolBar()
        self.toolbar.toolChosen.connect(self.set_tool)
        self.toolbar.brushChanged.connect(self._brush_changed)
        self.toolbar.displayChanged.connect(self._refresh_image)
        self.toolbar.overlayToggled.connect(self._overlay_toggled)
        self.toolbar.opacityChanged.connect(lambda o: self.view.set_overlay_opacity(o))
        self.toolbar.notice.connect(lambda text: self.status.setText(text))
        self.brush, self.progress = self.toolbar.brush, self.toolbar.progress
        outer.addWidget(self.toolbar)

        split = QtWidgets.QSplitter(Qt.Horizontal)
        left = QtWidgets.QWidget()
        left_lay = QtWidgets.QVBoxLayout(left)
        left_lay.setContentsMargins(0, 0, 0, 0)
        self.view = ProbeView()
        self.view.strokePainted.connect(self._on_stroke)
        self.view.eraseRequested.connect(self._on_erase)
        self.view.hovered.connect(self._on_hover)
        left_lay.addWidget(self.view, 1)
        self.hover = ElidedLabel("")
        self.hover.setObjectName("hoverInfo")
        left_lay.addWidget(self.hover)
        # left: the probe over its 3D preview; right: the layers (a dock is
        # short as well as narrow: the 2:1 probe leaves height to the preview)
        views = QtWidgets.QSplitter(Qt.Vertical)
        views.addWidget(left)
        self.preview3d = Preview3D()
        views.addWidget(self.preview3d)
        views.setSizes([300, 200])
        split.addWidget(views)
        self.layers_panel = LayersPanel()
        self.layers_panel.currentChanged.connect(self._on_current_changed)
        self.layers_panel.addRequested.connect(lambda: self.edit(m.add_layer, select="new"))
        self.layers_panel.removeRequested.connect(lambda k: self.edit(m.remove_layer, k))
        self.layers_panel.moveRequested.connect(
            lambda k, d: self.edit(m.move_layer, k, d, select=k + d))
        self.layers_panel.renameRequested.connect(lambda k, n: self.edit(m.rename_layer, k, n))
        self.layers_panel.colourRequested.connect(lambda k, c: self.edit(m.set_colour, k, c))
        self.layers_panel.primitiveEdited.connect(self._on_primitive)
        self.layers_panel.visibilityChanged.connect(self._set_visible)
        self.layers_panel.excludeRequested.connect(
            lambda k, j: self.edit(m.exclude_strokes_of, k, j))
        split.addWidget(self.layers_panel)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        split.setCollapsible(0, False)
        split.setCollapsible(1, False)
        outer.addWidget(split, 1)
        self.status = ElidedLabel("Open a probe, an annotation document or a stage")
        self.status.setObjectName("status")
        outer.addWidget(self.status)
        wrap_tooltips(self)

    def _shortcuts(self):
        self.shortcuts = panel_shortcuts(self)

    def set_shortcut_context(self, context) -> None:
        """Where the panel's keys work: ``Qt.WidgetWithChildrenShortcut``
        (focus in the panel, the default) or ``Qt.WindowShortcut``."""
        for s in self.shortcuts.values():
            for one in s if isinstance(s, list) else [s]:
                one.setContext(context)

    # ----------------------------------------------------------- questions
    def ask(self, kind: str, text: str) -> str:
        """Ask the user (:func:`.dialogs.ask`); a host or a test may replace it."""
        return dialogs.ask(self, kind, text)

    def ask_path(self, kind: str) -> str | None:
        """A file name from a dialog (:func:`.dialogs.ask_path`)."""
        return dialogs.ask_path(self, kind)

    def ask_number(self, title: str, text: str, value: float, lo: float, hi: float):
        """A number from a dialog (:func:`.dialogs.ask_number`), None when cancelled."""
        return dialogs.ask_number(self, title, text, value, lo, hi)

    def propose_layout(self, camera_height=None) -> bool:
        """*Propose layout...*: every layer proposed from the probe, one undoable edit."""
        from .proposing import propose_layout
        return propose_layout(self, camera_height)

    def show_error(self, message: str) -> None:
        """A non-blocking warning dialog; the work goes on."""
        self.last_error = message
        self.status.setText(f"error: {message}")
        self._errors.show(message)

    def open_dialogs(self) -> list:
        """The error dialogs still open (oldest first)."""
        return self._errors.open()

    # ---------------------------------------------------------------- files
    def is_dirty(self) -> bool:
        return self.doc is not None and (not self.undo.isClean() or self._recovered)

    def maybe_save(self) -> bool:
        """Before the document goes away: True when it may (saved, discarded
        or unchanged), False when the user cancelled or saving failed."""
        if not self.is_dirty():
            return True
        answer = self.ask("save", "The annotations have unsaved changes. Save them?")
        if answer == "save":
            return self.save()
        if answer == "discard":
            files.discard_recovery(self.doc)
            return True
        return False

    def open_path(self, path=None, offer_recovery: bool = True) -> bool:
        """Open a probe, an annotation document or a stage; False (and a
        dialog) if it cannot be, leaving the current document as it was."""
        path = path or self.ask_path("open")
        if not path:
            return False
        if not self.maybe_save():
            return False
        try:
            opened = files.open_input(path)
        except InputError as e:
            self.show_error(str(e))
            return False
        doc, probe = opened.document, opened.probe
        recovered = False
        rec = files.find_recovery(path, doc) if offer_recovery else None
        if rec is not None:
            if self.ask("recover", f"Unsaved changes to {path} were kept in {rec}. "
                        "Recover them?") == "yes":
                try:
                    doc = files.load_recovery(rec)
                    probe, more = files.read_document_probe(doc)
                    opened.warnings += more
                    recovered = True
                except InputError as e:
                    self.show_error(f"the recovery file cannot be used: {e}")
                    doc, probe = opened.document, opened.probe
            else:
                files.discard_recovery(path)
        self.set_document(doc, probe, recovered=recovered)
        msg = f"opened {path}"
        if opened.warnings:
            msg += " — " + "; ".join(opened.warnings)
        self.status.setText(msg)
        return True

    def set_document(self, doc: m.Document, probe, recovered: bool = False) -> None:
        if self.doc is not None:
            self.doc.changed.disconnect(self._on_doc_changed)
        self.doc, self.probe = doc, probe
        self.undo.clear()
        self._recovered = recovered
        self._autosaved_revision = -1
        self.current_layer = 0
        doc.changed.connect(self._on_doc_changed)
        self._refresh_image()
        self.view.reset_view()
        self.view.set_overlay(None)
        self._refresh_layers()
        self._request_preview()
        self._update_title()
        self.documentReplaced.emit()

    def save(self, path=None) -> bool:
        """Save the annotation document (to ``path``, its own path, or one
        asked for); the probe path is written relative to it."""
        if self.doc is None:
            return False
        path = path or self.doc.path or self.ask_path("save")
        if not path:
            return False
        path = Path(path)
        if path.suffix.lower() != ".json":
            self.show_error(f"{path}: annotation documents are saved as .json")
            return False
        try:
            ann = self.doc.to_annotations(source=path)
            _ann.save_annotations(ann, path)
        except (InputError, OSError) as e:
            self.show_error(f"cannot save the annotations: {e}")
            return False
        old_key = files.recovery_path(self.doc)
        self.doc.path = path.resolve()
        self.doc.mark_saved()
        self._recovered = False
        self.undo.setClean()
        old_key.unlink(missing_ok=True)
        files.discard_recovery(self.doc)
        self.status.setText(f"saved {path}")
        self._update_title()
        return True

    def export_stage(self, path=None):
        """Extract and write the stage in a worker thread (the writer of
        ``envydepth extract``); returns the :class:`~.worker.ExportWorker`,
        or None when nothing was started."""
        if self.doc is None or self.probe is None:
            self.show_error("open a probe first")
            return None
        if self._export is not None and self._export.isRunning():
            self.show_error("an export is already running")
            return None
        path = path or self.ask_path("export")
        if not path:
            return None
        try:
            ann = self.doc.to_annotations()
        except InputError as e:
            self.show_error(str(e))
            return None
        self._export = ExportWorker(ann, self.probe, Path(path), self,
                                    engine=self.toolbar.export_engine.currentText())
        self._export.progress.connect(lambda s, f: self._on_progress(-1, f"export {s}", f))
        self._export.done.connect(self._on_exported)
        self._export.failed.connect(self._on_export_failed)
        self.status.setText(f"exporting {path} …")
        self._export.start()
        return self._export

    def _on_exported(self, path, summary):
        self.doc.stage_path = Path(path)
        extra = ("; " + "; ".join(self._export.warnings)) if self._export.warnings else ""
        self.status.setText(f"wrote {path}: {summary}{extra}")
        self.progress.setValue(100)
        self.exported.emit(path)

    def _on_export_failed(self, message):
        self.progress.setValue(0)
        names = [lay.name for lay in self.doc.layers] if self.doc else []
        self.show_error(f"export failed: {artist_message(None, message, names)}")
        self.exportFailed.emit(message)

    def autosave(self) -> Path | None:
        """Write the recovery file if there are changes since the last one;
        remove it once the document is back at its saved state (undo)."""
        if self.doc is None:
            return None
        if not self.is_dirty():
            if self._autosaved_revision != -1:
                files.discard_recovery(self.doc)
                self._autosaved_revision = -1
            return None
        if self.doc.revision == self._autosaved_revision:
            return None
        try:
            p = files.write_recovery(self.doc)
        except (OSError, InputError) as e:
            self.status.setText(f"autosave failed: {e}")
            return None
        self._autosaved_revision = self.doc.revision
        return p

    def shutdown(self) -> None:
        """Stop the threads (call before the panel goes away)."""
        self.autosave_timer.stop()
        self.worker.stop()
        self.display_worker.stop()
        if self._export is not None:
            self._export.wait()

    # ---------------------------------------------------------------- edits
    def edit(self, fn, *args, select=None, refresh_on_error=True) -> bool:
        """Apply ``fn(layers, *args)`` (a function of :mod:`.model`) as one
        undoable command; an invalid edit is refused with its message."""
        if self.doc is None:
            return False
        try:
            e = fn(self.doc.layers, *args)
        except AnnotationError as err:
            names = getattr(err, "layer_names", [lay.name for lay in self.doc.layers])
            message = artist_message(err.where, err.detail, names)
            self.layers_panel.show_error(message)
            self.show_error(message)
            if refresh_on_error:         # e.g. put a refused name back in the list
                self._refresh_layers()
            return False
        if select == "new":
            names = {l.name for l in e.before}
            select = next(i for i, l in enumerate(e.after) if l.name not in names)
        if select is not None:
            self.current_layer = select
        self.undo.push(LayersCommand(self.doc, e))
        return True

    def set_tool(self, tool: str) -> None:
        self.view.set_tool(tool)
        self.toolbar.set_tool(tool)

    def select_layer(self, k: int) -> None:
        if self.doc and 0 <= k < len(self.doc.layers):
            self.current_layer = k
            self._refresh_layers()

    def _on_stroke(self, mode, radius, points):
        if self.doc is None:
            return
        if not self.doc.layers:
            self.edit(m.add_layer, select="new")
        stroke = _ann.Stroke(mode=mode, radius_deg=round(float(radius), 4), points=tuple(points))
        self.edit(m.add_stroke, min(self.current_layer, len(self.doc.layers) - 1), stroke)

    def _on_erase(self, u, v):
        if not self.doc or not self.doc.layers:
            return
        k = self.current_layer
        i = m.stroke_at(self.doc.layers[k].strokes, u, v, tolerance_deg=self.brush.value())
        if i is None:
            self.status.setText("no stroke of this layer under the eraser")
            return
        self.edit(m.remove_stroke, k, i)

    def _on_primitive(self, k, prim):
        # a refused primitive keeps the typed fields, so they can be fixed
        self.edit(m.set_primitive, k, prim, refresh_on_error=False)

    def _on_current_changed(self, k):
        if k >= 0:
            self.current_layer = k
            self.view.set_layers(self.doc.layers if self.doc else (), k)

    def _on_hover(self, u, v):
        r = self.last_result
        if r is None or self.doc is None or len(r.ownership) != len(self.doc.layers):
            return
        h, w = r.owner.shape
        row, col = min(int(v * h), h - 1), min(int(u * w), w - 1)
        self.hover.setText(hover_text(r.owner, r.selections, r.values, r.seeds,
                                      [lay.name for lay in self.doc.layers], row, col))

    def _set_visible(self, k, visible):
        name = self.doc.layers[k].name
        (self.hidden.discard if visible else self.hidden.add)(name)
        self.view.set_hidden(self.hidden)
        self._show_overlay()

    def _show_overlay(self, ready=None):
        """The partition over the probe, without the hidden layers (drawn
        here when any is hidden; else the worker's)."""
        r = self.last_result
        if r is None or self.doc is None:
            return
        colours = [lay.colour for lay in self.doc.layers]
        hidden = {k for k, lay in enumerate(self.doc.layers) if lay.name in self.hidden}
        if ready is not None and not hidden:
            self.view.set_overlay(ready)
        elif len(colours) >= int(r.owner.max()) + 1:
            self.view.set_overlay(overlay_image(r.owner, colours, hidden=hidden))

    def _brush_changed(self, value):
        self.view.radius_deg = float(value)
        self.view.update()

    def _overlay_toggled(self, on):
        self.view.show_overlay = on
        self.view.update()

    # -------------------------------------------------------------- refresh
    def _on_doc_changed(self, label):
        self.current_layer = min(self.current_layer, max(len(self.doc.layers) - 1, 0))
        self._request_preview()          # first: the worker starts while the lists refresh
        self._refresh_layers()
        self._update_title()

    def _refresh_layers(self):
        layers = self.doc.layers if self.doc else ()
        self.hidden &= {lay.name for lay in layers}
        self.view.set_hidden(self.hidden)
        self.layers_panel.set_layers(layers, self.current_layer, self.hidden)
        self.view.set_layers(layers, self.current_layer)

    def _refresh_image(self):
        """Tone map the probe for the screen, in a thread (latest settings win)."""
        if self.probe is None:
            self.view.set_image(None)
            return
        args = (self.probe.radiance, *self.toolbar.display_settings())
        self.display_worker.submit(self.image_generations.next(), lambda: display_image(*args))

    def _on_image(self, gen, rgb):
        if self.image_generations.accept(gen):
            self.view.set_image(rgb)
            self._image_applied = gen

    def _on_image_failed(self, gen, message):
        # an OCIO view that cannot be built: say so, keep the old image
        if gen == self.image_generations.latest:
            self.show_error(f"cannot show the probe with this display/view: {message}")

    def image_ready(self) -> bool:
        """Whether the probe on screen reflects the latest display settings."""
        return self.probe is not None and \
            getattr(self, "_image_applied", 0) == self.image_generations.latest

    def shows_latest(self) -> bool:
        """Whether the window shows the document as it is now: the probe, the
        latest propagation and, when the layers make a valid document, its 3D
        preview (False while one is on its way; True with no document)."""
        if self.doc is None:
            return True
        gen = self.generations.latest
        return (self.image_ready() and self._applied_gen == gen
                and (self.preview3d_gen == gen or not self._expects_preview3d))

    def applied_generation(self) -> int:
        """Generation of the result on screen (0 before the first)."""
        return self._applied_gen

    def _on_clean_changed(self, clean):
        self._update_title()
        if clean:        # undone back to the saved state: no recovery to offer
            self.autosave()

    def _update_title(self):
        if self.doc is None:
            title = "EnvyDepth"
        else:
            name = (self.doc.path or self.doc.stage_path or self.doc.probe or Path("untitled")).name
            title = f"EnvyDepth — {name}{' *' if self.is_dirty() else ''}"
        self.setWindowTitle(title)
        w = self.window()
        if w is not self and isinstance(w, QtWidgets.QMainWindow):
            w.setWindowTitle(title)

    def _request_preview(self):
        if self.doc is None or self.probe is None:
            return
        try:
            ann = self.doc.to_annotations() if self.doc.layers else None
        except InputError:
            ann = None
        params = tuple(sorted(self.doc.selection.resolved().items()))
        req = PreviewRequest(self.probe.radiance, params,
                             tuple(l.strokes for l in self.doc.layers), ann,
                             tuple(l.colour for l in self.doc.layers),
                             tuple(l.name for l in self.doc.layers))
        gen = self.generations.next()
        self._expects_preview3d = ann is not None      # the worker skips it without
        self.worker.submit(gen, req)
        # after the submit: setValue repaints the window synchronously (the
        # probe view's strokes included), 15-20 ms the worker need not wait
        self.progress.setValue(5)

    def _on_progress(self, gen, step, fraction):
        if gen == -1 or gen == self.generations.latest:
            self.progress.setValue(int(100 * fraction))

    def _on_worker_failed(self, gen, message):
        if gen == self.generations.latest:
            self.show_error(f"propagation failed: {message}")

    def _on_result(self, gen, result):
        if not self.generations.accept(gen) or self.doc is None:
            return
        self.last_result = result
        self._applied_gen = gen
        colours = [l.colour for l in self.doc.layers]
        self._show_overlay(result.overlay)
        if len(result.ownership) == len(self.doc.layers):
            self.layers_panel.set_ownership(result.ownership)
        if not any(l.strokes for l in self.doc.layers):
            self.preview3d.set_data([], [], [], [], colours,
                                    "No reconstruction yet: paint include strokes")
            self.progress.setValue(100)
        else:
            self.progress.setValue(50)
        self.previewApplied.emit(gen)

    def _on_preview3d(self, gen, result):
        if gen != self.generations.latest or self.doc is None:
            return                      # stale: a newer edit is on its way
        colours = [l.colour for l in self.doc.layers]
        names = [lay.name for lay in self.doc.layers]
        messages = [artist_message(None, text, names) for text in result.messages]
        if result.points is not None:
            msg = "; ".join(messages[:2])
            self.preview3d.set_data(result.points, result.point_colour, result.point_layer,
                                    result.outlines, colours,
                                    msg or f"{len(result.points)} VPLs (preview resolution)")
        self.status.setText("; ".join(messages[:3]) if messages else
                            f"{sum(len(l.strokes) for l in self.doc.layers)} strokes, "
                            f"{len(self.doc.layers)} layers")
        self._show_sources(result)
        self.progress.setValue(100)
        self.preview3d_gen = gen
        self.preview3dApplied.emit(gen)

    # ------------------------------------------------------ distant sources
    def _connect_sources(self):
        self.view.sourceToggled.connect(self.toggle_source)

    def _show_sources(self, result):
        """The detected distant sources on the probe, the 3D preview's
        DistantLights in 3D."""
        if result.sources is not None:
            self.view.set_sources(result.sources)
        self.preview3d.set_suns(result.suns or ())

    def toggle_source(self, i: int) -> bool:
        """Keep the probe view's distant source ``i`` local, or make it a
        DistantLight again: one undoable edit of the document's ``sun``."""
        marks = self.view.sources
        if self.doc is None or not 0 <= i < len(marks):
            return False
        mark = marks[i]
        if "keep_local" not in mark.why and (not mark.distant or "declared" in mark.why):
            self.status.setText(f"this source: {mark.why}; the Ctrl+click toggle changes only "
                                "sun.keep_local")
            return False
        return self.edit(m.set_source_local, self.doc.sun, mark.centroid, mark.distant)
