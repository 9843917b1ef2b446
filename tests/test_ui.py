"""The panel driven through its real widgets: mouse drags, keys, buttons.

Probes are the synthetic box room (known surfaces: ``Room.render`` gives
each pixel's surface id), 256x128, so every check against "the floor" is
against the geometry the probe was rendered from.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from envydepth_usd import synthetic                                   # noqa: E402
from envydepth_usd.annotations import Primitive, Stroke, load_annotations  # noqa: E402
from envydepth_usd.strokes import rasterize_strokes                   # noqa: E402
from envydepth_usd.ui import files                                    # noqa: E402
from envydepth_usd.ui import model as m                               # noqa: E402
from envydepth_usd.ui.app import MainWindow                           # noqa: E402
from envydepth_usd.ui.panel import EnvyDepthPanel                     # noqa: E402
from envydepth_usd.ui.qt import QtCore, QtGui, QtWidgets, Qt          # noqa: E402
from envydepth_usd.ui.widgets import STATS_ROLE                       # noqa: E402

from ui_room import H, W, WAIT_MS                                  # noqa: E402

pytestmark = pytest.mark.usefixtures("recovery_dir")

WAIT_S = WAIT_MS / 1000


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture
def make_panel(qtbot):
    panels = []

    def make(path=None, answers=None):
        p = EnvyDepthPanel(preview_width=W, autosave_ms=100000)
        p.answers = dict(answers or {})
        p.asked = []
        p.ask = lambda kind, text: (p.asked.append((kind, text)), p.answers.get(kind, "cancel"))[1]
        qtbot.addWidget(p)
        p.resize(1100, 560)
        p.show()
        panels.append(p)
        if path is not None:
            assert p.open_path(str(path)), p.last_error
            wait_preview(qtbot, p)
        return p

    yield make
    for p in panels:
        p.shutdown()


def dismiss_errors(qtbot, panel):
    """Click OK on every open error dialog of the panel, as a user would,
    and let Qt delete them (they are deleted on close)."""
    boxes = [b for b in panel.findChildren(QtWidgets.QMessageBox) if b.isVisible()]
    for box in boxes:
        box.button(QtWidgets.QMessageBox.Ok).click()
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    qtbot.waitUntil(lambda: not panel.findChildren(QtWidgets.QMessageBox), timeout=WAIT_MS)
    return len(boxes)


def wait_preview(qtbot, panel, timeout=WAIT_MS):
    """Until the result of the latest request is on screen."""
    qtbot.waitUntil(lambda: panel.last_result is not None and panel.image_ready()
                    and panel.generations.applied > 0
                    and panel.generations.latest == panel.applied_generation(), timeout=timeout)


def drag(qtbot, view, uvs):
    """A real left-button drag through the (u, v) points (u may pass 1)."""
    pts = [view.pos_at(u, v).toPoint() for u, v in uvs]
    qtbot.mousePress(view, Qt.LeftButton, pos=pts[0])
    for p in pts[1:]:
        qtbot.mouseMove(view, pos=p)
    qtbot.mouseRelease(view, Qt.LeftButton, pos=pts[-1])


def line(u0, u1, v, n=12):
    return [(u, v) for u in np.linspace(u0, u1, n)]


def owner_full(panel):
    return panel.last_result.owner


# --------------------------------------------------------------- painting

def test_painting_include_and_exclude_selects_the_floor(qtbot, make_panel, room_probe):
    path, sid = room_probe
    p = make_panel(path)
    assert [l.name for l in p.doc.layers] == ["floor"]
    qtbot.keyClick(p.view, Qt.Key_I)
    assert p.view.tool == "include"
    drag(qtbot, p.view, line(0.05, 0.45, 0.82))
    drag(qtbot, p.view, line(0.55, 0.95, 0.82))
    qtbot.keyClick(p.view, Qt.Key_X)
    assert p.view.tool == "exclude"
    for v in (0.5, 0.62):             # the walls just above the floor
        drag(qtbot, p.view, line(0.02, 0.98, v, 20))
    wait_preview(qtbot, p)
    strokes = p.doc.layers[0].strokes
    assert [s.mode for s in strokes] == ["include", "include", "exclude", "exclude"]
    assert all(abs(s.radius_deg - 3.0) < 1e-9 for s in strokes)
    floor = p.last_result.owner == 0
    truth = sid == synthetic.FLOOR
    assert floor.shape == truth.shape
    assert iou(floor, truth) >= 0.9, iou(floor, truth)


def test_a_second_layer_selects_the_ceiling_and_the_partition_keeps_the_floor(
        qtbot, make_panel, room_probe):
    path, sid = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.05, 0.95, 0.85, 16))
    qtbot.keyClick(p.view, Qt.Key_X)
    drag(qtbot, p.view, line(0.02, 0.98, 0.55, 20))
    qtbot.keyClick(p.view, Qt.Key_I)
    qtbot.mouseClick(p.layers_panel.buttons["add"], Qt.LeftButton)
    assert len(p.doc.layers) == 2 and p.current_layer == 1
    p.layers_panel.fields["height"].setText("1.3")
    p.layers_panel.fields["height"].editingFinished.emit()
    drag(qtbot, p.view, line(0.05, 0.95, 0.12, 16))
    drag(qtbot, p.view, line(0.05, 0.95, 0.28, 16))       # toward its edge with the walls
    qtbot.keyClick(p.view, Qt.Key_X)
    drag(qtbot, p.view, line(0.02, 0.98, 0.45, 20))
    wait_preview(qtbot, p)
    owner = p.last_result.owner
    assert iou(owner == 1, sid == synthetic.CEILING) >= 0.8
    assert iou(owner == 0, sid == synthetic.FLOOR) >= 0.85
    assert p.doc.layers[1].primitive == Primitive("horizontal_plane", {"height": 1.3})


def test_undo_and_redo_with_the_keyboard(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.4, 0.85))
    wait_preview(qtbot, p)
    painted = int((p.last_result.owner == 0).sum())
    assert painted > 500
    qtbot.keyClick(p.view, Qt.Key_Z, Qt.ControlModifier)
    wait_preview(qtbot, p)
    assert p.doc.layers[0].strokes == ()
    assert (p.last_result.owner == 0).sum() == 0
    qtbot.keyClick(p.view, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    wait_preview(qtbot, p)
    assert len(p.doc.layers[0].strokes) == 1
    assert int((p.last_result.owner == 0).sum()) == painted


def test_ctrl_y_redoes_with_the_x11_key_bindings(qtbot, make_panel, room_probe, monkeypatch):
    # X11's key scheme binds redo to Ctrl+Shift+Z only; Ctrl+Y (promised by
    # the README) must work there too
    x11 = {QtGui.QKeySequence.Redo: ["Ctrl+Shift+Z"], QtGui.QKeySequence.Undo: ["Ctrl+Z"]}
    monkeypatch.setattr(QtGui.QKeySequence, "keyBindings", staticmethod(
        lambda key: [QtGui.QKeySequence(k) for k in x11.get(key, [])]))
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.4, 0.85))
    qtbot.keyClick(p.view, Qt.Key_Z, Qt.ControlModifier)
    assert p.doc.layers[0].strokes == ()
    qtbot.keyClick(p.view, Qt.Key_Y, Qt.ControlModifier)
    assert len(p.doc.layers[0].strokes) == 1
    qtbot.keyClick(p.view, Qt.Key_Z, Qt.ControlModifier)
    qtbot.keyClick(p.view, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    assert len(p.doc.layers[0].strokes) == 1


def test_a_press_in_the_margin_paints_nothing(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    view = p.view
    view.resize(600, 500)                       # 2:1 image 600x300, grey margins above and below
    top, bottom = view.pos_at(0.5, 0.0), view.pos_at(0.5, 1.0)
    assert top.y() > 40 and view.height() - bottom.y() > 40
    for y in (top.y() / 2, (bottom.y() + view.height()) / 2):
        pos = QtCore.QPoint(300, int(y))
        qtbot.mousePress(view, Qt.LeftButton, pos=pos)
        qtbot.mouseMove(view, pos=pos + QtCore.QPoint(30, 0))
        qtbot.mouseRelease(view, Qt.LeftButton, pos=pos + QtCore.QPoint(30, 0))
    qtbot.keyClick(view, Qt.Key_E)
    qtbot.mouseClick(view, Qt.LeftButton, pos=QtCore.QPoint(300, int(top.y() / 2)))
    assert p.doc.layers[0].strokes == () and not p.is_dirty() and p.undo.count() == 0
    # just inside the image it paints (at the pole row)
    qtbot.keyClick(view, Qt.Key_I)
    drag(qtbot, view, [(0.4, 0.01), (0.45, 0.01)])
    (s,) = p.doc.layers[0].strokes
    assert s.points[0][1] == pytest.approx(0.01, abs=2e-3)


def test_eraser_removes_the_stroke_under_the_cursor(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.3, 0.85))
    drag(qtbot, p.view, line(0.6, 0.8, 0.85))
    qtbot.keyClick(p.view, Qt.Key_E)
    qtbot.mouseClick(p.view, Qt.LeftButton, pos=p.view.pos_at(0.7, 0.85).toPoint())
    strokes = p.doc.layers[0].strokes
    assert len(strokes) == 1 and strokes[0].points[0][0] < 0.2
    qtbot.mouseClick(p.view, Qt.LeftButton, pos=p.view.pos_at(0.5, 0.2).toPoint())
    assert len(p.doc.layers[0].strokes) == 1          # nothing there: nothing erased
    p.undo.undo()
    assert len(p.doc.layers[0].strokes) == 2


def test_a_stroke_across_the_seam_is_one_stroke_on_both_edges(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    # The view repeats the image: drag from u = 0.93 on through u = 1.07.
    drag(qtbot, p.view, line(0.93, 1.07, 0.8, 8))
    (s,) = p.doc.layers[0].strokes
    us = np.array([pt[0] for pt in s.points])
    assert ((us >= 0) & (us < 1)).all()
    assert us[0] > 0.9 and us[-1] < 0.1
    seeds = rasterize_strokes([s], H, W)
    cols = np.nonzero((seeds > 0).any(axis=0))[0]
    assert cols.min() == 0 and cols.max() == W - 1
    assert not (seeds[:, W // 4: 3 * W // 4] > 0).any()     # not the long way round
    wait_preview(qtbot, p)
    sel = p.last_result.owner == 0
    assert sel[:, :8].any() and sel[:, -8:].any()


def test_brush_size_keys_and_the_footprint_widens_at_the_poles(qtbot, make_panel, room_probe):
    from envydepth_usd.ui.geometry import footprint_outline
    path, _ = room_probe
    p = make_panel(path)
    before = p.view._image
    p.toolbar.exposure.setValue(2.0)               # tone mapped off the UI thread
    qtbot.waitUntil(p.image_ready, timeout=WAIT_MS)
    assert p.view._image is not before
    def mean(img):
        return np.frombuffer(img.constBits(), np.uint8, img.sizeInBytes()).mean()

    assert mean(p.view._image) > mean(before) + 10
    qtbot.keyClick(p.view, Qt.Key_BracketRight)
    assert p.brush.value() == pytest.approx(3.75)
    qtbot.keyClick(p.view, Qt.Key_BracketLeft)
    assert p.view.radius_deg == pytest.approx(3.0)
    def width(v):
        return np.ptp(footprint_outline(0.5, v, 10.0)[:, 0])

    assert width(0.5) == pytest.approx(20 / 360, rel=0.02)      # 2 r at the equator
    assert width(0.15) > 1.5 * width(0.5)                         # 1/cos(lat) wider
    assert width(0.02) == pytest.approx(1.0)                      # holds the pole


# ----------------------------------------------------------------- layers

def test_layer_add_rename_reorder_remove(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    lp = p.layers_panel
    qtbot.mouseClick(lp.buttons["add"], Qt.LeftButton)
    qtbot.mouseClick(lp.buttons["add"], Qt.LeftButton)
    assert [l.name for l in p.doc.layers] == ["floor", "layer", "layer_2"]
    assert len({l.colour for l in p.doc.layers}) == 3
    lp.list.item(1).setText("ceiling")                   # what an in-place edit commits
    assert [l.name for l in p.doc.layers] == ["floor", "ceiling", "layer_2"]
    lp.list.item(2).setText("ceiling")                   # duplicate: refused, says why
    assert [l.name for l in p.doc.layers] == ["floor", "ceiling", "layer_2"]
    assert "duplicate layer name 'ceiling'" in p.last_error
    assert dismiss_errors(qtbot, p) == 1
    p.last_error = ""
    lp.list.item(2).setText("floor")                     # after a dismissed dialog: the same
    assert "duplicate layer name 'floor'" in p.last_error
    assert [l.name for l in p.doc.layers] == ["floor", "ceiling", "layer_2"]
    assert [lp.list.item(i).text() for i in range(3)] == ["floor", "ceiling", "layer_2"]
    assert dismiss_errors(qtbot, p) == 1
    lp.list.setCurrentRow(1)
    qtbot.mouseClick(lp.buttons["down"], Qt.LeftButton)
    assert [l.name for l in p.doc.layers] == ["floor", "layer_2", "ceiling"]
    assert p.current_layer == 2
    qtbot.mouseClick(lp.buttons["remove"], Qt.LeftButton)
    assert [l.name for l in p.doc.layers] == ["floor", "layer_2"]
    for _ in range(3):                                   # remove, move, rename
        p.undo.undo()
    assert [l.name for l in p.doc.layers] == ["floor", "layer", "layer_2"]


def test_parameters_are_validated_as_you_type(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    lp = p.layers_panel
    height = lp.fields["height"]
    height.selectAll()
    qtbot.keyClicks(height, "0")
    assert "must not be zero" in lp.error.text() and "height" in lp.error.text()
    assert "background" in height.styleSheet()
    qtbot.keyClick(height, Qt.Key_Return)
    assert p.doc.layers[0].primitive.params["height"] == -1.5      # not applied
    height.selectAll()
    qtbot.keyClicks(height, "abc")
    assert "expected a number" in lp.error.text() and "'abc'" in lp.error.text()
    height.selectAll()
    qtbot.keyClicks(height, "-2.25")
    assert lp.error.text() == "" and height.styleSheet() == ""
    qtbot.keyClick(height, Qt.Key_Return)
    assert p.doc.layers[0].primitive.params["height"] == -2.25
    # extrusion: the reference is chosen from the earlier horizontal planes
    qtbot.mouseClick(lp.buttons["add"], Qt.LeftButton)
    qtbot.mouseClick(lp.buttons["add"], Qt.LeftButton)
    lp.type_box.setCurrentText("vertical_plane")          # layer_2: not a candidate
    lp.fields["distance"].setText("2")
    lp.type_box.activated.emit(lp.type_box.currentIndex())
    assert p.doc.layers[2].primitive.type == "vertical_plane"
    lp.list.setCurrentRow(0)
    assert not lp.reference.isVisible()                   # a plane has no reference
    lp.list.setCurrentRow(2)
    lp.type_box.setCurrentText("extrusion")
    lp.type_box.activated.emit(lp.type_box.currentIndex())
    ref = lp.reference
    assert [ref.itemText(i) for i in range(ref.count())] == ["floor", "layer"]
    assert p.doc.layers[2].primitive == Primitive("extrusion", {"reference": "floor"})
    ref.setCurrentIndex(1)
    ref.activated.emit(1)
    assert p.doc.layers[2].primitive == Primitive("extrusion", {"reference": "layer"})
    # the first layer has no earlier plane: the message says what to do
    lp.list.setCurrentRow(0)
    lp.type_box.setCurrentText("extrusion")
    lp.type_box.activated.emit(lp.type_box.currentIndex())
    assert ref.count() == 0
    assert "reference: required by extrusion: choose the horizontal plane" in lp.error.text()
    assert p.doc.layers[0].primitive.type == "horizontal_plane"   # not applied
    # removing a referenced layer says who stands on it, in the panel's words
    lp.list.setCurrentRow(1)
    qtbot.mouseClick(lp.buttons["remove"], Qt.LeftButton)
    assert p.last_error.startswith("Layer 'layer': used by 'layer_2' (the extrusion's "
                                   "reference)"), p.last_error
    dismiss_errors(qtbot, p)
    assert len(p.doc.layers) == 3
    ref.setCurrentIndex(0)
    lp.list.setCurrentRow(2)
    ref.setCurrentIndex(0)
    ref.activated.emit(0)
    assert p.doc.layers[2].primitive.params["reference"] == "floor"
    lp.list.setCurrentRow(0)
    lp.list.item(0).setText("ground")                     # the extrusion follows the rename
    assert p.doc.layers[2].primitive.params["reference"] == "ground"


# ------------------------------------------------------------------ files

def test_save_and_reopen_the_annotation_document(qtbot, make_panel, room_probe, tmp_path):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.4, 0.85))
    qtbot.keyClick(p.view, Qt.Key_X)
    drag(qtbot, p.view, line(0.1, 0.4, 0.5))
    assert p.is_dirty()
    doc_path = tmp_path / "sub" / "room.json"
    doc_path.parent.mkdir()
    assert p.save(doc_path)
    assert not p.is_dirty()
    saved = json.loads(doc_path.read_text())
    assert not saved["probe"].startswith("/")              # relative to the document
    assert (doc_path.parent / saved["probe"]).resolve() == path.resolve()
    ann = load_annotations(doc_path)
    assert ann.layers[0].strokes == p.doc.layers[0].strokes
    wait_preview(qtbot, p)
    q = make_panel(doc_path)
    assert q.doc.layers[0].to_layer() == p.doc.layers[0].to_layer()
    assert not q.is_dirty()
    np.testing.assert_array_equal(q.last_result.owner, p.last_result.owner)


def test_export_a_stage_and_continue_from_it(qtbot, make_panel, room_probe, tmp_path):
    path, sid = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.05, 0.95, 0.85, 16))
    stage = tmp_path / "out" / "room.usda"
    stage.parent.mkdir()
    with qtbot.waitSignal(p.exported, timeout=WAIT_MS) as sig:
        assert p.export_stage(stage) is not None
    assert sig.args == [str(stage)]
    assert stage.is_file() and len(list(stage.parent.glob("room_residual.*.exr"))) == 1
    assert "VPLs" in p.status.text()
    from envydepth_usd import usd
    contents = usd.read_stage(stage)
    assert len(contents.layers["floor"]) > 1000
    ys = contents.layers["floor"].positions[:, 1]
    np.testing.assert_allclose(ys, -1.5, atol=1e-5)
    q = make_panel(stage)
    assert q.doc.stage_path == stage.resolve()
    assert q.doc.layers[0].strokes == p.doc.layers[0].strokes
    drag(qtbot, q.view, line(0.2, 0.3, 0.9))              # continue editing
    assert len(q.doc.layers[0].strokes) == len(p.doc.layers[0].strokes) + 1


def test_export_with_the_fast_selection_engine(qtbot, make_panel, room_probe, tmp_path):
    # The export's engine box starts at the default (fine); set to fast,
    # what is written is extract(..., engine="fast"), which on this
    # sub-sampled probe selects differently from "fine".
    import warnings

    from envydepth_usd import usd
    from envydepth_usd.errors import EnvyDepthWarning
    from envydepth_usd.pipeline import extract
    from envydepth_usd.ui.engine import WARNINGS_LOCK
    path, _ = room_probe
    p = make_panel(path)
    box = p.findChild(QtWidgets.QComboBox, "exportSelection")
    assert [box.itemText(i) for i in range(box.count())] == ["fast", "fine"]
    assert box.currentText() == "fine"
    drag(qtbot, p.view, line(0.05, 0.95, 0.85, 16))
    box.setCurrentText("fast")
    stage = tmp_path / "room.usda"
    with qtbot.waitSignal(p.exported, timeout=WAIT_MS):
        worker = p.export_stage(stage)
        assert worker is not None and worker.engine == "fast"
    p.save(tmp_path / "room.json")
    ann = load_annotations(tmp_path / "room.json")
    got = usd.read_stage(stage).layers["floor"].positions
    # (one rough stroke: part of it misses the floor; the panel's workers
    # record warnings too, so the filters are changed under their lock)
    with WARNINGS_LOCK, warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        recon = {e: extract(ann, engine=e) for e in ("fast", "fine")}
    want = [lr for lr in recon["fast"].layers if lr.name == "floor"][0]
    other = [lr for lr in recon["fine"].layers if lr.name == "floor"][0]
    assert len(got) == int(want.local.sum())
    assert (want.selection != other.selection).any()        # the box mattered


def test_export_failure_is_a_dialog_and_the_work_goes_on(qtbot, make_panel, room_probe, tmp_path):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.4, 0.85))
    with qtbot.waitSignal(p.exportFailed, timeout=WAIT_MS):
        assert p.export_stage(tmp_path / "room.obj") is not None
    assert "export failed" in p.last_error and "room.obj" in p.last_error
    assert dismiss_errors(qtbot, p) == 1
    blocker = tmp_path / "folder.usda"
    blocker.mkdir()
    # the second failure, after the first dialog was dismissed, is reported too
    with qtbot.waitSignal(p.exportFailed, timeout=WAIT_MS):
        assert p.export_stage(blocker) is not None
    assert "export failed" in p.last_error and "folder.usda" in p.last_error
    assert len(p.open_dialogs()) == 1
    assert len(p.doc.layers[0].strokes) == 1 and p.is_dirty()


def test_bad_files_give_a_dialog_and_keep_the_document(qtbot, make_panel, room_probe, tmp_path):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.4, 0.85))
    before = p.doc
    p.answers["save"] = "discard"
    assert not p.open_path(str(tmp_path / "missing.exr"))
    assert "missing.exr" in p.last_error and "not found" in p.last_error
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "envydepth-annotations", "version": 1, "probe": "x.exr", '
                   '"layers": [{"name": "a", "primitive": {"type": "horizontal_plane", "height": 0}}]}')
    assert not p.open_path(str(bad))
    assert "layers[0].primitive.height" in p.last_error and "must not be zero" in p.last_error
    assert p.doc is before and len(p.doc.layers[0].strokes) == 1


def test_recovery_file_after_a_crash(qtbot, make_panel, room_probe, recovery_dir):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.4, 0.85))
    drag(qtbot, p.view, line(0.5, 0.7, 0.88))
    rec = p.autosave()
    assert rec is not None and rec.parent == recovery_dir and rec.is_file()
    strokes = p.doc.layers[0].strokes
    # "crash": the panel goes away without saving or asking
    p.shutdown()
    q = make_panel(answers={"recover": "yes"})
    assert q.open_path(str(path))
    assert q.asked and q.asked[0][0] == "recover"
    assert q.doc.layers[0].strokes == strokes
    assert q.is_dirty()
    # declining removes it
    r = make_panel(answers={"recover": "no", "save": "discard"})
    assert r.open_path(str(path))
    assert r.doc.layers[0].strokes == ()
    assert files.find_recovery(path) is None


def test_recovery_never_offers_a_state_the_user_undid(qtbot, make_panel, room_probe, tmp_path,
                                                     recovery_dir):
    # erase a stroke, wait for the autosave, undo back to the saved state:
    # nothing to recover; redo: the erased state is recovered
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.3, 0.85))
    drag(qtbot, p.view, line(0.6, 0.8, 0.85))
    doc_path = tmp_path / "room.json"
    assert p.save(doc_path)
    saved = p.doc.layers[0].strokes
    q = make_panel(doc_path)
    q.autosave_timer.setInterval(50)
    qtbot.keyClick(q.view, Qt.Key_E)
    qtbot.mouseClick(q.view, Qt.LeftButton, pos=q.view.pos_at(0.7, 0.85).toPoint())
    assert len(q.doc.layers[0].strokes) == 1
    rec = files.recovery_path(doc_path)
    qtbot.waitUntil(rec.is_file, timeout=WAIT_MS)                  # the autosave
    qtbot.keyClick(q.view, Qt.Key_Z, Qt.ControlModifier)
    assert q.doc.layers[0].strokes == saved and not q.is_dirty()
    assert not rec.exists()                                       # at once, not at the next tick
    r = make_panel(doc_path, answers={"recover": "yes"})
    assert r.asked == [] and r.doc.layers[0].strokes == saved and not r.is_dirty()
    # the autosave follows a redo too (keys go to the active window)
    q.activateWindow()
    qtbot.waitUntil(q.isActiveWindow, timeout=WAIT_MS)
    qtbot.keyClick(q.view, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    assert len(q.doc.layers[0].strokes) == 1
    qtbot.waitUntil(rec.is_file, timeout=WAIT_MS)
    erased = q.doc.layers[0].strokes
    q.shutdown()                                                  # "crash"
    s = make_panel(doc_path, answers={"recover": "yes"})
    assert [k for k, _ in s.asked] == ["recover"]
    assert s.doc.layers[0].strokes == erased and s.is_dirty()


def test_a_recovery_file_like_the_saved_document_is_not_offered(qtbot, make_panel, room_probe,
                                                              tmp_path):
    # e.g. left by a crash between the undo and the autosave's removal
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.1, 0.3, 0.85))
    doc_path = tmp_path / "room.json"
    assert p.save(doc_path)
    rec = files.write_recovery(p.doc)
    q = make_panel(doc_path, answers={"recover": "yes"})
    assert q.asked == [] and not q.is_dirty() and not rec.exists()


def test_error_dialogs_go_on_after_one_is_dismissed(qtbot, room_probe, tmp_path, monkeypatch):
    # Save As x.txt -> OK -> Save As y.txt: the second error is a dialog too
    path, _ = room_probe
    win = MainWindow(EnvyDepthPanel(preview_width=W, autosave_ms=100000))
    qtbot.addWidget(win)
    win.show()
    p = win.panel
    assert p.open_path(str(path))
    names = iter([str(tmp_path / "x.txt"), str(tmp_path / "y.txt")])
    monkeypatch.setattr(QtWidgets.QFileDialog, "getSaveFileName",
                        staticmethod(lambda *a, **k: (next(names), "")))
    win.actions["save_as"].trigger()
    assert "x.txt" in p.last_error and "saved as .json" in p.last_error
    assert dismiss_errors(qtbot, p) == 1
    win.actions["save_as"].trigger()
    assert "y.txt" in p.last_error
    (box,) = p.open_dialogs()
    assert box.isVisible() and "y.txt" in box.text()
    assert dismiss_errors(qtbot, p) == 1 and p.open_dialogs() == []
    assert not list(tmp_path.glob("*.txt"))
    assert win.close()


@pytest.mark.parametrize("how", ["click", "alt"])
def test_keys_work_after_a_menu_is_closed_with_esc(qtbot, room_probe, how):
    # Esc closes the menu but leaves the menu bar in keyboard navigation,
    # with the focus: the panel's keys must still work there
    path, _ = room_probe
    win = MainWindow(EnvyDepthPanel(preview_width=W, autosave_ms=100000))
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(win.isActiveWindow, timeout=WAIT_MS)
    p = win.panel
    assert p.open_path(str(path))
    p.view.setFocus()
    bar = win.menuBar()
    if how == "click":
        qtbot.mouseClick(bar, Qt.LeftButton, pos=bar.actionGeometry(bar.actions()[0]).center())
    else:
        qtbot.keyClick(p.view, Qt.Key_F, Qt.AltModifier)
    app = QtWidgets.QApplication.instance()
    qtbot.waitUntil(lambda: app.activePopupWidget() is not None, timeout=WAIT_MS)
    qtbot.keyClick(app.activePopupWidget(), Qt.Key_Escape)
    qtbot.waitUntil(lambda: app.activePopupWidget() is None, timeout=WAIT_MS)
    focus = app.focusWidget()
    assert focus is bar                      # where Qt leaves it: the first Esc's state
    qtbot.keyClick(focus, Qt.Key_X)
    assert p.view.tool == "exclude"
    p.edit(m.add_stroke, 0, Stroke("include", 3.0, ((0.2, 0.85),)))
    qtbot.keyClick(app.focusWidget(), Qt.Key_Z, Qt.ControlModifier)
    assert p.doc.layers[0].strokes == ()
    assert win.close()


@pytest.mark.parametrize("kind, button, answer", [
    ("save", "Save", "save"), ("save", "Discard", "discard"), ("save", "Cancel", "cancel"),
    ("recover", "Yes", "yes"), ("recover", "No", "no")])
def test_the_real_questions_answer_with_their_buttons(qtbot, make_panel, kind, button, answer):
    from envydepth_usd.ui import dialogs
    p = make_panel()
    clicked = []

    def click():                       # the modal box, once it is up
        box = QtWidgets.QApplication.activeModalWidget()
        if not isinstance(box, QtWidgets.QMessageBox):
            QtCore.QTimer.singleShot(10, click)
            return
        clicked.append(box.text())
        box.button(getattr(QtWidgets.QMessageBox, button)).click()

    QtCore.QTimer.singleShot(0, click)
    assert dialogs.ask(p, kind, "Really?") == answer
    assert clicked == ["Really?"]


def test_ask_path_is_none_when_the_file_dialog_is_cancelled(make_panel, monkeypatch):
    p = make_panel()
    seen = []
    for name in ("getOpenFileName", "getSaveFileName"):
        monkeypatch.setattr(QtWidgets.QFileDialog, name, staticmethod(
            lambda parent, title, folder, filters, n=name: (seen.append((n, title)), ("", ""))[1]))
    assert [p.ask_path(k) for k in ("open", "save", "export")] == [None] * 3
    assert seen == [("getOpenFileName", "Open"), ("getSaveFileName", "Save annotations"),
                    ("getSaveFileName", "Export stage")]


def test_closing_with_unsaved_changes_asks(qtbot, room_probe):
    path, _ = room_probe
    win = MainWindow(EnvyDepthPanel(preview_width=W))
    qtbot.addWidget(win)
    p = win.panel
    asked = []
    p.ask = lambda kind, text: (asked.append(kind), "cancel")[1]
    assert p.open_path(str(path))
    p.edit(m.add_stroke, 0, Stroke("include", 3.0, ((0.2, 0.85),)))
    win.show()
    assert not win.close()                   # cancelled: still open, nothing lost
    assert asked == ["save"] and win.isVisible()
    p.ask = lambda kind, text: "discard"
    assert win.close()


# ---------------------------------------------------------- the 3D preview

def test_3d_preview_shows_the_floor_vpls_and_orbits(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.05, 0.95, 0.85, 16))
    qtbot.keyClick(p.view, Qt.Key_X)
    drag(qtbot, p.view, line(0.02, 0.98, 0.55, 20))
    qtbot.waitUntil(lambda: p.preview3d_gen == p.generations.latest, timeout=WAIT_MS)
    pts = p.preview3d.points
    assert len(pts) > 500
    np.testing.assert_allclose(pts[:, 1], -1.5, atol=1e-4)
    assert p.preview3d.outlines and p.preview3d.outlines[0].layer == 0
    yaw = p.preview3d.yaw
    qtbot.mousePress(p.preview3d, Qt.LeftButton, pos=QtCore.QPoint(50, 50))
    qtbot.mouseMove(p.preview3d, pos=QtCore.QPoint(90, 60))
    qtbot.mouseRelease(p.preview3d, Qt.LeftButton, pos=QtCore.QPoint(90, 60))
    assert p.preview3d.yaw == pytest.approx(yaw + 0.4)
    img = p.preview3d.grab().toImage()
    assert img.width() > 100


# ------------------------------------------------------------------ worker

def test_the_worker_discards_stale_results(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    gate, started = threading.Event(), threading.Event()
    held = []

    def hold(gen):
        if not held:
            held.append(gen)
            started.set()
            gate.wait(WAIT_S)

    p.worker.before_compute = hold
    discarded = p.generations.discarded
    p.edit(m.add_stroke, 0, Stroke("include", 3.0, ((0.1, 0.85), (0.3, 0.85))))
    assert started.wait(WAIT_S)                          # the worker holds the first request
    p.edit(m.add_stroke, 0, Stroke("exclude", 3.0, ((0.1, 0.85), (0.3, 0.85))))
    gate.set()
    wait_preview(qtbot, p)
    assert p.generations.discarded == discarded + 1
    # what is shown is the latest edit: the exclude stroke over the include one
    assert p.last_result is not None and (p.last_result.owner == 0).sum() == 0


def test_the_switch_interval_is_lowered_only_while_a_worker_computes(qtbot, make_panel,
                                                                     room_probe):
    # process-wide (inside usdview, the host's): restored once the work is done
    import sys

    from envydepth_usd.ui.worker import SWITCH_INTERVAL
    path, _ = room_probe
    found = sys.getswitchinterval()
    sys.setswitchinterval(0.004)
    try:
        p = make_panel(path)
        seen = []
        p.worker.before_compute = lambda gen: seen.append(sys.getswitchinterval())
        p.edit(m.add_stroke, 0, Stroke("include", 3.0, ((0.1, 0.85), (0.3, 0.85))))
        qtbot.waitUntil(lambda: p.preview3d_gen == p.generations.latest, timeout=WAIT_MS)
        assert seen == [SWITCH_INTERVAL]
        qtbot.waitUntil(lambda: sys.getswitchinterval() == 0.004, timeout=WAIT_MS)
        p.shutdown()
        assert sys.getswitchinterval() == 0.004
    finally:
        sys.setswitchinterval(found)


def test_switch_interval_blocks_nest_across_threads_and_respect_other_changes():
    import sys

    from envydepth_usd.ui.worker import SWITCH_INTERVAL, SwitchInterval
    found = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.004)
        si = SwitchInterval()
        inside = threading.Event()
        leave = threading.Event()

        def other():
            with si:
                inside.set()
                leave.wait(WAIT_S)

        t = threading.Thread(target=other)
        with si:
            t.start()
            assert inside.wait(WAIT_S)
            assert sys.getswitchinterval() == SWITCH_INTERVAL
        assert sys.getswitchinterval() == SWITCH_INTERVAL      # the thread's block still runs
        leave.set()
        t.join(10)
        assert sys.getswitchinterval() == 0.004
        with si:                                             # someone else's change stays
            sys.setswitchinterval(0.002)
        assert sys.getswitchinterval() == 0.002
        sys.setswitchinterval(0.0005)                        # already shorter: left alone
        with si:
            assert sys.getswitchinterval() == 0.0005
        assert sys.getswitchinterval() == 0.0005
    finally:
        sys.setswitchinterval(found)


# ------------------------------------------------------------ screenshots

def test_screenshots_show_the_partition_and_the_point_cloud(qtbot, tmp_path):
    from envydepth_usd.ui.qt import QtGui
    from envydepth_usd.ui.screenshots import write_screenshots

    paths = write_screenshots(tmp_path)
    assert [p.name for p in paths] == ["gui_panel.png", "gui_probe.png", "gui_preview3d.png"]
    probe = QtGui.QImage(str(paths[1]))
    cloud = QtGui.QImage(str(paths[2]))
    assert probe.width() > 400 and cloud.width() > 200

    def colours(img, step=7):
        return {img.pixelColor(x, y).rgb() for x in range(0, img.width(), step)
                for y in range(0, img.height(), step)}

    assert len(colours(probe)) > 20 and len(colours(cloud)) > 20


def test_envydepth_gui_opens_the_file_in_a_window(qtbot, room_probe, monkeypatch):
    from envydepth_usd.cli import main
    from envydepth_usd.ui import app as app_mod

    path, _ = room_probe
    seen = {}

    def on_start(win):
        seen["win"] = win

    def event_loop(app):
        # Stand-in for app.exec(): a nested exec() in a test process would end
        # pytest's own event handling; look at the window, close it.
        win = seen["win"]
        seen["title"] = win.windowTitle()
        seen["layers"] = [l.name for l in win.panel.doc.layers]
        assert win.close()
        return 0

    real_run = app_mod.run
    monkeypatch.setattr(app_mod, "exec_", event_loop)
    monkeypatch.setattr(app_mod, "run", lambda p: real_run(p, on_start=on_start))
    assert main(["gui", str(path)]) == 0
    assert seen["title"] == "EnvyDepth — room.exr" and seen["layers"] == ["floor"]
    assert not seen["win"].panel.worker.isRunning()          # run() stopped the threads
    assert main(["gui", str(path.parent / "nope.json")]) == 2


def test_zoom_keeps_the_point_under_the_cursor_and_pan_wraps(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    view = p.view
    anchor = QtCore.QPointF(300.0, 200.0)
    u, v = view.uv_at(anchor)
    view.zoom_at(anchor, 4.0)
    assert view.zoom == pytest.approx(4.0)
    u2, v2 = view.uv_at(anchor)
    assert (u2, v2) == pytest.approx((u, v), abs=1e-9)
    # a right-button drag pans by the drag
    a, b = QtCore.QPoint(400, 200), QtCore.QPoint(250, 200)
    before = view.uv_at(QtCore.QPointF(a))
    qtbot.mousePress(view, Qt.RightButton, pos=a)
    qtbot.mouseMove(view, pos=b)
    qtbot.mouseRelease(view, Qt.RightButton, pos=b)
    assert view.uv_at(QtCore.QPointF(b)) == pytest.approx(before, abs=1e-9)
    # painting at the zoomed view lands where the cursor is, modulo the seam
    drag(qtbot, view, [(u2 + 0.01, 0.8), (u2 + 0.02, 0.8)])
    (s,) = p.doc.layers[0].strokes
    assert s.points[0][0] == pytest.approx((u2 + 0.01) % 1.0, abs=2e-3)
    qtbot.keyClick(view, Qt.Key_F)
    assert view.zoom == 1.0


def test_recovery_after_a_real_crash_of_another_process(qtbot, make_panel, room_probe, recovery_dir):
    """The autosave timer writes the recovery file; the process dies with
    os._exit (no save, no close); the next panel offers the strokes back."""
    import os
    import subprocess
    import sys
    import textwrap

    path, _ = room_probe
    script = textwrap.dedent(f"""
        import os, time
        from envydepth_usd.annotations import Stroke
        from envydepth_usd.ui import files, model as m
        from envydepth_usd.ui.panel import EnvyDepthPanel
        from envydepth_usd.ui.qt import QtWidgets
        app = QtWidgets.QApplication([])
        p = EnvyDepthPanel(preview_width=256, autosave_ms=50)
        assert p.open_path({str(path)!r})
        p.edit(m.add_stroke, 0, Stroke("include", 2.5, ((0.2, 0.8), (0.3, 0.8))))
        t0 = time.time()
        while files.find_recovery({str(path)!r}) is None and time.time() - t0 < 600:
            app.processEvents()
            time.sleep(0.01)
        os._exit(3)                       # the crash: nothing saved, nothing closed
    """)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", ENVYDEPTH_RECOVERY_DIR=str(recovery_dir))
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 3, r.stderr
    q = make_panel(answers={"recover": "yes"})
    assert q.open_path(str(path))
    assert [k for k, _ in q.asked] == ["recover"]
    (s,) = q.doc.layers[0].strokes
    assert s == Stroke("include", 2.5, ((0.2, 0.8), (0.3, 0.8)))
    assert q.is_dirty()
    assert q.save(path.parent / "recovered.json")
    assert files.find_recovery(path) is None                # a save clears it


def _grab(view):
    img = view.grab().toImage().convertToFormat(QtGui.QImage.Format_RGB32)
    a = np.frombuffer(img.constBits(), np.uint8, count=img.sizeInBytes())
    return a.reshape(img.height(), img.bytesPerLine() // 4, 4)[:, :img.width(), :3].astype(int)


@pytest.mark.parametrize("zoom", [1.0, 1.7])
def test_strokes_drawn_once_per_change_show_the_pixels_they_seed(
        qtbot, make_panel, room_probe, monkeypatch, zoom):
    """The view draws the strokes into a tile once per change; on screen
    each footprint covers the pixels the rasteriser seeds (stroke_mask at
    the screen's scale) and a dark ring of one pixel around them, across the
    seam too."""
    from scipy.ndimage import binary_dilation
    from envydepth_usd.strokes import stroke_mask
    path, _ = room_probe
    p = make_panel(path)
    view = p.view
    drag(qtbot, view, line(0.93, 1.07, 0.8, 8))          # across the seam
    drag(qtbot, view, line(0.3, 0.45, 0.3, 8))
    wait_preview(qtbot, p)
    p.toolbar.overlay_box.setChecked(False)
    view.zoom_at(view.pos_at(0.38, 0.45), zoom)          # the second stroke stays in view
    shown = _grab(view)
    assert view._stroke_tile is not None
    with monkeypatch.context() as mp:
        mp.setattr(view, "_stroke_paths", lambda: [])
        bare = _grab(view)
    on = np.abs(shown - bare).max(axis=2) > 40
    # the truth: each screen pixel's (u, v) in the strokes' masks at the tile's size
    su, sv, ox, oy = view._frame()
    w, h = view._tile_size(su, sv)
    mask = np.zeros((h, w), bool)
    for s in p.doc.layers[0].strokes:
        mask |= stroke_mask(s, h, w)
    ys, xs = np.mgrid[0:on.shape[0], 0:on.shape[1]]
    u, v = ((xs + 0.5 - ox) / su) % 1.0, (ys + 0.5 - oy) / sv
    inside = (v >= 0) & (v < 1)
    truth = np.zeros_like(on)
    truth[inside] = mask[(v[inside] * h).astype(int), (u[inside] * w).astype(int) % w]
    assert truth.sum() > 200
    near = np.ones((3, 3), bool)
    assert (truth & ~on).sum() <= 0.02 * truth.sum()               # every seeded pixel shows
    assert (on & ~binary_dilation(truth, near)).sum() <= 0.02 * on.sum()   # and the ring only
    if zoom == 1.0:      # the seam stroke: both ends of the image hold a part of it
        _both_ends_hold(view, on)
    # a new stroke redraws the tile
    before = view._stroke_tile
    drag(qtbot, view, line(0.6, 0.7, 0.5, 6))
    _grab(view)
    assert view._stroke_tile is not before


def _both_ends_hold(view, on):
    u0 = view.pos_at(0.0, 0.8).x()
    u1 = view.pos_at(1.0, 0.8).x()
    y = int(view.pos_at(0.0, 0.8).y())
    band = on[y - 3:y + 4]
    assert band[:, int(u0):int(u0) + 10].any() and band[:, int(u1) - 10:int(u1)].any()


def test_the_panel_imports_pxr_before_its_threads_run():
    # Importing pxr in one thread while the propagation thread ran the 3D
    # preview hung both (the first export in a process); a fresh process
    # shows pxr loaded once a panel exists, before any of its threads started.
    import subprocess
    import sys
    code = ("import sys; from envydepth_usd.ui.qt import QtWidgets; "
            "app = QtWidgets.QApplication([]); "
            "assert 'pxr.Tf' not in sys.modules; "
            "from envydepth_usd.ui.panel import EnvyDepthPanel; p = EnvyDepthPanel(); "
            "assert 'pxr.Tf' in sys.modules; "
            "assert not p.worker.isRunning() and not p.display_worker.isRunning(); print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900,
                       env={**__import__("os").environ, "QT_QPA_PLATFORM": "offscreen"})
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr


# ------------------------------------------------- the selection model made visible

def test_a_layer_behind_one_that_takes_everything_says_why_and_what_to_do(
        qtbot, make_panel, interior_exr, tmp_path):
    """The first-time user's case on a real interior: a floor include
    stroke selects nearly the whole sphere, so a ceiling layer painted next
    owns (almost) nothing; the list says so, names the floor, and its
    button stops the floor there. (The brightness guard is off: with it the
    lamps, held out of the floor, already stop the floor at about half the
    sphere, 0.46 at 256x128.)"""
    from envydepth_usd.ui.widgets import WARNING_ROLE
    doc = tmp_path / "interior.json"
    doc.write_text(json.dumps({
        "format": "envydepth-annotations", "version": 2, "probe": str(interior_exr),
        "selection": {"guard_ratio": 1e30},
        "layers": [{"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5}}]}))
    p = make_panel(doc)
    lp = p.layers_panel
    drag(qtbot, p.view, line(0.02, 0.98, 0.9, 16))
    wait_preview(qtbot, p)
    floor = p.last_result.ownership[0]
    total = p.last_result.owner.size
    assert floor.pixels > 0.9 * total and floor.warning is None     # alone, all is well
    qtbot.mouseClick(lp.buttons["add"], Qt.LeftButton)
    lp.list.item(1).setText("ceiling")
    drag(qtbot, p.view, line(0.02, 0.98, 0.07, 16))
    wait_preview(qtbot, p)
    floor, ceiling = p.last_result.ownership
    assert [l.name for l in p.doc.layers] == ["floor", "ceiling"]
    assert ceiling.include > 500 and ceiling.taken == ceiling.include and ceiling.taken_by == 0
    assert ceiling.pixels < 0.01 * ceiling.include
    # the list shows the counts and badges, the current layer's warning in words
    assert lp.list.item(1).data(WARNING_ROLE) == ceiling.warning
    assert lp.list.item(0).data(WARNING_ROLE).startswith("selects 99% of the sphere") or \
        lp.list.item(0).data(WARNING_ROLE).startswith("selects 100% of the sphere")
    assert f"{ceiling.pixels:,} px" in lp.list.item(1).data(STATS_ROLE)
    assert p.current_layer == 1
    text = lp.warning.text()
    assert text.startswith("ceiling: owns ") and \
        "layer 'floor', earlier in the list, takes all of what its include strokes touch" in text
    assert "Paint exclude strokes on 'floor' over 'ceiling'" in text
    # hovering the ceiling tells who owns it and each layer's value there
    hover(qtbot, p.view, 0.5, 0.07)
    assert p.hover.text().startswith("owner: 'floor'") and "ceiling: include stroke" in p.hover.text()
    # what to do, in one click: the floor gets exclude strokes over the ceiling's
    assert lp.fix_button.isVisible() and lp.fix_button.text() == "Stop 'floor' here"
    qtbot.mouseClick(lp.fix_button, Qt.LeftButton)
    assert [s.mode for s in p.doc.layers[0].strokes] == ["include", "exclude"]
    wait_preview(qtbot, p)
    floor, ceiling = p.last_result.ownership
    assert ceiling.pixels > 0.2 * total and ceiling.taken == 0 and ceiling.warning is None
    assert not lp.fix_button.isVisible() and lp.warning.text() == ""
    p.undo.undo()                                          # one undoable edit
    assert [s.mode for s in p.doc.layers[0].strokes] == ["include"]


def hover(qtbot, view, u, v):
    """Move the mouse onto (u, v), from a pixel beside it (a move to where
    the cursor already is sends no event)."""
    pos = view.pos_at(u, v).toPoint()
    qtbot.mouseMove(view, pos=pos + QtCore.QPoint(3, 0))
    qtbot.mouseMove(view, pos=pos)


def _inside(widget, panel):
    r = QtCore.QRect(widget.mapTo(panel, QtCore.QPoint(0, 0)), widget.size())
    return panel.rect().contains(r)


def test_the_panel_is_usable_at_900x600(qtbot, tmp_path):
    """At a usdview dock's size (the screenshots' size) every control is in
    the panel, none is squeezed below its own minimum, the views keep a
    working size, and the rows under the layer list do not move with the
    primitive type nor the view with a long status line."""
    from envydepth_usd.ui.screenshots import DOCK_SIZE, write_screenshots
    paths = write_screenshots(tmp_path)
    shot = QtGui.QImage(str(paths[0]))
    assert (shot.width(), shot.height()) == DOCK_SIZE == (900, 600)
    p = EnvyDepthPanel(autosave_ms=10 ** 8)
    qtbot.addWidget(p)
    try:
        p.resize(*DOCK_SIZE)
        p.show()
        qtbot.waitExposed(p)
        assert p.minimumSizeHint().width() <= 900 and p.minimumSizeHint().height() <= 600
        assert (p.width(), p.height()) == DOCK_SIZE
        controls = [w for w in p.findChildren(QtWidgets.QWidget)
                    if isinstance(w, (QtWidgets.QAbstractButton, QtWidgets.QComboBox,
                                      QtWidgets.QAbstractSpinBox, QtWidgets.QSlider,
                                      QtWidgets.QLineEdit, QtWidgets.QProgressBar))
                    and w.isVisible()
                    and not isinstance(w.parent(), (QtWidgets.QAbstractSpinBox, QtWidgets.QComboBox))]
        assert len(controls) > 15
        for w in controls:
            assert _inside(w, p), (w.objectName() or w.metaObject().className(), w.geometry())
            hint = w.minimumSizeHint()
            assert w.width() >= min(hint.width(), 40) and w.height() >= hint.height() - 1, \
                (w.objectName(), w.size(), hint)
        assert p.view.width() >= 400 and p.view.height() >= 200
        assert p.preview3d.height() >= 150 and p.layers_panel.list.height() >= 100
        lp = p.layers_panel
        from envydepth_usd.ui import model as mm
        doc = mm.Document(probe=None, layers=(
            mm.LayerState("floor", Primitive("horizontal_plane", {"height": -1.5})),
            mm.LayerState("walls", Primitive("vertical_plane", {"distance": 2.0}))))
        lp.set_layers(doc.layers, 0)
        rows = set()
        for ptype in ("horizontal_plane", "vertical_plane", "extrusion", "distant"):
            lp.type_box.setCurrentText(ptype)
            lp._show_fields(ptype)
            QtWidgets.QApplication.processEvents()
            rows.add((lp.buttons["add"].mapTo(p, QtCore.QPoint(0, 0)).y(),
                      lp.primitive_box.height()))
        assert len(rows) == 1, rows
        before = (p.view.height(), p.status.height())
        p.status.setText("a long message " * 40)
        QtWidgets.QApplication.processEvents()
        assert (p.view.height(), p.status.height()) == before
        assert p.status.text() == "a long message " * 40
        assert p.status.toolTip() == f"<p>{p.status.text()}</p>"         # wrapped, whole
    finally:
        p.shutdown()


def test_every_control_has_a_tooltip_and_the_menus_show_the_keys(qtbot):
    win = MainWindow(EnvyDepthPanel(autosave_ms=10 ** 8))
    qtbot.addWidget(win)
    try:
        kinds = (QtWidgets.QAbstractButton, QtWidgets.QComboBox, QtWidgets.QAbstractSpinBox,
                 QtWidgets.QSlider, QtWidgets.QLineEdit, QtWidgets.QProgressBar,
                 QtWidgets.QAbstractItemView)
        missing = [w.objectName() or f"{w.metaObject().className()} {getattr(w, 'text', str)()}"
                   for w in win.panel.findChildren(QtWidgets.QWidget)
                   if isinstance(w, kinds) and not w.toolTip()
                   # a spin box's inner line edit and a combo box's list are its own
                   and not isinstance(w.parent(), (QtWidgets.QAbstractSpinBox, QtWidgets.QComboBox))
                   and not isinstance(w.parent().parent() if w.parent() else None,
                                      QtWidgets.QComboBox)
                   and w.metaObject().className() != "QComboBoxListView"]
        assert missing == []
        # a long tooltip is rich text, which Qt wraps (a plain one is one line)
        long_plain = [w.objectName() or w.metaObject().className()
                      for w in win.panel.findChildren(QtWidgets.QWidget)
                      if len(w.toolTip()) > 80 and not QtGui.Qt.mightBeRichText(w.toolTip())]
        assert long_plain == []
        assert win.panel.preview3d.toolTip()
        # each key of the panel is in a menu, beside the command
        menus = {a.text().replace("&", ""): a.menu() for a in win.menuBar().actions()}
        assert {"File", "Edit", "Paint", "View", "Layer"} <= set(menus)
        shown = {a.text() for m in menus.values() for a in m.actions()}
        for text in ("Include\tI", "Exclude\tX", "Eraser\tE", "Smaller brush\t[",
                     "Larger brush\t]", "Partition on/off\tO", "Fit the probe\tF",
                     "Add layer\tCtrl+L", "Next layer\tAlt+Down", "Previous layer\tAlt+Up"):
            assert text in shown, text
        assert win.actions["undo"].shortcut().toString() == "Ctrl+Z"
        assert "Ctrl+Y" in [k.toString() for k in win.actions["redo"].shortcuts()]
        win.actions["exclude"].trigger()
        assert win.panel.view.tool == "exclude"
    finally:
        win.panel.shutdown()


def test_layer_colours_round_trip_through_save_export_and_reopen(
        qtbot, make_panel, room_probe, tmp_path):
    path, _ = room_probe
    p = make_panel(path)
    drag(qtbot, p.view, line(0.05, 0.95, 0.85, 16))
    qtbot.mouseClick(p.layers_panel.buttons["add"], Qt.LeftButton)
    assert p.edit(m.set_colour, 0, (18, 52, 86)) and p.edit(m.set_colour, 1, (250, 10, 200))
    colours = [l.colour for l in p.doc.layers]
    doc_path = tmp_path / "room.json"
    assert p.save(doc_path)
    saved = json.loads(doc_path.read_text())
    assert saved["version"] == 2
    assert [l["colour"] for l in saved["layers"]] == ["#123456", "#fa0ac8"]
    q = make_panel(doc_path)
    assert [l.colour for l in q.doc.layers] == colours
    stage = tmp_path / "room.usda"
    with qtbot.waitSignal(q.exported, timeout=WAIT_MS):
        assert q.export_stage(stage) is not None
    r = make_panel(stage)
    assert [l.colour for l in r.doc.layers] == colours
    # the overlay shows them: a floor pixel in the floor's colour
    img = r.view._overlay
    k = tuple(np.argwhere(r.last_result.owner == 0)[0])
    c = img.pixelColor(int(k[1]), int(k[0]))
    assert (c.red(), c.green(), c.blue(), c.alpha()) == (18, 52, 86, 255)


def test_visibility_opacity_and_the_stroke_footprint(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    view = p.view
    view.setFixedSize(600, 500)                 # the image 600x300, margins above and below
    qtbot.waitUntil(lambda: view.size() == QtCore.QSize(600, 500), timeout=WAIT_MS)
    p.brush.setValue(6.0)
    drag(qtbot, view, line(0.3, 0.5, 0.5, 8))            # on the equator
    wait_preview(qtbot, p)
    p.toolbar.overlay_box.setChecked(False)
    with_strokes = _grab(view)
    p.layers_panel.list.item(0).setCheckState(Qt.Unchecked)
    assert p.hidden == {"floor"} and view.hidden == {"floor"}
    bare = _grab(view)
    on = np.abs(with_strokes - bare).max(axis=2) > 30
    # the stroke is drawn as its footprint: 2 x 6 degrees high on the equator
    x = int(view.pos_at(0.4, 0.5).x())
    rows = np.flatnonzero(on[:, x])
    expected = 2 * 6.0 / 180.0 * view._frame()[1]
    assert abs((rows.max() - rows.min() + 1) - expected) <= 3, (rows.min(), rows.max(), expected)
    # a hidden layer leaves the partition transparent where it owns
    p.toolbar.overlay_box.setChecked(True)
    k = tuple(np.argwhere(p.last_result.owner == 0)[0])
    assert view._overlay.pixelColor(int(k[1]), int(k[0])).alpha() == 0
    p.layers_panel.list.item(0).setCheckState(Qt.Checked)
    assert view._overlay.pixelColor(int(k[1]), int(k[0])).alpha() == 255
    # the opacity slider: none shows the bare probe
    p.toolbar.opacity.setValue(0)
    assert view.overlay_opacity == 0.0
    none = _grab(view)
    p.toolbar.overlay_box.setChecked(False)
    np.testing.assert_array_equal(none, _grab(view))
    p.toolbar.opacity.setValue(80)
    p.toolbar.overlay_box.setChecked(True)
    assert np.abs(_grab(view) - none).max() > 50
    # the hover tells nothing outside the image, and a press there paints nothing
    p.hover.setText("")
    qtbot.mouseMove(view, pos=QtCore.QPoint(300, 30))
    assert p.hover.text() == ""
    hover(qtbot, view, 0.4, 0.5)
    assert p.hover.text().startswith("owner: 'floor'")


def test_reinhard_says_which_view_it_switched_to(qtbot, make_panel, room_probe):
    path, _ = room_probe
    p = make_panel(path)
    before = p.toolbar.view_box.currentText()
    p.toolbar.reinhard.setChecked(False)
    after = p.toolbar.view_box.currentText()
    if after != before:
        assert p.status.text() == f"Reinhard off: view set to {after!r} (was {before!r})"
