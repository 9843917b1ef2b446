"""The panel's keyboard shortcuts (the menus of ``ui/app.py`` list them)."""

from __future__ import annotations

from . import model as m
from .qt import QShortcut, Qt, QtGui

__all__ = ["panel_shortcuts"]


def panel_shortcuts(panel) -> dict:
    """The :class:`~.panel.EnvyDepthPanel`'s shortcuts by name (undo and redo:
    lists, one a key sequence)."""
    # Context: the panel and its children (inside usdview its keys must
    # not take usdview's); MainWindow widens it to the whole window.
    def sc(key, fn):
        s = QShortcut(QtGui.QKeySequence(key), panel)
        s.setContext(Qt.WidgetWithChildrenShortcut)
        s.activated.connect(fn)
        return s

    def keys(standard, *always):
        # the platform's bindings lack Ctrl+Y for redo on X11 (its
        # scheme has only Ctrl+Shift+Z): the keys the README promises
        # are always there, then the platform's, each once
        out = {}
        for k in [QtGui.QKeySequence(a) for a in always] + \
                list(QtGui.QKeySequence.keyBindings(standard)):
            out.setdefault(k.toString(), k)
        return list(out.values())
    return {
        "include": sc("I", lambda: panel.set_tool("include")),
        "exclude": sc("X", lambda: panel.set_tool("exclude")),
        "erase": sc("E", lambda: panel.set_tool("erase")),
        "smaller": sc("[", lambda: panel.brush.setValue(panel.brush.value() / 1.25)),
        "larger": sc("]", lambda: panel.brush.setValue(panel.brush.value() * 1.25)),
        "overlay": sc("O", lambda: panel.toolbar.overlay_box.toggle()),
        "fit": sc("F", panel.view.reset_view),
        "undo": [sc(k, panel.undo.undo) for k in keys(QtGui.QKeySequence.Undo, "Ctrl+Z")],
        "redo": [sc(k, panel.undo.redo)
                 for k in keys(QtGui.QKeySequence.Redo, "Ctrl+Shift+Z", "Ctrl+Y")],
        "add_layer": sc("Ctrl+L", lambda: panel.edit(m.add_layer, select="new")),
        "next_layer": sc("Alt+Down", lambda: panel.select_layer(panel.current_layer + 1)),
        "prev_layer": sc("Alt+Up", lambda: panel.select_layer(panel.current_layer - 1)),
    }
