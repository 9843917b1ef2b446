"""The 3D preview: the reconstructed VPLs as a point cloud, with QPainter.

No OpenGL (``QOpenGLWidget`` does not work offscreen or in tests): points
are projected with numpy and drawn in colour groups. Left drag orbits about
the probe centre, the wheel zooms. Shown: the VPLs in their probe colour
(or their layer's colour), the probe centre (a white cross with the axes,
x red, y green, z blue), each primitive's outline in its layer colour and
each distant source's direction (a yellow line from the centre toward it,
with a disk at its end: a DistantLight shines along it, from infinitely far).
"""

from __future__ import annotations

import numpy as np

from .qt import QtCore, QtGui, QtWidgets, Qt

__all__ = ["Preview3D", "project"]

#: Most points drawn (a stride picks them); enough to read the geometry.
MAX_POINTS = 40000


def project(points, yaw: float, pitch: float, distance: float, width: int, height: int,
            fov_deg: float = 50.0):
    """Perspective projection of ``(N, 3)`` points, camera orbiting the origin.

    Returns
    -------
    xy : (N, 2) ndarray
        Widget coordinates.
    depth : (N,) ndarray
        Distance along the view axis (points with ``depth <= 0.05`` are behind).
    """
    p = np.asarray(points, dtype=np.float64)
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    # camera basis: orbit by yaw about +Y, then pitch about the camera's x
    x = p[:, 0] * cy - p[:, 2] * sy
    z = p[:, 0] * sy + p[:, 2] * cy
    y = p[:, 1]
    y2 = y * cp - z * sp
    z2 = y * sp + z * cp
    depth = z2 + distance
    f = 0.5 * min(width, height) / np.tan(np.deg2rad(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        sx = width / 2 + f * x / depth
        sy_ = height / 2 - f * y2 / depth
    return np.column_stack([sx, sy_]), depth


class Preview3D(QtWidgets.QWidget):
    """See the module docstring."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(240, 200)
        self.yaw, self.pitch, self.distance = 0.6, 0.45, 9.0
        self.colour_by_layer = False
        self.points = np.zeros((0, 3))
        self.point_colour = np.zeros((0, 3), np.uint8)
        self.point_layer = np.zeros(0, np.int16)
        self.layer_colours = []
        self.outlines = []
        self.message = "No reconstruction yet: paint include strokes"
        self._drag = None
        self.setToolTip("VPLs of the preview: drag to turn, wheel to zoom")
        self.suns = ()

    def set_data(self, points, point_colour, point_layer, outlines, layer_colours,
                 message: str = "") -> None:
        self.points = np.asarray(points, dtype=np.float64)
        self.point_colour = np.asarray(point_colour, dtype=np.uint8)
        self.point_layer = np.asarray(point_layer)
        self.outlines = list(outlines)
        self.layer_colours = list(layer_colours)
        self.message = message
        self.setToolTip(message or "VPLs of the preview: drag to turn, wheel to zoom")
        if len(self.points):
            r = float(np.percentile(np.linalg.norm(self.points, axis=1), 95))
            self.distance = max(2.5 * r, 1.0)
        self.update()

    def set_suns(self, suns) -> None:
        """Draw these distant sources' directions (DistantSource)."""
        self.suns = tuple(suns or ())
        self.update()

    def sun_segments(self, w: int, h: int):
        """Per distant source, the widget positions of the probe centre and
        of the end of its direction line (None when behind the camera)."""
        out = []
        length = 0.3 * self.distance
        for s in self.suns:
            d = np.asarray(s.direction, dtype=np.float64)
            xy, depth = project(np.array([[0.0, 0.0, 0.0], length * d]), self.yaw, self.pitch,
                                self.distance, w, h)
            out.append(None if (depth <= 0.05).any() else xy)
        return out

    def _paint_suns(self, p, w, h):
        colour = QtGui.QColor(255, 220, 40)
        for xy in self.sun_segments(w, h):
            if xy is None:
                continue
            a, b = QtCore.QPointF(*xy[0]), QtCore.QPointF(*xy[1])
            pen = QtGui.QPen(colour, 2)
            pen.setStyle(Qt.DashLine)
            p.setPen(pen)
            p.drawLine(a, b)
            p.setPen(QtGui.QPen(colour, 1))
            p.setBrush(colour)
            p.drawEllipse(b, 5.0, 5.0)
            p.setBrush(Qt.NoBrush)
            p.drawText(b + QtCore.QPointF(8, 4), "sun")

    def paintEvent(self, event):
        p = QtGui.QPainter(self)
        p.fillRect(self.rect(), QtGui.QColor(22, 22, 26))
        w, h = self.width(), self.height()
        if len(self.points):
            p.drawImage(0, 0, self._splat(w, h))
        p.setRenderHint(QtGui.QPainter.Antialiasing, True)
        for o in self.outlines:
            colour = self.layer_colours[o.layer] if o.layer < len(self.layer_colours) else (255, 255, 255)
            xy, depth = project(o.points, self.yaw, self.pitch, self.distance, w, h)
            if (depth <= 0.05).any():
                continue
            p.setPen(QtGui.QPen(QtGui.QColor(*colour), 1.5))
            p.drawPolyline(QtGui.QPolygonF([QtCore.QPointF(x, y) for x, y in xy]))
        self._paint_centre(p, w, h)
        self._paint_suns(p, w, h)
        self._paint_message(p, w, h)
        p.end()

    def _paint_message(self, p, w: int, h: int):
        """The message, wrapped, on a dark band as high as it needs (at most
        half the view; the tooltip holds all of it)."""
        if not self.message:
            return
        flags = int(Qt.TextWordWrap | Qt.AlignLeft | Qt.AlignTop)
        need = p.boundingRect(QtCore.QRectF(6, 4, w - 12, h), flags, self.message)
        rect = QtCore.QRectF(6, 4, w - 12, min(need.height(), h / 2))
        p.fillRect(rect.adjusted(-4, -2, 4, 2), QtGui.QColor(0, 0, 0, 150))
        p.setPen(QtGui.QColor(220, 220, 220))
        p.save()
        p.setClipRect(rect)
        p.drawText(rect, flags, self.message)
        p.restore()

    def _splat(self, w: int, h: int):
        """The points as one image (2x2 pixels each, nearest in front),
        drawn with numpy: per-point QPainter calls would stall the UI."""
        n = len(self.points)
        step = max(1, n // MAX_POINTS)
        pts = self.points[::step]
        if self.colour_by_layer and self.layer_colours:
            lut = np.array(self.layer_colours, dtype=np.uint8).reshape(-1, 3)
            cols = lut[np.clip(self.point_layer[::step], 0, len(lut) - 1)]
        else:
            cols = self.point_colour[::step]
        xy, depth = project(pts, self.yaw, self.pitch, self.distance, w, h)
        x = np.floor(xy[:, 0]).astype(np.int64)
        y = np.floor(xy[:, 1]).astype(np.int64)
        ok = (depth > 0.05) & (x >= 0) & (x < w - 1) & (y >= 0) & (y < h - 1)
        order = np.argsort(-depth[ok])              # far first, so near ones overwrite
        x, y, cols = x[ok][order], y[ok][order], cols[ok][order]
        rgba = np.zeros((h, w, 4), dtype=np.uint8)
        for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
            rgba[y + dy, x + dx, :3] = cols
            rgba[y + dy, x + dx, 3] = 255
        return QtGui.QImage(rgba.tobytes(), w, h, 4 * w, QtGui.QImage.Format_RGBA8888).copy()

    def _paint_centre(self, p, w, h):
        axes = np.array([[0, 0, 0], [0.4, 0, 0], [0, 0.4, 0], [0, 0, 0.4]])
        xy, depth = project(axes, self.yaw, self.pitch, self.distance, w, h)
        if (depth <= 0.05).any():
            return
        o = QtCore.QPointF(*xy[0])
        for i, c in ((1, (230, 60, 60)), (2, (60, 220, 60)), (3, (80, 120, 255))):
            p.setPen(QtGui.QPen(QtGui.QColor(*c), 2))
            p.drawLine(o, QtCore.QPointF(*xy[i]))
        p.setPen(QtGui.QPen(QtGui.QColor(255, 255, 255), 2))
        p.drawLine(o + QtCore.QPointF(-5, 0), o + QtCore.QPointF(5, 0))
        p.drawLine(o + QtCore.QPointF(0, -5), o + QtCore.QPointF(0, 5))

    def mousePressEvent(self, e):
        pos = e.position() if hasattr(e, "position") else QtCore.QPointF(e.pos())
        self._drag = pos

    def mouseMoveEvent(self, e):
        if self._drag is None:
            return
        pos = e.position() if hasattr(e, "position") else QtCore.QPointF(e.pos())
        d = pos - self._drag
        self._drag = pos
        self.yaw += 0.01 * d.x()
        self.pitch = float(np.clip(self.pitch + 0.01 * d.y(), -1.5, 1.5))
        self.update()

    def mouseReleaseEvent(self, e):
        self._drag = None

    def wheelEvent(self, e):
        self.distance = float(np.clip(self.distance * 0.85 ** (e.angleDelta().y() / 120.0), 0.3, 500))
        self.update()
