"""The one place the package imports a Qt binding.

PySide6 first, PySide2 (what older usdview builds use) otherwise. Classes
that moved between modules from Qt 5 to Qt 6 (``QUndoStack``,
``QUndoCommand``, ``QAction``, ``QShortcut``) are re-exported under one name
so the rest of :mod:`envydepth_usd.ui` never checks the version.
"""

from __future__ import annotations

try:
    from PySide6 import QtCore, QtGui, QtWidgets
    from PySide6.QtGui import QAction, QShortcut, QUndoCommand, QUndoStack
    BINDING = "PySide6"
except ImportError:  # pragma: no cover - exercised only where usdview ships PySide2
    from PySide2 import QtCore, QtGui, QtWidgets
    from PySide2.QtWidgets import QAction, QShortcut, QUndoCommand, QUndoStack
    BINDING = "PySide2"

Signal = QtCore.Signal
Slot = QtCore.Slot
Qt = QtCore.Qt

__all__ = ["QtCore", "QtGui", "QtWidgets", "QAction", "QShortcut", "QUndoCommand",
           "QUndoStack", "Signal", "Slot", "Qt", "BINDING"]
