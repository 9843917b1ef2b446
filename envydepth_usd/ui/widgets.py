"""Small widgets the panel's views share.

:class:`ElidedLabel` holds one line whatever its text (the full text in its
tooltip), so a long message never wraps and pushes the views around.
:class:`LayerRowDelegate` draws a layer row of the layer list: the swatch
and the name as usual (the name stays what editing edits), then, right
aligned, what the layer owns (``STATS_ROLE``) and a warning badge
(``WARNING_ROLE``).
"""

from __future__ import annotations

import html

from .qt import QtCore, QtGui, QtWidgets, Qt

__all__ = ["ElidedLabel", "LayerRowDelegate", "STATS_ROLE", "WARNING_ROLE", "BADGE", "rich_tip",
           "wrap_tooltips", "PLAIN_TIP_LENGTH"]

#: A plain tooltip longer than this is shown as rich text, which Qt wraps
#: (a plain one is one line, however long).
PLAIN_TIP_LENGTH = 80


def rich_tip(text: str) -> str:
    """``text`` as a tooltip Qt wraps: rich text when it is long."""
    if len(text) <= PLAIN_TIP_LENGTH or QtGui.Qt.mightBeRichText(text):
        return text
    return "<p>" + html.escape(text).replace("\n", "<br>") + "</p>"


def wrap_tooltips(root) -> None:
    """Make every long plain tooltip under ``root`` (itself included) wrap."""
    for w in [root] + root.findChildren(QtWidgets.QWidget):
        if w.toolTip():
            w.setToolTip(rich_tip(w.toolTip()))

#: Item data roles of the layer list: the stats text and the warning (or None).
STATS_ROLE = int(Qt.UserRole) + 1
WARNING_ROLE = int(Qt.UserRole) + 2
#: The warning badge drawn in a layer row.
BADGE = "⚠"


class ElidedLabel(QtWidgets.QLabel):
    """A one-line label: the text elided to the width, in full in the tooltip.

    :meth:`text` returns the full text (what was set)."""

    def __init__(self, text: str = "", parent=None):
        super().__init__(parent)
        self._full = ""
        self.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Fixed)
        self.setMinimumWidth(40)
        self.setText(text)

    def setText(self, text: str) -> None:     # noqa: N802 - Qt's name
        self._full = str(text)
        self.setToolTip(rich_tip(self._full))
        self._elide()

    def text(self) -> str:
        return self._full

    def resizeEvent(self, event):              # noqa: N802 - Qt's name
        super().resizeEvent(event)
        self._elide()

    def _elide(self):
        shown = self.fontMetrics().elidedText(self._full, Qt.ElideRight, max(self.width() - 4, 20))
        QtWidgets.QLabel.setText(self, shown)


class LayerRowDelegate(QtWidgets.QStyledItemDelegate):
    """A layer row: the item as usual, then its stats and badge at the right."""

    def paint(self, painter, option, index):
        stats = index.data(STATS_ROLE) or ""
        warning = index.data(WARNING_ROLE)
        right = (f"{BADGE} " if warning else "") + stats
        fm = option.fontMetrics
        room = fm.horizontalAdvance(right) + 8 if right else 0
        opt = QtWidgets.QStyleOptionViewItem(option)
        self.initStyleOption(opt, index)
        # the name is drawn in what the stats leave (elided there)
        full = QtCore.QRect(opt.rect)
        if opt.widget is not None and hasattr(opt.widget, "viewport"):
            full.setRight(opt.widget.viewport().rect().right())   # the row spans the view
        opt.rect = QtCore.QRect(full.left(), full.top(), max(full.width() - room, 40), full.height())
        style = opt.widget.style() if opt.widget else QtWidgets.QApplication.style()
        painter.save()
        painter.fillRect(full, opt.palette.highlight() if opt.state & QtWidgets.QStyle.State_Selected
                         else opt.backgroundBrush)
        style.drawControl(QtWidgets.QStyle.CE_ItemViewItem, opt, painter, opt.widget)
        if right:
            r = QtCore.QRect(full.right() - room, full.top(), room - 4, full.height())
            if warning:
                painter.setPen(QtGui.QColor(255, 170, 40))
            else:
                painter.setPen(opt.palette.color(QtGui.QPalette.Text))
            painter.drawText(r, int(Qt.AlignRight | Qt.AlignVCenter), right)
        painter.restore()
