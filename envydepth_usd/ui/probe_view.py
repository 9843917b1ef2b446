"""The probe view: the tone-mapped lat-long probe, painted on with a brush.

A plain ``QWidget`` drawn with ``QPainter`` (works offscreen and in tests).
The image repeats left and right, so panning wraps around the u seam and a
stroke can be painted straight across it; stroke points are stored with
``u`` modulo 1 and the rasteriser takes the short way across the seam.

Mouse: left drag paints (or, with the eraser, a click removes the stroke
under the cursor), starting on the image only (not in the margin above or
below it); right or middle drag pans; the wheel zooms about the
cursor. The cursor is the brush's true footprint on the sphere
(:func:`~.geometry.footprint_outline`). The view emits requests
(``strokePainted``, ``eraseRequested``); the panel turns them into undoable
edits of the document, which the view then shows.

Distant sources (the sun, :mod:`.suns`) are marked by a circle of their
angular size: solid yellow for a DistantLight, dashed grey for one kept
local; hovering one says which and why, Ctrl+click toggles it
(``sourceToggled``); a Ctrl+click elsewhere does nothing.
"""

from __future__ import annotations

import math

import numpy as np

from ..strokes import fill_row_intervals
from .geometry import footprint_block, footprint_outline, paint_footprints, unwrap_u
from .qt import QtCore, QtGui, QtWidgets, Qt, Signal

__all__ = ["ProbeView", "qimage_from_rgb", "overlay_image", "centre_path"]

TOOLS = ("include", "exclude", "erase")


def qimage_from_rgb(rgb: np.ndarray) -> QtGui.QImage:
    """A QImage owning a copy of ``(H, W, 3)`` uint8 pixels."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w = rgb.shape[:2]
    return QtGui.QImage(rgb.tobytes(), w, h, 3 * w, QtGui.QImage.Format_RGB888).copy()


def overlay_image(owner: np.ndarray, colours, alpha: int = 255, hidden=()) -> QtGui.QImage:
    """The partition as an RGBA image: each pixel in its owner's colour
    (transparent where the owner's index is in ``hidden``); the view draws
    it at its :attr:`ProbeView.overlay_opacity`."""
    h, w = owner.shape
    lut = np.zeros((len(colours) + 1, 4), dtype=np.uint8)     # row 0: no owner
    for k, c in enumerate(colours):
        lut[k + 1] = (*c, 0 if k in hidden else alpha)
    # one 4-byte gather per pixel into the image's own buffer (a gather of
    # RGBA rows and two copies took 14 ms at 800x400); a 32-bit format's
    # rows are never padded
    img = QtGui.QImage(w, h, QtGui.QImage.Format_RGBA8888)
    out = np.frombuffer(img.bits(), dtype=np.uint32, count=w * h).reshape(h, w)
    np.take(lut.view(np.uint32)[:, 0], owner.astype(np.intp) + 1, out=out)
    return img


def centre_path(points) -> QtGui.QPainterPath:
    """A stroke's polyline in (u, v), u unwrapped."""
    uv = unwrap_u(points)
    path = QtGui.QPainterPath(QtCore.QPointF(*uv[0]))
    for u, v in uv[1:]:
        path.lineTo(u, v)
    if len(uv) == 1:
        path.lineTo(uv[0][0] + 1e-4, uv[0][1])
    return path


class _StrokeLook:
    """How one stroke is drawn: its footprint (the pixels it seeds,
    :func:`~.geometry.footprint_block`) filled in the layer's colour, hatched
    for an exclude stroke, with a dark ring, so it shows over the partition
    and over its own colour; and its centre line. The current layer's
    strokes are stronger."""

    def __init__(self, stroke, colour, current: bool):
        self.stroke, self.colour = stroke, tuple(colour)
        exclude = stroke.mode == "exclude"
        self.hatched = exclude
        self.fill_alpha = 150 if current else 90
        self.edge_alpha = 200 if current else 130
        self.centre = centre_path(stroke.points)
        line = QtGui.QColor(*colour)
        line.setAlpha(255 if current else 170)
        self.line = QtGui.QPen(line, 2.0 if current else 1.2)
        self.line.setCosmetic(True)            # width in screen pixels at any zoom
        self.line.setCapStyle(Qt.RoundCap)
        if exclude:
            self.line.setStyle(Qt.DashLine)

    def paint_centre(self, p) -> None:
        p.setBrush(Qt.NoBrush)
        p.setPen(self.line)
        p.drawPath(self.centre)


class ProbeView(QtWidgets.QWidget):
    """See the module docstring.

    Signals
    -------
    strokePainted(str, float, object)
        Mode, radius in degrees, tuple of (u, v) points (u in [0, 1)).
    eraseRequested(float, float)
        (u, v) of an eraser click.
    hovered(float, float)
        (u, v) under the cursor.
    sourceToggled(int)
        Index into :attr:`sources` of a Ctrl+clicked distant source.
    """

    strokePainted = Signal(str, float, object)
    eraseRequested = Signal(float, float)
    hovered = Signal(float, float)
    sourceToggled = Signal(int)

    #: A source mark is drawn (and hit) at least this large, in degrees.
    MIN_SOURCE_RADIUS_DEG = 2.0

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMouseTracking(True)
        self.setFocusPolicy(Qt.StrongFocus)
        self.setMinimumSize(320, 160)
        self._image: QtGui.QImage | None = None
        self._overlay: QtGui.QImage | None = None
        self.show_overlay = True
        self.overlay_opacity = 0.35
        self.hidden: frozenset = frozenset()      # names of the layers not shown
        self._footprints: dict = {}               # Stroke -> its pixels on the stroke tile
        self._kernel_waits = 0
        self.layers = ()
        self.current_layer = 0
        self.tool = "include"
        self.radius_deg = 3.0
        self.zoom = 1.0
        self._pan = QtCore.QPointF(0.0, 0.0)     # offset of u = 0, v = 0 from the fitted place
        self._cursor: QtCore.QPointF | None = None
        self._drawing: list | None = None
        self._panning: QtCore.QPointF | None = None
        self._base = None               # (key, QPixmap): the probe at the screen scale
        self._composite = None          # (key, QPixmap): the same with the overlay
        self._stroke_tile = None        # (w, h, paths, QPixmap): the strokes, transparent around them
        self.sources = ()               # SourceMark: the distant sources

    # ----------------------------------------------------------- content
    def set_image(self, rgb: np.ndarray | None) -> None:
        self._image = qimage_from_rgb(rgb) if rgb is not None else None
        self.update()

    def set_overlay(self, image: QtGui.QImage | None) -> None:
        self._overlay = image
        self.update()

    def set_layers(self, layers, current: int) -> None:
        self.layers = layers
        self.current_layer = current
        self.update()

    def set_hidden(self, names) -> None:
        """Layers (by name) whose strokes are not drawn."""
        self.hidden = frozenset(names)
        self.update()

    def set_overlay_opacity(self, opacity: float) -> None:
        self.overlay_opacity = min(max(float(opacity), 0.0), 1.0)
        self.update()

    def set_sources(self, marks) -> None:
        """Show these distant sources (:class:`~.suns.SourceMark`)."""
        self.sources = tuple(marks or ())
        self.update()

    def source_at(self, u: float, v: float) -> int | None:
        """Index of the source mark under (u, v), if any."""
        from ..latlong import great_circle_distance, uv_to_direction
        p = uv_to_direction(u % 1.0, v)
        for i, s in enumerate(self.sources):
            d = np.degrees(great_circle_distance(uv_to_direction(s.u, s.v), p))
            if d <= max(s.angle / 2, self.MIN_SOURCE_RADIUS_DEG) + 0.5:
                return i
        return None

    def _paint_sources(self, p, su, sv, ox, oy):
        for s in self.sources:
            colour = QtGui.QColor(255, 220, 40) if s.distant else QtGui.QColor(170, 170, 170)
            for radius, width in ((s.angle / 2, 1.0), (max(s.angle / 2, self.MIN_SOURCE_RADIUS_DEG)
                                                       * 1.6, 2.0)):
                pen = QtGui.QPen(colour, width)
                pen.setCosmetic(True)
                if not s.distant:
                    pen.setStyle(Qt.DashLine)
                p.setPen(pen)
                p.setBrush(Qt.NoBrush)
                self._polyline(p, footprint_outline(s.u, s.v, max(radius, 0.05)), su, sv, ox, oy,
                               closed=True)

    def _source_tip(self, u: float, v: float) -> None:
        i = self.source_at(u, v) if self.sources else None
        if i is None:
            if self.toolTip().startswith("<p>distant source"):
                self.setToolTip("")
            return
        s = self.sources[i]
        # rich text, so that Qt wraps it
        self.setToolTip(f"<p>distant source: {s.angle:.2f} deg, {s.power_share:.0%} of the probe's "
                        f"power; {s.why}. Ctrl+click: "
                        + ("keep it local" if s.distant else "make it a DistantLight") + "</p>")

    def set_tool(self, tool: str) -> None:
        if tool not in TOOLS:
            raise ValueError(f"unknown tool {tool!r}; expected one of {', '.join(TOOLS)}")
        self.tool = tool
        self.update()

    def reset_view(self) -> None:
        self.zoom = 1.0
        self._pan = QtCore.QPointF(0.0, 0.0)
        self.update()

    # --------------------------------------------------------- transform
    def _frame(self):
        """Screen pixels per unit of u (su) and v (sv), and where (0, 0) is."""
        su = min(self.width(), 2.0 * self.height()) * self.zoom
        sv = su / 2.0
        ox = (self.width() - min(self.width(), 2.0 * self.height())) / 2.0 + self._pan.x()
        oy = (self.height() - min(self.width(), 2.0 * self.height()) / 2.0) / 2.0 + self._pan.y()
        return su, sv, ox, oy

    def uv_at(self, pos) -> tuple[float, float]:
        """(u, v) under a widget position; u unwrapped (not modulo 1), v clamped."""
        su, sv, ox, oy = self._frame()
        return (pos.x() - ox) / su, min(max((pos.y() - oy) / sv, 0.0), 1.0)

    def on_image(self, pos) -> bool:
        """Whether a widget position is on the image (not in the margin
        above or below it; left and right the image repeats)."""
        _, sv, _, oy = self._frame()
        return 0.0 <= (pos.y() - oy) / sv <= 1.0

    def pos_at(self, u: float, v: float) -> QtCore.QPointF:
        """Widget position of (u, v) on the copy of the image that holds u."""
        su, sv, ox, oy = self._frame()
        return QtCore.QPointF(ox + u * su, oy + v * sv)

    def _copies(self):
        """Integer offsets of the image copies that are (partly) visible."""
        su, _, ox, _ = self._frame()
        return range(int(math.floor(-ox / su)) - 1, int(math.ceil((self.width() - ox) / su)) + 1)

    # -------------------------------------------------------------- paint
    def paintEvent(self, event):
        p = QtGui.QPainter(self)
        p.fillRect(self.rect(), QtGui.QColor(40, 40, 44))
        su, sv, ox, oy = self._frame()
        tile = self._tile(su, sv)
        strokes = self._strokes_tile(su, sv)
        if tile is not None:
            for k in self._copies():
                p.drawPixmap(QtCore.QRectF(ox + k * su, oy, su, sv), tile,
                             QtCore.QRectF(tile.rect()))
        if strokes is not None:
            for k in self._copies():
                p.drawPixmap(QtCore.QRectF(ox + k * su, oy, su, sv), strokes,
                             QtCore.QRectF(strokes.rect()))
        p.setRenderHint(QtGui.QPainter.Antialiasing, True)
        if strokes is None or not self._stroke_tile[4]:      # the centre lines, unscaled
            self._paint_strokes(p, su, sv, ox, oy)
        self._paint_sources(p, su, sv, ox, oy)
        self._paint_drawing(p, su, sv, ox, oy)
        self._paint_cursor(p, su, sv, ox, oy)
        p.end()

    def _tile_size(self, su, sv):
        cap = 4096                       # beyond that, let drawPixmap scale
        return max(int(min(round(su), cap)), 1), max(int(min(round(sv), cap // 2)), 1)

    def _strokes_tile(self, su, sv):
        """The painted strokes over one copy of the image, drawn once per
        change of the strokes or of the scale: a repaint (every mouse move
        while painting) is then a blit. The footprints are rasterised as the
        seeds are (filled paths took 190 ms for 42 strokes), each stroke's
        pixels once per tile size; the centre lines are in the tile at the
        screen scale, else (zoomed past the tile's cap, the tile scaled on
        screen) drawn live. None when there are no strokes."""
        w, h = self._tile_size(su, sv)
        paths = self._stroke_paths()          # a new list whenever the strokes change
        if not paths:
            return None
        if not fill_row_intervals.signatures and self._kernel_waits < 30:
            # the rasteriser's compiled loop is still being loaded (by the
            # propagation thread, just after a probe is opened): waiting for
            # it here froze the window for a second; the lines until then
            # (for 3 s at most: with no propagation thread, load it here)
            self._kernel_waits += 1
            QtCore.QTimer.singleShot(100, self.update)
            return None
        lines = w == round(su) and h == round(sv)
        old = self._stroke_tile
        if old is None or old[:2] != (w, h) or old[2] is not paths or old[4] != lines:
            # the rasteriser wraps a footprint across the seam by itself
            rgba = paint_footprints(np.zeros((h, w, 4), np.uint8), [
                (self._footprint_block(look.stroke, w, h), look.colour, look.fill_alpha,
                 look.edge_alpha, look.hatched) for look in paths])
            img = QtGui.QImage(rgba.data, w, h, 4 * w, QtGui.QImage.Format_RGBA8888)
            pm = QtGui.QPixmap.fromImage(img)
            if lines:
                q = QtGui.QPainter(pm)
                q.setRenderHint(QtGui.QPainter.Antialiasing, True)
                for k in (-1, 0, 1):  # a line unwrapped past u = 0 or 1 shows in part here
                    q.setTransform(QtGui.QTransform(w, 0, 0, h, k * w, 0))
                    for look in paths:
                        look.paint_centre(q)
                q.end()
            self._stroke_tile = (w, h, paths, pm, lines)
        return self._stroke_tile[3]

    def _tile(self, su, sv):
        """The image with the overlay at the screen scale, rebuilt only when
        one of them or the scale changes: the probe is scaled (smoothly) once
        per zoom level, the overlay (cheap, nearest) once per result, so a
        repaint is a few blits."""
        if self._image is None:
            return None
        w, h = self._tile_size(su, sv)
        base_key = (w, h, id(self._image))
        if self._base is None or self._base[0] != base_key:
            img = self._image.scaled(w, h, Qt.IgnoreAspectRatio,
                                     Qt.SmoothTransformation if w <= self._image.width()
                                     else Qt.FastTransformation)
            self._base = (base_key, QtGui.QPixmap.fromImage(img))
            self._composite = None
        overlay = self._overlay if self.show_overlay else None
        key = base_key + (id(overlay), self.overlay_opacity)
        if self._composite is None or self._composite[0] != key:
            pm = QtGui.QPixmap(self._base[1])
            if overlay is not None:
                q = QtGui.QPainter(pm)
                q.setOpacity(self.overlay_opacity)
                q.drawImage(QtCore.QRectF(0, 0, w, h), overlay)
                q.end()
            self._composite = (key, pm)
        return self._composite[1]

    def _polyline(self, p, uv, su, sv, ox, oy, closed=False):
        for k in self._copies():
            poly = QtGui.QPolygonF([QtCore.QPointF(ox + (u + k) * su, oy + v * sv) for u, v in uv])
            if closed:
                p.drawPolygon(poly)
            elif len(uv) == 1:
                p.drawPoint(poly[0])
            else:
                p.drawPolyline(poly)

    def _footprint_block(self, stroke, w: int, h: int):
        """A stroke's pixels on the tile (cached per stroke and tile size)."""
        if self._footprints.get("size") != (w, h) or len(self._footprints) > 4000:
            self._footprints = {"size": (w, h)}
        block = self._footprints.get(stroke)
        if block is None:
            block = self._footprints[stroke] = footprint_block(stroke, h, w)
        return block

    def _stroke_paths(self):
        """Per stroke of a shown layer: its footprint path, its centre line
        and how to draw them, built once per change of the layers (drawing
        is then one transform per copy)."""
        # (the key holds the layers themselves: an id alone can be reused)
        key = (self.layers, self.current_layer, self.hidden)
        old = getattr(self, "_paths_key", None)
        if old is None or old[0] is not key[0] or old[1:] != key[1:]:
            out = []
            for k, lay in enumerate(self.layers):
                if lay.name in self.hidden:
                    continue
                current = k == self.current_layer
                for s in lay.strokes:
                    out.append(_StrokeLook(s, lay.colour, current))
            self._paths, self._paths_key = out, key
        return self._paths

    def _paint_strokes(self, p, su, sv, ox, oy, copies=None):
        """The strokes' centre lines, drawn live (when the tile is scaled)."""
        paths = self._stroke_paths()
        if not paths:
            return
        p.save()
        for k in self._copies() if copies is None else copies:
            p.setTransform(QtGui.QTransform(su, 0, 0, sv, ox + k * su, oy))
            for look in paths:
                look.paint_centre(p)
        p.restore()

    def _paint_drawing(self, p, su, sv, ox, oy):
        """The stroke being painted."""
        if self._drawing:
            colour = self.layers[self.current_layer].colour if self.layers else (255, 255, 255)
            pen = QtGui.QPen(QtGui.QColor(*colour), 2.5)
            if self.tool == "exclude":
                pen.setStyle(Qt.DashLine)
            p.setPen(pen)
            self._polyline(p, self._drawing, su, sv, ox, oy)

    def _paint_cursor(self, p, su, sv, ox, oy):
        if self._cursor is None:
            return
        u, v = self.uv_at(self._cursor)
        outline = footprint_outline(u, v, self.radius_deg)
        colour = {"include": QtGui.QColor(255, 255, 255), "exclude": QtGui.QColor(20, 20, 20),
                  "erase": QtGui.QColor(255, 60, 60)}[self.tool]
        pen = QtGui.QPen(colour, 1.5)
        if self.tool == "exclude":
            pen.setStyle(Qt.DashLine)
        p.setPen(pen)
        p.setBrush(Qt.NoBrush)
        self._polyline(p, outline, su, sv, ox, oy, closed=True)

    # -------------------------------------------------------------- mouse
    def mousePressEvent(self, e):
        pos = e.position() if hasattr(e, "position") else QtCore.QPointF(e.pos())
        if e.button() == Qt.LeftButton and e.modifiers() & Qt.ControlModifier:
            # Ctrl+click is for the distant sources: it never paints
            i = self.source_at(*self.uv_at(pos)) if self.on_image(pos) else None
            if i is not None:
                self.sourceToggled.emit(i)
        elif e.button() == Qt.LeftButton and self.on_image(pos):
            # (a press in the margin would paint at the pole: ignored)
            u, v = self.uv_at(pos)
            if self.tool == "erase":
                self.eraseRequested.emit(u % 1.0, v)
            else:
                self._drawing = [(u, v)]
        elif e.button() in (Qt.RightButton, Qt.MiddleButton):
            self._panning = pos
        self.update()

    def mouseMoveEvent(self, e):
        pos = e.position() if hasattr(e, "position") else QtCore.QPointF(e.pos())
        self._cursor = pos if self.on_image(pos) or self._drawing is not None else None
        u, v = self.uv_at(pos)
        if self.on_image(pos):
            self.hovered.emit(u % 1.0, v)
        self._source_tip(u, v)
        if self._drawing is not None and e.buttons() & Qt.LeftButton:
            last = self.pos_at(*self._drawing[-1])
            if (pos - last).manhattanLength() >= 3.0:       # skip sub-pixel jitter
                self._drawing.append((u, v))
        elif self._panning is not None:
            self._pan += pos - self._panning
            self._panning = pos
        self.update()

    def mouseReleaseEvent(self, e):
        if e.button() == Qt.LeftButton and self._drawing is not None:
            pts = tuple((round(u % 1.0, 6) % 1.0, round(v, 6)) for u, v in self._drawing)
            self._drawing = None
            self.strokePainted.emit(self.tool, float(self.radius_deg), pts)
        elif e.button() in (Qt.RightButton, Qt.MiddleButton):
            self._panning = None
        self.update()

    def leaveEvent(self, e):
        self._cursor = None
        self.update()

    def wheelEvent(self, e):
        pos = e.position() if hasattr(e, "position") else QtCore.QPointF(e.pos())
        self.zoom_at(pos, 1.25 ** (e.angleDelta().y() / 120.0))

    def zoom_at(self, pos, factor: float) -> None:
        """Zoom by ``factor`` keeping the point under ``pos`` in place."""
        u, v = self.uv_at(pos)
        self.zoom = min(max(self.zoom * factor, 0.25), 32.0)
        new = self.pos_at(u, v)
        self._pan += pos - new
        self.update()
