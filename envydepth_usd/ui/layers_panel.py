"""The layer list and the primitive editor.

Shows the document's layers (a colour swatch and an editable name each)
with add / remove / up / down / colour buttons, and the current layer's
primitive: a type box and one field per parameter of that type. Fields are
validated as you type (:func:`~.model.parse_primitive_fields`, the annotation
document's own rules): a bad value turns the field red and the message says
what is wrong; only a valid primitive is sent, when editing finishes. The
widget only emits requests; the panel applies them as undoable edits and
calls :meth:`LayersPanel.set_layers` with the result.
"""

from __future__ import annotations

from ..annotations import PRIMITIVE_TYPES
from ..errors import AnnotationError
from .model import parse_primitive_fields
from .qt import QtGui, QtWidgets, Qt, Signal, blocked

__all__ = ["LayersPanel"]

_LABELS = {"height": "height (m)", "distance": "distance (m)",
           "reference": "reference layer", "max_distance": "max distance (m)"}
_ERROR_STYLE = "QLineEdit { background: #5a2020; }"


def _swatch(colour) -> QtGui.QIcon:
    pm = QtGui.QPixmap(14, 14)
    pm.fill(QtGui.QColor(*colour))
    return QtGui.QIcon(pm)


class LayersPanel(QtWidgets.QWidget):
    """See the module docstring."""

    currentChanged = Signal(int)
    addRequested = Signal()
    removeRequested = Signal(int)
    moveRequested = Signal(int, int)
    renameRequested = Signal(int, str)
    colourRequested = Signal(int, object)
    primitiveEdited = Signal(int, object)

    def __init__(self, parent=None):
        super().__init__(parent)
        self._layers = ()
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.list = QtWidgets.QListWidget()
        self.list.setObjectName("layerList")
        self.list.currentRowChanged.connect(self._row_changed)
        self.list.itemChanged.connect(self._item_changed)
        lay.addWidget(self.list, 1)
        row = QtWidgets.QHBoxLayout()
        self.buttons = {}
        for key, text, tip in (("add", "+", "Add a layer (Ctrl+L)"), ("remove", "−", "Remove the layer"),
                               ("up", "↑", "Move up (earlier layers win pixels)"),
                               ("down", "↓", "Move down"), ("colour", "Colour…", "Layer colour")):
            b = QtWidgets.QPushButton(text)
            b.setToolTip(tip)
            b.setObjectName(f"layer_{key}")
            row.addWidget(b)
            self.buttons[key] = b
        lay.addLayout(row)
        self.buttons["add"].clicked.connect(self.addRequested.emit)
        self.buttons["remove"].clicked.connect(lambda: self._with_row(self.removeRequested.emit))
        self.buttons["up"].clicked.connect(lambda: self._with_row(lambda k: self.moveRequested.emit(k, -1)))
        self.buttons["down"].clicked.connect(lambda: self._with_row(lambda k: self.moveRequested.emit(k, 1)))
        self.buttons["colour"].clicked.connect(self._pick_colour)

        box = QtWidgets.QGroupBox("Primitive")
        form = QtWidgets.QFormLayout(box)
        self.type_box = QtWidgets.QComboBox()
        self.type_box.addItems(list(PRIMITIVE_TYPES))
        self.type_box.activated.connect(lambda _i: self._fields_changed(apply=True))
        form.addRow("type", self.type_box)
        self.fields: dict[str, QtWidgets.QLineEdit] = {}
        self._field_labels = {}
        for key in ("height", "distance", "reference", "max_distance"):
            edit = QtWidgets.QLineEdit()
            edit.setObjectName(f"param_{key}")
            edit.textEdited.connect(lambda _t: self._fields_changed(apply=False))
            edit.editingFinished.connect(lambda: self._fields_changed(apply=True))
            label = QtWidgets.QLabel(_LABELS[key])
            form.addRow(label, edit)
            self.fields[key] = edit
            self._field_labels[key] = label
        self.error = QtWidgets.QLabel("")
        self.error.setObjectName("paramError")
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #ff7070;")
        form.addRow(self.error)
        lay.addWidget(box)
        self._show_fields(self.type_box.currentText())

    # ------------------------------------------------------------ model in
    def set_layers(self, layers, current: int) -> None:
        """Show ``layers`` with row ``current`` selected (no signals)."""
        self._layers = layers
        old = self.list.blockSignals(True)
        self.list.clear()
        for lay in layers:
            item = QtWidgets.QListWidgetItem(_swatch(lay.colour), lay.name)
            item.setFlags(item.flags() | Qt.ItemIsEditable)
            self.list.addItem(item)
        if layers:
            self.list.setCurrentRow(min(max(current, 0), len(layers) - 1))
        self.list.blockSignals(old)
        self._load_primitive()

    def current(self) -> int:
        return self.list.currentRow()

    def show_error(self, message: str, field: str | None = None) -> None:
        self.error.setText(message)
        for key, edit in self.fields.items():
            edit.setStyleSheet(_ERROR_STYLE if key == field else "")

    # ------------------------------------------------------------ internals
    def _with_row(self, fn):
        k = self.current()
        if 0 <= k < len(self._layers):
            fn(k)

    def _row_changed(self, k):
        self._load_primitive()
        self.currentChanged.emit(k)

    def _item_changed(self, item):
        k = self.list.row(item)
        if 0 <= k < len(self._layers) and item.text() != self._layers[k].name:
            self.renameRequested.emit(k, item.text())

    def _pick_colour(self):
        k = self.current()
        if not 0 <= k < len(self._layers):
            return
        c = QtWidgets.QColorDialog.getColor(QtGui.QColor(*self._layers[k].colour), self, "Layer colour")
        if c.isValid():
            self.colourRequested.emit(k, (c.red(), c.green(), c.blue()))

    def _show_fields(self, ptype):
        required, optional = PRIMITIVE_TYPES[ptype]
        for key, edit in self.fields.items():
            visible = key in required + optional
            edit.setVisible(visible)
            self._field_labels[key].setVisible(visible)

    def _load_primitive(self):
        k = self.current()
        enabled = 0 <= k < len(self._layers)
        self.type_box.setEnabled(enabled)
        for edit in self.fields.values():
            edit.setEnabled(enabled)
            edit.setStyleSheet("")
        self.error.setText("")
        if not enabled:
            return
        prim = self._layers[k].primitive
        with blocked(self.type_box):
            self.type_box.setCurrentText(prim.type)
        for key, edit in self.fields.items():
            value = prim.params.get(key)
            edit.setText("" if value is None else (value if isinstance(value, str) else f"{value:g}"))
        self._show_fields(prim.type)

    def _fields_changed(self, apply: bool):
        k = self.current()
        if not 0 <= k < len(self._layers):
            return
        ptype = self.type_box.currentText()
        self._show_fields(ptype)
        try:
            prim = parse_primitive_fields(ptype, {key: e.text() for key, e in self.fields.items()})
        except AnnotationError as e:
            self.show_error(f"{e.where}: {e.detail}", e.where)
            return
        self.show_error("")
        if apply and prim != self._layers[k].primitive:
            self.primitiveEdited.emit(k, prim)
