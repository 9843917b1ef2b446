"""The panel's tool bar: painting tools, brush, how the probe is shown,
the export's selection engine and the progress bar.

Widgets and their state only: :class:`ToolBar` emits what the user chose
and :class:`~.panel.EnvyDepthPanel` acts on it (the tools and the brush
drive the probe view, the display settings its tone mapping).
"""

from __future__ import annotations

from ..selection import DEFAULT_ENGINE, ENGINES
from .display import default_display, default_view, displays, views
from .qt import QtWidgets, Qt, Signal, blocked

__all__ = ["ToolBar", "TOOLS"]

#: Painting tools: name, button text, key.
TOOLS = (("include", "Include", "I"), ("exclude", "Exclude", "X"), ("erase", "Eraser", "E"))


class ToolBar(QtWidgets.QWidget):
    """Two rows of controls above the probe view (so that the panel fits a
    900 px dock): painting (tools, brush, partition and its opacity,
    progress), then how the probe is shown and the export's engine.

    Signals
    -------
    toolChosen(str)
        A tool button was clicked (``"include"``, ``"exclude"``, ``"erase"``).
    brushChanged(float)
        The brush radius, degrees on the sphere.
    displayChanged()
        Exposure, Reinhard, display or view changed: see :meth:`display_settings`.
    overlayToggled(bool)
        Show the partition over the probe.
    opacityChanged(float)
        The partition's opacity, 0..1.
    notice(str)
        Something the user should read (the view that Reinhard switched to).
    """

    toolChosen = Signal(str)
    brushChanged = Signal(float)
    displayChanged = Signal()
    overlayToggled = Signal(bool)
    opacityChanged = Signal(float)
    notice = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        rows = QtWidgets.QVBoxLayout(self)
        rows.setContentsMargins(0, 0, 0, 0)
        rows.setSpacing(2)
        paint, show = QtWidgets.QHBoxLayout(), QtWidgets.QHBoxLayout()
        rows.addLayout(paint)
        rows.addLayout(show)
        self._paint_row(paint)
        self._show_row(show)

    def _paint_row(self, bar):
        self.tool_buttons = {}
        group = QtWidgets.QButtonGroup(self)
        tips = {"include": "paint what belongs to the current layer",
                "exclude": "paint what does not (it stops the layer's selection there)",
                "erase": "click a stroke of the current layer to remove it"}
        for tool, text, key in TOOLS:
            b = QtWidgets.QToolButton()
            b.setText(text)
            b.setCheckable(True)
            b.setToolTip(f"{text} ({key}): {tips[tool]}")
            b.setObjectName(f"tool_{tool}")
            b.clicked.connect(lambda _c=False, t=tool: self.toolChosen.emit(t))
            group.addButton(b)
            bar.addWidget(b)
            self.tool_buttons[tool] = b
        self.tool_buttons["include"].setChecked(True)
        bar.addWidget(QtWidgets.QLabel("brush °"))
        self.brush = QtWidgets.QDoubleSpinBox()
        self.brush.setObjectName("brushSize")
        self.brush.setRange(0.2, 45.0)
        self.brush.setSingleStep(0.5)
        self.brush.setValue(3.0)
        self.brush.setToolTip("Brush radius as an angle on the sphere ([ and ]); strokes are "
                              "drawn at this width")
        self.brush.valueChanged.connect(lambda v: self.brushChanged.emit(float(v)))
        bar.addWidget(self.brush)
        self.overlay_box = QtWidgets.QCheckBox("Partition")
        self.overlay_box.setChecked(True)
        self.overlay_box.setToolTip("Show each pixel in the colour of the layer that owns it (O)")
        self.overlay_box.toggled.connect(self.overlayToggled.emit)
        bar.addWidget(self.overlay_box)
        self.opacity = QtWidgets.QSlider(Qt.Horizontal)
        self.opacity.setObjectName("overlayOpacity")
        self.opacity.setRange(0, 100)
        self.opacity.setValue(35)
        self.opacity.setMaximumWidth(110)
        self.opacity.setToolTip("Opacity of the partition over the probe")
        self.opacity.valueChanged.connect(lambda v: self.opacityChanged.emit(v / 100.0))
        bar.addWidget(self.opacity)
        bar.addStretch(1)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setMaximumWidth(140)
        self.progress.setRange(0, 100)
        self.progress.setFormat("%p%")
        self.progress.setToolTip("The preview's propagation, then its 3D preview; an export's steps")
        bar.addWidget(self.progress)

    def _show_row(self, bar):
        bar.addWidget(QtWidgets.QLabel("exposure"))
        self.exposure = QtWidgets.QDoubleSpinBox()
        self.exposure.setObjectName("exposure")
        self.exposure.setRange(-12.0, 12.0)
        self.exposure.setSingleStep(0.5)
        self.exposure.setSuffix(" EV")
        self.exposure.setToolTip("Exposure of the probe on screen, in stops (the strokes and "
                                 "the export do not change)")
        self.exposure.valueChanged.connect(lambda _v: self.displayChanged.emit())
        bar.addWidget(self.exposure)
        self.reinhard = QtWidgets.QCheckBox("Reinhard")
        self.reinhard.setObjectName("reinhard")
        self.reinhard.setChecked(True)
        self.reinhard.setToolTip("Compress the highlights (Reinhard) before the display; the "
                                 "view switches to match (Un-tone-mapped with it, the "
                                 "display's default without)")
        self.reinhard.toggled.connect(self._reinhard_toggled)
        bar.addWidget(self.reinhard)
        self.display_box = QtWidgets.QComboBox()
        self.display_box.setObjectName("display")
        self.display_box.setToolTip("OCIO display the probe is shown for")
        self.display_box.addItems(displays())
        self.display_box.setCurrentText(default_display())
        self.view_box = QtWidgets.QComboBox()
        self.view_box.setObjectName("view")
        self.view_box.setToolTip("OCIO view transform of the display")
        for box in (self.display_box, self.view_box):
            box.setSizeAdjustPolicy(QtWidgets.QComboBox.AdjustToMinimumContentsLengthWithIcon)
            box.setMinimumContentsLength(10)
        self._fill_views()
        self.display_box.currentTextChanged.connect(self._views_changed)
        self.view_box.currentTextChanged.connect(lambda _t: self.displayChanged.emit())
        bar.addWidget(self.display_box)
        bar.addWidget(self.view_box)
        bar.addStretch(1)
        bar.addWidget(QtWidgets.QLabel("export"))
        self.export_engine = QtWidgets.QComboBox()
        self.export_engine.setObjectName("exportSelection")
        self.export_engine.addItems([e for e in ENGINES if e != "exact"])
        self.export_engine.setCurrentText(DEFAULT_ENGINE)
        self.export_engine.setToolTip(
            "<p>Selection engine of Export (as <i>envydepth extract --selection</i>): "
            "<b>fine</b> (the default), closer to the paper's filter where a selection ends at "
            "an anti-aliased edge; <b>fast</b>, what the preview's full result uses, about half "
            "the time.</p>")
        bar.addWidget(self.export_engine)

    def set_tool(self, tool: str) -> None:
        """Show ``tool`` as the chosen one (no signal)."""
        self.tool_buttons[tool].setChecked(True)

    def display_settings(self) -> tuple:
        """``(exposure EV, display or None, view or None, reinhard)`` for
        :func:`~.display.display_image`."""
        return (self.exposure.value(), self.display_box.currentText() or None,
                self.view_box.currentText() or None, self.reinhard.isChecked())

    def _fill_views(self):
        with blocked(self.view_box):
            self.view_box.clear()
            d = self.display_box.currentText()
            self.view_box.addItems(views(d))
            self.view_box.setCurrentText(default_view(d, self.reinhard.isChecked()))

    def _reinhard_toggled(self, on):
        before = self.view_box.currentText()
        self._views_changed()
        after = self.view_box.currentText()
        if after != before:
            self.notice.emit(f"Reinhard {'on' if on else 'off'}: view set to {after!r} "
                             f"(was {before!r})")

    def _views_changed(self, *_):
        # the views offered (and the default one) follow the display and Reinhard
        self._fill_views()
        self.displayChanged.emit()
