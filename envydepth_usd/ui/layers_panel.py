"""The layer list and the primitive editor.

Shows the document's layers (a colour swatch, a visibility box and an
editable name each, then what the layer owns: preview pixels and share of the
probe's power, with a warning badge when it owns nothing or an earlier layer
takes what it is painted on) with add / remove / up / down / colour buttons;
under the list, the current layer's warning in words and, where an earlier
layer takes its strokes, a button that stops that layer there. Then the
current layer's primitive: a type box and one field per parameter of that
type (an extrusion's reference is a list of the earlier horizontal planes).
The parameter area keeps its height whatever the type, so the rows above do
not move. Fields are validated as you type
(:func:`~.model.parse_primitive_fields`, the annotation document's own
rules): a bad value turns the field red and the message says what is wrong;
only a valid primitive is sent, when editing finishes. The widget only emits
requests; the panel applies them as undoable edits and calls
:meth:`LayersPanel.set_layers` and :meth:`LayersPanel.set_ownership`.
"""

from __future__ import annotations

from ..annotations import PRIMITIVE_TYPES
from ..errors import AnnotationError
from .model import parse_primitive_fields
from .qt import QtGui, QtWidgets, Qt, Signal, blocked
from .widgets import STATS_ROLE, WARNING_ROLE, LayerRowDelegate, rich_tip
from .words import field_words

__all__ = ["LayersPanel", "TYPE_TIPS", "FIELD_TIPS", "stats_text"]

_LABELS = {"height": "height (m)", "distance": "distance (m)",
           "reference": "reference layer", "max_distance": "max distance (m)"}
_ERROR_STYLE = "QLineEdit { background: #5a2020; }"
_KEYS = ("height", "distance", "reference", "max_distance")

#: What each primitive type is (the type box's tooltip).
TYPE_TIPS = {
    "horizontal_plane": "a floor or ceiling: a plane at a height above (+) or below (−) the probe",
    "vertical_plane": "a wall: a vertical plane at a distance, facing the probe",
    "extrusion": "walls of any plan: the selection's outline extruded up from where it meets "
                 "an earlier horizontal plane (its reference)",
    "distant": "stays in the distant environment (sky, far away): no local lights",
}
#: The parameter fields' tooltips.
FIELD_TIPS = {
    "height": "Height of the plane in metres: above the probe centre (+) or below it (−); "
              "not 0",
    "distance": "Distance of the wall from the probe centre, metres (> 0)",
    "reference": "The horizontal plane (an earlier layer) the extrusion stands on",
    "max_distance": "Optional: hits farther than this many metres go back to the distant "
                    "environment; empty for none",
}


def _swatch(colour) -> QtGui.QIcon:
    pm = QtGui.QPixmap(14, 14)
    pm.fill(QtGui.QColor(*colour))
    return QtGui.QIcon(pm)


def stats_text(own) -> str:
    """A layer's row stats: preview pixels owned and share of the power."""
    share = "<1%" if 0 < own.power < 0.005 else f"{own.power:.0%}"
    return f"{own.pixels:,} px · {share}"


class LayersPanel(QtWidgets.QWidget):
    """See the module docstring."""

    currentChanged = Signal(int)
    addRequested = Signal()
    removeRequested = Signal(int)
    moveRequested = Signal(int, int)
    renameRequested = Signal(int, str)
    colourRequested = Signal(int, object)
    primitiveEdited = Signal(int, object)
    visibilityChanged = Signal(int, bool)
    excludeRequested = Signal(int, int)       # (layer to stop, layer whose strokes stop it)

    def __init__(self, parent=None):
        super().__init__(parent)
        self._layers = ()
        self._ownership = []
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.list = QtWidgets.QListWidget()
        self.list.setObjectName("layerList")
        self.list.setItemDelegate(LayerRowDelegate(self.list))
        self.list.setToolTip("Layers in order: a pixel belongs to the first layer that selects "
                             "it. Tick to show a layer; double-click to rename")
        self.list.currentRowChanged.connect(self._row_changed)
        self.list.itemChanged.connect(self._item_changed)
        lay.addWidget(self.list, 1)
        self._build_warning(lay)
        self._build_buttons(lay)
        self._build_primitive(lay)

    def _build_warning(self, lay):
        row = QtWidgets.QHBoxLayout()
        self.warning = QtWidgets.QLabel("")
        self.warning.setObjectName("layerWarning")
        self.warning.setWordWrap(True)
        self.warning.setStyleSheet("color: #ffaa28;")
        self.warning.setAlignment(Qt.AlignLeft | Qt.AlignTop)
        self.warning.setFixedHeight(3 * self.warning.fontMetrics().lineSpacing())
        self.warning.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Fixed)
        row.addWidget(self.warning, 1)
        self.fix_button = QtWidgets.QPushButton("Stop it here")
        self.fix_button.setObjectName("layerFix")
        self.fix_button.setToolTip("Add exclude strokes to the earlier layer over this layer's "
                                   "include strokes (undoable)")
        self.fix_button.clicked.connect(self._fix)
        sp = self.fix_button.sizePolicy()
        sp.setRetainSizeWhenHidden(True)
        self.fix_button.setSizePolicy(sp)
        self.fix_button.setVisible(False)
        row.addWidget(self.fix_button, 0, Qt.AlignTop)
        lay.addLayout(row)

    def _build_buttons(self, lay):
        row = QtWidgets.QHBoxLayout()
        self.buttons = {}
        for key, text, tip in (("add", "+", "Add a layer (Ctrl+L)"),
                               ("remove", "−", "Remove the layer"),
                               ("up", "↑", "Move up: earlier layers win pixels (Alt+Up selects "
                                           "the layer above)"),
                               ("down", "↓", "Move down (Alt+Down selects the layer below)"),
                               ("colour", "Colour…", "The layer's colour (saved in the document)")):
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

    def _build_primitive(self, lay):
        box = QtWidgets.QGroupBox("Primitive")
        form = QtWidgets.QFormLayout(box)
        self.type_box = QtWidgets.QComboBox()
        self.type_box.setObjectName("primitiveType")
        self.type_box.addItems(list(PRIMITIVE_TYPES))
        for i, t in enumerate(PRIMITIVE_TYPES):
            self.type_box.setItemData(i, TYPE_TIPS[t], Qt.ToolTipRole)
        self.type_box.setToolTip("What the layer's pixels are: " +
                                 "; ".join(f"{t}: {TYPE_TIPS[t]}" for t in PRIMITIVE_TYPES))
        self.type_box.activated.connect(self._type_chosen)
        form.addRow("type", self.type_box)
        self.fields: dict[str, QtWidgets.QLineEdit] = {}
        self._field_labels = {}
        self._rows = {}
        for key in _KEYS:
            if key == "reference":
                edit = QtWidgets.QComboBox()
                edit.setObjectName("param_reference")
                edit.activated.connect(lambda _i: self._fields_changed(apply=True))
                self.reference = edit
            else:
                edit = QtWidgets.QLineEdit()
                edit.setObjectName(f"param_{key}")
                edit.textEdited.connect(lambda _t: self._fields_changed(apply=False))
                edit.editingFinished.connect(lambda: self._fields_changed(apply=True))
                self.fields[key] = edit
            edit.setToolTip(FIELD_TIPS[key])
            label = QtWidgets.QLabel(_LABELS[key])
            for w in (edit, label):           # hidden, a row keeps its place
                sp = w.sizePolicy()
                sp.setRetainSizeWhenHidden(True)
                w.setSizePolicy(sp)
            form.addRow(label, edit)
            self._rows[key] = edit
            self._field_labels[key] = label
        self.error = QtWidgets.QLabel("")
        self.error.setObjectName("paramError")
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #ff7070;")
        self.error.setFixedHeight(2 * self.error.fontMetrics().lineSpacing() + 2)
        self.error.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Fixed)
        form.addRow(self.error)
        box.setSizePolicy(QtWidgets.QSizePolicy.Preferred, QtWidgets.QSizePolicy.Fixed)
        lay.addWidget(box)
        self.primitive_box = box
        self._show_fields(self.type_box.currentText())

    # ------------------------------------------------------------ model in
    def set_layers(self, layers, current: int, hidden=()) -> None:
        """Show ``layers`` with row ``current`` selected (no signals);
        ``hidden``: names of the layers not shown over the probe."""
        self._layers = layers
        old = self.list.blockSignals(True)
        self.list.clear()
        for lay in layers:
            item = QtWidgets.QListWidgetItem(_swatch(lay.colour), lay.name)
            item.setFlags(item.flags() | Qt.ItemIsEditable | Qt.ItemIsUserCheckable)
            item.setCheckState(Qt.Unchecked if lay.name in hidden else Qt.Checked)
            self.list.addItem(item)
        if layers:
            self.list.setCurrentRow(min(max(current, 0), len(layers) - 1))
        self.list.blockSignals(old)
        self._show_ownership()
        self._load_primitive()

    def set_ownership(self, ownership) -> None:
        """Show what each layer owns (:class:`~.ownership.LayerOwnership` per
        layer, in order) and the current layer's warning."""
        self._ownership = list(ownership)
        self._show_ownership()

    def current(self) -> int:
        return self.list.currentRow()

    def show_error(self, message: str, field: str | None = None) -> None:
        self.error.setText(message)
        self.error.setToolTip(rich_tip(message))
        for key, edit in self.fields.items():
            edit.setStyleSheet(_ERROR_STYLE if key == field else "")

    def current_warning(self) -> str:
        return self.warning.text()

    # ------------------------------------------------------------ internals
    def _show_ownership(self):
        own = self._ownership if len(self._ownership) == len(self._layers) else []
        old = self.list.blockSignals(True)
        for k in range(self.list.count()):
            item = self.list.item(k)
            o = own[k] if own else None
            item.setData(STATS_ROLE, stats_text(o) if o else "")
            item.setData(WARNING_ROLE, o.warning if o else None)
            tip = (f"{self._layers[k].name}: owns {o.pixels:,} preview pixels, "
                   f"{o.area:.1%} of the sphere, {o.power:.1%} of the probe's power"
                   + (f"\n{o.warning}" if o.warning else "")) if o else self._layers[k].name
            item.setToolTip(rich_tip(tip))
        self.list.blockSignals(old)
        self.list.viewport().update()
        k = self.current()
        o = own[k] if own and 0 <= k < len(own) else None
        text = f"{self._layers[k].name}: {o.warning}" if o and o.warning else ""
        self.warning.setText(text)
        self.warning.setToolTip(rich_tip(text))
        self._fix_target = (o.taken_by, k) if o and o.warning and o.taken_by is not None else None
        if self._fix_target:
            self.fix_button.setText(f"Stop {self._layers[o.taken_by].name!r} here")
        self.fix_button.setVisible(self._fix_target is not None)

    def _fix(self):
        if self._fix_target is not None:
            self.excludeRequested.emit(*self._fix_target)

    def _with_row(self, fn):
        k = self.current()
        if 0 <= k < len(self._layers):
            fn(k)

    def _row_changed(self, k):
        self._show_ownership()
        self._load_primitive()
        self.currentChanged.emit(k)

    def _item_changed(self, item):
        k = self.list.row(item)
        if not 0 <= k < len(self._layers):
            return
        if item.text() != self._layers[k].name:
            self.renameRequested.emit(k, item.text())
        else:
            self.visibilityChanged.emit(k, item.checkState() == Qt.Checked)

    def _pick_colour(self):
        k = self.current()
        if not 0 <= k < len(self._layers):
            return
        c = QtWidgets.QColorDialog.getColor(QtGui.QColor(*self._layers[k].colour), self, "Layer colour")
        if c.isValid():
            self.colourRequested.emit(k, (c.red(), c.green(), c.blue()))

    def _show_fields(self, ptype):
        required, optional = PRIMITIVE_TYPES[ptype]
        for key, edit in self._rows.items():
            visible = key in required + optional
            edit.setVisible(visible)
            self._field_labels[key].setVisible(visible)

    def _fill_references(self, k, chosen=None):
        """The reference list: the horizontal planes before layer ``k``."""
        names = [lay.name for lay in self._layers[:k] if lay.primitive.type == "horizontal_plane"]
        with blocked(self.reference):
            self.reference.clear()
            self.reference.addItems(names)
            if chosen and chosen not in names:    # as the document has it (refused on apply)
                self.reference.addItem(chosen)
            self.reference.setCurrentIndex(self.reference.findText(chosen) if chosen else
                                           (0 if names else -1))
        if hasattr(self.reference, "setPlaceholderText"):     # Qt 5.15 and later
            self.reference.setPlaceholderText("no earlier horizontal plane")

    def _load_primitive(self):
        k = self.current()
        enabled = 0 <= k < len(self._layers)
        self.type_box.setEnabled(enabled)
        for edit in self._rows.values():
            edit.setEnabled(enabled)
        for edit in self.fields.values():
            edit.setStyleSheet("")
        self.show_error("")
        if not enabled:
            return
        prim = self._layers[k].primitive
        with blocked(self.type_box):
            self.type_box.setCurrentText(prim.type)
        for key, edit in self.fields.items():
            value = prim.params.get(key)
            edit.setText("" if value is None else f"{value:g}")
        self._fill_references(k, prim.params.get("reference"))
        self._show_fields(prim.type)

    def _type_chosen(self, _i):
        k = self.current()
        if 0 <= k < len(self._layers) and self.reference.currentIndex() < 0:
            self._fill_references(k)
        self._fields_changed(apply=True)

    def _field_texts(self) -> dict[str, str]:
        texts = {key: e.text() for key, e in self.fields.items()}
        texts["reference"] = self.reference.currentText()
        return texts

    def _fields_changed(self, apply: bool):
        k = self.current()
        if not 0 <= k < len(self._layers):
            return
        ptype = self.type_box.currentText()
        self._show_fields(ptype)
        try:
            prim = parse_primitive_fields(ptype, self._field_texts())
        except AnnotationError as e:
            self.show_error(f"{field_words(e.where)}: {e.detail}", e.where)
            return
        self.show_error("")
        if apply and prim != self._layers[k].primitive:
            self.primitiveEdited.emit(k, prim)
