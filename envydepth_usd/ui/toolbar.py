"""The panel's tool bar: painting tools, brush, how the probe is shown,
the export's selection engine and the progress bar.

Widgets and their state only: :class:`ToolBar` emits what the user chose
and :class:`~.panel.EnvyDepthPanel` acts on it (the tools and the brush
drive the probe view, the display settings its tone mapping).
"""

from __future__ import annotations

from ..selection import DEFAULT_ENGINE, ENGINES
from .display import default_display, default_view, displays, views
from .qt import QtWidgets, Signal, blocked

__all__ = ["ToolBar", "TOOLS"]

#: Painting tools: name, button text, key.
TOOLS = (("include", "Include", "I"), ("exclude", "Exclude", "X"), ("erase", "Eraser", "E"))


class ToolBar(QtWidgets.QWidget):
    """One row of controls above the probe view.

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
    """

    toolChosen = Signal(str)
    brushChanged = Signal(float)
    displayChanged = Signal()
    overlayToggled = Signal(bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        bar = QtWidgets.QHBoxLayout(self)
        bar.setContentsMargins(0, 0, 0, 0)
        self.tool_buttons = {}
        group = QtWidgets.QButtonGroup(self)
        for tool, text, key in TOOLS:
            b = QtWidgets.QToolButton()
            b.setText(text)
            b.setCheckable(True)
            b.setToolTip(f"{text} ({key})")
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
        self.brush.setToolTip("Brush radius as an angle on the sphere ([ and ])")
        self.brush.valueChanged.connect(lambda v: self.brushChanged.emit(float(v)))
        bar.addWidget(self.brush)
        bar.addWidget(QtWidgets.QLabel("exposure"))
        self.exposure = QtWidgets.QDoubleSpinBox()
        self.exposure.setRange(-12.0, 12.0)
        self.exposure.setSingleStep(0.5)
        self.exposure.setSuffix(" EV")
        self.exposure.valueChanged.connect(lambda _v: self.displayChanged.emit())
        bar.addWidget(self.exposure)
        self.reinhard = QtWidgets.QCheckBox("Reinhard")
        self.reinhard.setChecked(True)
        self.reinhard.toggled.connect(self._views_changed)
        bar.addWidget(self.reinhard)
        self.display_box = QtWidgets.QComboBox()
        self.display_box.addItems(displays())
        self.display_box.setCurrentText(default_display())
        self.view_box = QtWidgets.QComboBox()
        self._fill_views()
        self.display_box.currentTextChanged.connect(self._views_changed)
        self.view_box.currentTextChanged.connect(lambda _t: self.displayChanged.emit())
        bar.addWidget(self.display_box)
        bar.addWidget(self.view_box)
        self.overlay_box = QtWidgets.QCheckBox("Partition")
        self.overlay_box.setChecked(True)
        self.overlay_box.setToolTip("Show each pixel in its layer's colour (O)")
        self.overlay_box.toggled.connect(self.overlayToggled.emit)
        bar.addWidget(self.overlay_box)
        bar.addStretch(1)
        bar.addWidget(QtWidgets.QLabel("export"))
        self.export_engine = QtWidgets.QComboBox()
        self.export_engine.setObjectName("exportSelection")
        self.export_engine.addItems([e for e in ENGINES if e != "exact"])
        self.export_engine.setCurrentText(DEFAULT_ENGINE)
        self.export_engine.setToolTip(
            "Selection engine of Export (as envydepth extract --selection): fine (the "
            "default), closer to the paper's filter where a selection ends at an anti-aliased "
            "edge; fast, what the preview's full result uses, about half the time")
        bar.addWidget(self.export_engine)
        self.progress = QtWidgets.QProgressBar()
        self.progress.setMaximumWidth(160)
        self.progress.setRange(0, 100)
        self.progress.setFormat("%p%")
        bar.addWidget(self.progress)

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

    def _views_changed(self, *_):
        # the views offered (and the default one) follow the display and Reinhard
        self._fill_views()
        self.displayChanged.emit()
