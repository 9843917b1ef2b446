"""``envydepth gui``: the panel as an application window.

:class:`MainWindow` adds the File and Edit menus around an
:class:`~.panel.EnvyDepthPanel` and asks before closing with unsaved
changes. :func:`run` is what the CLI calls.
"""

from __future__ import annotations

import sys

from .panel import EnvyDepthPanel
from .qt import QtGui, QtWidgets, QAction, Qt, exec_

__all__ = ["MainWindow", "run"]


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
        edit.addAction(undo)
        edit.addAction(redo)
        # The panel is the whole window here: its keys work wherever the
        # focus is. With the panel's own context they were dead after a menu
        # closed with Esc, which leaves the focus on the menu bar (keyboard
        # navigation) until a second Esc.
        self.panel.set_shortcut_context(Qt.WindowShortcut)

    def closeEvent(self, event):
        if self.panel.maybe_save():
            self.panel.shutdown()
            event.accept()
        else:
            event.ignore()


def run(path=None, argv=None, on_start=None) -> int:
    """Start the application, opening ``path`` if given; returns the exit code.

    ``on_start(window)``, if given, is called once the window is shown (tests
    use it to close the window again).
    """
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(argv or sys.argv[:1])
    win = MainWindow()
    win.show()
    if path:
        win.panel.open_path(str(path))
    if on_start is not None:
        on_start(win)
    try:
        return exec_(app)
    finally:
        win.panel.shutdown()           # threads must not outlive the window
