"""*Propose layout...*: the panel fills its document from the probe.

Asks the camera height (the probe's height above the floor or ground), runs
:func:`envydepth_usd.propose.propose` on the probe and replaces the layers
in one undoable edit (:func:`.model.replace_layers`); the strokes it makes
are ordinary strokes. The ceiling's estimate goes to the status line.
"""

from __future__ import annotations

import warnings

from ..annotations import parse_annotations
from ..errors import EnvyDepthWarning, InputError
from ..propose import propose
from . import model as m
from .qt import QtGui, QtWidgets, Qt

__all__ = ["propose_layout", "DEFAULT_CAMERA_HEIGHT"]

#: The camera height the question offers first, metres (a tripod's).
DEFAULT_CAMERA_HEIGHT = 1.5


def propose_layout(panel, camera_height=None) -> bool:
    """Replace ``panel``'s layers by a proposal; False if there is no probe,
    the question was cancelled or the proposal failed (an error dialog)."""
    if panel.doc is None or panel.probe is None:
        panel.status.setText("open a probe first")
        return False
    if camera_height is None:
        camera_height = panel.ask_number(
            "Propose layout", "Camera height above the floor or ground (m):",
            DEFAULT_CAMERA_HEIGHT, 0.01, 1000.0)
        if camera_height is None:
            return False
    QtWidgets.QApplication.setOverrideCursor(QtGui.QCursor(Qt.WaitCursor))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", EnvyDepthWarning)
            prop = propose(panel.probe.radiance, camera_height)
    except InputError as e:
        panel.show_error(str(e))
        return False
    finally:
        QtWidgets.QApplication.restoreOverrideCursor()
    layers = parse_annotations(prop.document).layers
    if not panel.edit(m.replace_layers, layers, select=0):
        return False
    notes = [str(w.message) for w in caught if issubclass(w.category, EnvyDepthWarning)]
    panel.status.setText(f"proposed an {prop.scene} layout; " + "; ".join(notes) if notes
                         else f"proposed an {prop.scene} layout")
    return True
