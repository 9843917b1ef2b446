"""The one place the package imports a Qt binding.

A binding already loaded in the process wins (inside usdview, the one
usdview itself uses: ``pxr.Usdviewq.qt`` picks PySide6 or PySide2); else
PySide6, else PySide2. Classes
that moved between modules from Qt 5 to Qt 6 (``QUndoStack``,
``QUndoCommand``, ``QAction``, ``QShortcut``) are re-exported under one name
so the rest of :mod:`envydepth_usd.ui` never checks the version.
"""

from __future__ import annotations

import contextlib
import sys

_prefer_pyside2 = "PySide2" in sys.modules and "PySide6" not in sys.modules

try:
    if _prefer_pyside2:
        raise ImportError("PySide2 is already loaded")
    from PySide6 import QtCore, QtGui, QtWidgets
    from PySide6.QtGui import QAction, QShortcut, QUndoCommand, QUndoStack
    BINDING = "PySide6"
except ImportError:  # pragma: no cover - exercised only where usdview ships PySide2
    from PySide2 import QtCore, QtGui, QtWidgets
    from PySide2.QtWidgets import QAction, QShortcut, QUndoCommand, QUndoStack
    BINDING = "PySide2"

@contextlib.contextmanager
def blocked(obj):
    """No signals from ``obj`` inside the block (model -> view updates must
    not echo back as edits)."""
    old = obj.blockSignals(True)
    try:
        yield obj
    finally:
        obj.blockSignals(old)


def exec_(obj):
    """``obj.exec()``; PySide2 spells it ``exec_``."""
    return (getattr(obj, "exec", None) or obj.exec_)()


Signal = QtCore.Signal
Slot = QtCore.Slot
Qt = QtCore.Qt

__all__ = ["QtCore", "QtGui", "QtWidgets", "QAction", "QShortcut", "QUndoCommand",
           "QUndoStack", "Signal", "Slot", "Qt", "BINDING", "exec_", "blocked"]
