"""The panel inside usdview: one annotator per usdview window.

:class:`UsdviewAnnotator` needs only what usdview's ``UsdviewApi`` offers
(``stage``, ``selectedPrims``, ``qMainWindow``, ``PrintStatus`` and
``dataModel.signalStageReplaced``). *Annotate Dome Light…* finds the dome
(:func:`envydepth_usd.usd.dome.find_dome_light`), resolves its texture
through the stage's resolver, and opens the panel in a dock on usdview's
main window: on the output stage written for this stage before (so the
strokes continue), else on the texture. *Write to stage* exports the output
stage beside the open stage (``<stem>_envydepth.usdc``, the writer of
``envydepth extract``) and adds it to the open stage as a new sublayer or
through the session layer (:func:`~envydepth_usd.usd.dome.author_reconstruction`);
usdview's data model sees the layer change and Hydra redraws. When usdview
opens another stage the annotator follows it (the dock rebinds to the new
stage's dome; unsaved strokes are asked about first).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from envydepth_usd import usd                                  # registers the schema
from envydepth_usd.errors import InputError
from envydepth_usd.ui.panel import EnvyDepthPanel
from envydepth_usd.ui.qt import QtWidgets, Qt
from envydepth_usd.usd import dome as dome_mod

__all__ = ["UsdviewAnnotator", "TARGET_LABELS"]

TARGET_LABELS = {"sublayer": "a new sublayer of the stage", "session": "the session layer"}


class UsdviewAnnotator:
    """See the module docstring. ``api`` is usdview's ``UsdviewApi``."""

    def __init__(self, api):
        self.api = api
        self.dock = None
        self.panel: EnvyDepthPanel | None = None
        self.dome_path = None
        self.texture: Path | None = None
        self.last_message = ""
        self.last_overlay: Path | None = None
        self._messages = []
        api.dataModel.signalStageReplaced.connect(self.on_stage_replaced)

    # ------------------------------------------------------------- helpers
    @property
    def stage(self):
        return self.api.stage

    def message(self, text: str, dialog: bool = True) -> None:
        """Status line, and a non-blocking dialog on usdview's window."""
        self.last_message = text
        if hasattr(self.api, "PrintStatus"):
            self.api.PrintStatus(text)
        if dialog:
            box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Information, "EnvyDepth", text,
                                        QtWidgets.QMessageBox.Ok, self.api.qMainWindow)
            box.setAttribute(Qt.WA_DeleteOnClose)
            box.open()
            self._messages = [b for b in self._messages if b.isVisible()] + [box]

    def output_path(self) -> Path:
        """Where the output stage for the open stage goes."""
        root = self.stage.GetRootLayer()
        if root.anonymous or not root.realPath:
            return Path(tempfile.gettempdir()) / "envydepth_usdview_envydepth.usdc"
        p = Path(root.realPath)
        return p.with_name(p.stem + "_envydepth.usdc")

    def target(self) -> str:
        return self.target_box.currentData() if self.panel is not None else "sublayer"

    def _ensure_dock(self):
        if self.dock is not None:
            return
        win = self.api.qMainWindow
        self.dock = QtWidgets.QDockWidget("EnvyDepth", win)
        self.dock.setObjectName("EnvyDepthDock")
        body = QtWidgets.QWidget()
        lay = QtWidgets.QVBoxLayout(body)
        bar = QtWidgets.QHBoxLayout()
        bar.addWidget(QtWidgets.QLabel("Write into"))
        self.target_box = QtWidgets.QComboBox()
        for key, label in TARGET_LABELS.items():
            self.target_box.addItem(label, key)
        bar.addWidget(self.target_box)
        self.write_button = QtWidgets.QPushButton("Write to stage")
        self.write_button.clicked.connect(self.write)
        bar.addWidget(self.write_button)
        bar.addStretch(1)
        lay.addLayout(bar)
        self.panel = EnvyDepthPanel()
        self.panel.exported.connect(self._on_exported)
        lay.addWidget(self.panel, 1)
        self.dock.setWidget(body)
        win.addDockWidget(Qt.RightDockWidgetArea, self.dock)

    # ------------------------------------------------------------ commands
    def annotate(self) -> bool:
        """*Annotate Dome Light…*: bind to the dome and show the panel."""
        if self.stage is None:
            self.message("Open a stage first: EnvyDepth annotates its DomeLight's texture.")
            return False
        dome = dome_mod.find_dome_light(self.stage, self.api.selectedPrims)
        if dome is None:
            self.message("This stage has no DomeLight. Add one with a lat-long HDR texture "
                         "(inputs:texture:file), or open the probe with `envydepth gui`.")
            return False
        try:
            texture = dome_mod.dome_texture_path(dome)
        except InputError as e:
            self.message(str(e))
            return False
        self._ensure_dock()
        self.dock.show()
        self.dome_path = dome.GetPath()
        self.dock.setWindowTitle(f"EnvyDepth — {dome.GetPath()}")
        if self.texture == texture and self.panel.doc is not None:
            return True
        self.texture = texture
        previous = self.output_path()
        opened = False
        if previous.is_file():
            try:
                ann = usd.read_stage(previous).annotations
                if ann.probe_path().resolve() == texture.resolve():
                    opened = self.panel.open_path(str(previous))
            except InputError as e:
                self.message(f"the earlier output stage cannot be continued ({e}); "
                             "starting from the texture", dialog=False)
                opened = False
        if not opened:
            opened = self.panel.open_path(str(texture))
        return opened

    def write(self):
        """*Write to stage*: export, then add the result to the open stage."""
        if self.panel is None or self.stage is None:
            return None
        return self.panel.export_stage(self.output_path())

    def _on_exported(self, path: str) -> None:
        if self.stage is None:
            return
        dome = self.stage.GetPrimAtPath(self.dome_path) if self.dome_path else None
        try:
            self.last_overlay = dome_mod.author_reconstruction(
                self.stage, Path(path), dome if dome else None, self.target())
        except InputError as e:
            self.message(f"cannot add the reconstruction to the stage: {e}")
            return
        where = TARGET_LABELS[self.target()]
        warning = dome_mod.storm_light_warning(dome_mod.light_count(self.stage))
        self.message(f"EnvyDepth: {path} added to the stage as {where}."
                     + (f"\n\n{warning}" if warning else ""), dialog=bool(warning))

    def explain_light_limit(self) -> str:
        n = dome_mod.light_count(self.stage) if self.stage is not None else 0
        text = dome_mod.storm_light_warning(n) or (
            f"The stage has {n} lights; Storm shades up to {dome_mod.storm_light_limit()} "
            "(HDST_MAX_LIGHTS). An EnvyDepth reconstruction adds up to 16 SphereLights per "
            "layer: start usdview with HDST_MAX_LIGHTS raised (`envydepth usdview` does), set "
            "the lightRepresentation variant to 'none' on layers you need not see lit, or use "
            "a renderer without the cap.")
        self.message(text)
        return text

    def on_stage_replaced(self, *args) -> None:
        """usdview opened another stage (or reopened this one): follow it."""
        self.dome_path = None
        if self.panel is None or not self.dock.isVisible():
            self.texture = None
            return
        if self.stage is None:
            return
        previous_texture = self.texture
        dome = dome_mod.find_dome_light(self.stage, ())
        try:
            texture = dome_mod.dome_texture_path(dome) if dome is not None else None
        except InputError:
            texture = None
        if texture is not None and texture == previous_texture:
            self.dome_path = dome.GetPath()         # same probe: keep the strokes
            return
        self.texture = None
        if dome is None or texture is None:
            self.message("The new stage has no DomeLight with a texture; the panel keeps "
                         "the previous annotations.", dialog=False)
            return
        self.annotate()
