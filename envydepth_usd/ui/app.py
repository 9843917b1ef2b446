"""``envydepth gui``: the panel as an application window.

:class:`MainWindow` adds the File and Edit menus around an
:class:`~.panel.EnvyDepthPanel` and asks before closing with unsaved
changes. :func:`run` is what the CLI calls.
"""

from __future__ import annotations

import sys
import time

from ..errors import InputError
from .panel import EnvyDepthPanel
from .qt import QtCore, QtGui, QtWidgets, QAction, Qt, exec_

__all__ = ["MainWindow", "run", "ready_line"]


class MainWindow(QtWidgets.QMainWindow):
    """The panel in a window with menus; closing asks about unsaved changes."""

    def __init__(self, panel: EnvyDepthPanel | None = None):
        super().__init__()
        self.panel = panel or EnvyDepthPanel()
        self.setCentralWidget(self.panel)
        self.resize(1400, 800)
        self.setWindowTitle("EnvyDepth")
        menu = self.menuBar().addMenu("&File")
        self.actions = {}

        def act(m, key, text, shortcut, fn):
            a = QAction(text, self)
            if shortcut:
                a.setShortcut(QtGui.QKeySequence(shortcut))
            a.triggered.connect(fn)
            m.addAction(a)
            self.actions[key] = a
            return a

        act(menu, "open", "&Open probe, annotations or stage…", QtGui.QKeySequence.Open,
            lambda: self.panel.open_path())
        act(menu, "save", "&Save annotations", QtGui.QKeySequence.Save, lambda: self.panel.save())
        act(menu, "save_as", "Save annotations &as…", QtGui.QKeySequence.SaveAs,
            lambda: self.panel.save(self.panel.ask_path("save")))
        act(menu, "export", "&Export stage…", "Ctrl+E", lambda: self.panel.export_stage())
        menu.addSeparator()
        act(menu, "quit", "&Quit", QtGui.QKeySequence.Quit, self.close)
        edit = self.menuBar().addMenu("&Edit")
        undo = self.panel.undo.createUndoAction(self, "&Undo")
        redo = self.panel.undo.createRedoAction(self, "&Redo")
        # the menu shows the keys: the actions own them here, the panel's
        # own shortcuts for them step aside (two for one key fire neither)
        undo.setShortcuts([QtGui.QKeySequence(sc.key()) for sc in self.panel.shortcuts["undo"]])
        redo.setShortcuts([QtGui.QKeySequence(sc.key()) for sc in self.panel.shortcuts["redo"]])
        for sc in self.panel.shortcuts["undo"] + self.panel.shortcuts["redo"]:
            sc.setEnabled(False)
        edit.addAction(undo)
        edit.addAction(redo)
        edit.addSeparator()
        act(edit, "propose", "&Propose layout…", None, lambda: self.panel.propose_layout())
        self.actions.update(undo=undo, redo=redo)
        self._key_menus()
        # The panel is the whole window here: its keys work wherever the
        # focus is. With the panel's own context they were dead after a menu
        # closed with Esc, which leaves the focus on the menu bar (keyboard
        # navigation) until a second Esc.
        self.panel.set_shortcut_context(Qt.WindowShortcut)

    def _key_menus(self):
        """Menus that list the panel's keys (the panel's shortcuts do the
        work, so they work in usdview's dock too; here they are shown)."""
        p = self.panel
        for title, items in (
                ("&Paint", (("Include", "include", lambda: p.set_tool("include")),
                            ("Exclude", "exclude", lambda: p.set_tool("exclude")),
                            ("Eraser", "erase", lambda: p.set_tool("erase")),
                            ("Smaller brush", "smaller", None), ("Larger brush", "larger", None))),
                ("&View", (("Partition on/off", "overlay", None), ("Fit the probe", "fit", None))),
                ("&Layer", (("Add layer", "add_layer", None), ("Next layer", "next_layer", None),
                            ("Previous layer", "prev_layer", None)))):
            menu = self.menuBar().addMenu(title)
            for text, key, fn in items:
                sc = p.shortcuts[key]
                a = QAction(f"{text}\t{sc.key().toString(QtGui.QKeySequence.NativeText)}", self)
                a.triggered.connect(fn or sc.activated.emit)
                menu.addAction(a)
                self.actions[key] = a

    def closeEvent(self, event):
        if self.panel.maybe_save():
            self.panel.shutdown()
            event.accept()
        else:
            event.ignore()


def ready_line(win: MainWindow) -> str:
    """What the window shows, in one line (``envydepth gui --quit-when-ready``)."""
    panel = win.panel
    if panel.doc is None:
        return f"gui ready: {win.windowTitle()} (no document)"
    layers = ", ".join(layer.name for layer in panel.doc.layers) or "none"
    points = 0 if panel.preview3d_gen == 0 else len(panel.preview3d.points)
    return (f"gui ready: {win.windowTitle()} | layers: {layers} | "
            f"3D preview: {points} points | {panel.status.text()}")


def _quit_when_ready(app, win: MainWindow, timeout: float, outcome: dict) -> None:
    # Polled from the event loop: the first tick proves the loop runs.
    t0 = time.monotonic()
    timer = QtCore.QTimer(win)

    def poll():
        panel = win.panel
        if panel.last_error:
            outcome["error"] = panel.last_error
            app.exit(1)
        elif panel.shows_latest():
            outcome["line"] = ready_line(win)
            win.close()
            app.exit(0)
        elif time.monotonic() - t0 > timeout:
            outcome["error"] = f"the window did not show its first preview within {timeout:g} s"
            app.exit(1)
        else:
            return
        timer.stop()

    timer.timeout.connect(poll)
    timer.start(20)


def run(path=None, argv=None, on_start=None, quit_when_ready: float | None = None) -> int:
    """Start the application, opening ``path`` if given; returns the exit code.

    Parameters
    ----------
    on_start : callable, optional
        ``on_start(window)`` is called once the window is shown (tests use it
        to close the window again).
    quit_when_ready : float, optional
        Do not wait for the user: once the event loop runs and the window
        shows ``path`` with its first propagation and 3D preview, print
        :func:`ready_line` and return 0; return 1 (the reason on stderr) on a
        propagation error or after this many seconds. A check that the GUI
        works where it is installed (offscreen too).

    Raises
    ------
    InputError
        With ``quit_when_ready``, when ``path`` cannot be opened.
    """
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(argv or sys.argv[:1])
    win = MainWindow()
    win.show()
    outcome: dict = {}
    try:
        if path:
            # a check neither offers nor touches recovery files (a modal question)
            opened = win.panel.open_path(str(path), offer_recovery=quit_when_ready is None)
            if not opened and quit_when_ready is not None:
                # the panel's message already names the file
                raise InputError(win.panel.last_error or f"{path}: cannot be opened")
        if on_start is not None:
            on_start(win)
        if quit_when_ready is not None:
            _quit_when_ready(app, win, quit_when_ready, outcome)
        code = exec_(app)
    finally:
        win.panel.shutdown()           # threads must not outlive the window
    if "line" in outcome:
        print(outcome["line"])
    if "error" in outcome:
        sys.stderr.write(f"error: envydepth gui: {outcome['error']}\n")
    return code
