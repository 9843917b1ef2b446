"""The panel's dialogs: questions, file names and error messages.

:func:`ask` and :func:`ask_path` block until answered; :class:`ErrorDialogs`
shows non-blocking warnings. The panel calls them through its own methods
(``ask``, ``ask_path``, ``show_error``), which a host or a test may replace.
"""

from __future__ import annotations

from .qt import QtWidgets, Qt, exec_

__all__ = ["ask", "ask_path", "ask_number", "ErrorDialogs"]

_FILTERS = {
    "open": ("Open", "Probes, documents, stages (*.exr *.hdr *.tif *.tiff *.pfm "
                     "*.json *.usd *.usda *.usdc);;All files (*)"),
    "save": ("Save annotations", "Annotation document (*.json)"),
    "export": ("Export stage", "USD stage (*.usdc *.usda)"),
}


def ask(parent, kind: str, text: str) -> str:
    """Ask the user; ``kind`` is ``"save"`` (answers ``"save"``,
    ``"discard"``, ``"cancel"``) or ``"recover"`` (``"yes"``, ``"no"``)."""
    mb = QtWidgets.QMessageBox
    box = mb(parent)
    box.setWindowTitle("EnvyDepth")
    box.setText(text)
    if kind == "save":
        box.setStandardButtons(mb.Save | mb.Discard | mb.Cancel)
        r = mb.StandardButton(exec_(box))
        return {mb.Save: "save", mb.Discard: "discard"}.get(r, "cancel")
    box.setStandardButtons(mb.Yes | mb.No)
    return "yes" if exec_(box) == mb.Yes else "no"


def ask_path(parent, kind: str) -> str | None:
    """A file name from a dialog: ``kind`` is ``"open"``, ``"save"`` or
    ``"export"``; None when cancelled."""
    title, filters = _FILTERS[kind]
    dialog = (QtWidgets.QFileDialog.getOpenFileName if kind == "open"
              else QtWidgets.QFileDialog.getSaveFileName)
    p, _ = dialog(parent, title, "", filters)
    return p or None


def ask_number(parent, title: str, text: str, value: float, lo: float, hi: float,
               decimals: int = 2) -> float | None:
    """A number from a dialog, ``lo`` to ``hi``; None when cancelled."""
    x, ok = QtWidgets.QInputDialog.getDouble(parent, title, text, value, lo, hi, decimals)
    return float(x) if ok else None


class ErrorDialogs:
    """Non-blocking warning dialogs over ``parent``, each deleted when
    dismissed. A box is forgotten as it is dismissed, before Qt deletes it:
    a Python wrapper of a deleted box must never be touched again (every
    error after the first dismissed one raised ``RuntimeError: Internal C++
    object already deleted``)."""

    def __init__(self, parent):
        self.parent = parent
        self._open: list = []

    def show(self, message: str):
        box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Warning, "EnvyDepth", message,
                                    QtWidgets.QMessageBox.Ok, self.parent)
        box.setAttribute(Qt.WA_DeleteOnClose)
        box.finished.connect(lambda _result, b=box: self._forget(b))
        self._open.append(box)
        box.open()
        return box

    def open(self) -> list:
        """The dialogs not dismissed yet, oldest first."""
        return list(self._open)

    def _forget(self, box) -> None:
        self._open = [d for d in self._open if d is not box]
