"""Pictures of the panel for the docs (``make screenshots``).

:func:`write_screenshots` opens the bundled room sample in the panel
offscreen, waits for the propagation and the 3D preview, and writes
``gui_panel.png`` (the whole panel at :data:`DOCK_SIZE`, what a usdview dock
or a laptop gives it), ``gui_probe.png`` (the probe with the partition and
the strokes) and ``gui_preview3d.png`` (the VPL point cloud).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..resources import sample_annotations

__all__ = ["write_screenshots", "SAMPLE", "DOCK_SIZE"]

SAMPLE = sample_annotations("room")
#: The size the panel is shown at: it must be usable there (tests/test_ui.py).
DOCK_SIZE = (900, 600)


def write_screenshots(folder, sample=SAMPLE, timeout: float = 120.0,
                      size=DOCK_SIZE) -> list[Path]:
    """Write the three PNGs into ``folder``; returns their paths."""
    from .panel import EnvyDepthPanel
    from .qt import QtCore, QtWidgets

    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    panel = EnvyDepthPanel(autosave_ms=10 ** 8)
    panel.resize(*size)
    panel.show()
    try:
        if not panel.open_path(str(sample), offer_recovery=False):
            raise RuntimeError(panel.last_error)
        t0 = time.perf_counter()
        while panel.preview3d_gen != panel.generations.latest or not panel.image_ready():
            app.processEvents(QtCore.QEventLoop.AllEvents, 20)
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError("the panel did not finish its preview")
        panel.select_layer(1)
        panel.view._cursor = panel.view.pos_at(0.62, 0.18)      # show the brush footprint
        panel.view.hovered.emit(0.62, 0.18)                      # and what the hover tells
        panel.preview3d.yaw, panel.preview3d.pitch = 0.9, 0.5
        app.processEvents()
        paths = [folder / "gui_panel.png", folder / "gui_probe.png", folder / "gui_preview3d.png"]
        for path, widget in zip(paths, (panel, panel.view, panel.preview3d)):
            if not widget.grab().save(str(path)):
                raise OSError(f"cannot write {path}")
        return paths
    finally:
        panel.shutdown()
        panel.close()            # a window left open would take later mouse events
        panel.deleteLater()


if __name__ == "__main__":   # pragma: no cover
    out = write_screenshots(sys.argv[1] if len(sys.argv) > 1 else "docs")
    print("wrote " + ", ".join(str(p) for p in out))
