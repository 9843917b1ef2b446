"""*Propose layout...* in the panel, offscreen: one undoable edit made of
ordinary strokes, on the synthetic box room (known surfaces)."""

from __future__ import annotations

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from envydepth_usd import synthetic                                   # noqa: E402
from envydepth_usd.annotations import load_annotations                # noqa: E402
from envydepth_usd.ui import dialogs                                  # noqa: E402
from envydepth_usd.ui.app import MainWindow                           # noqa: E402
from envydepth_usd.ui.panel import EnvyDepthPanel                     # noqa: E402
from envydepth_usd.ui.qt import QtWidgets                             # noqa: E402

from ui_room import W, WAIT_MS                                  # noqa: E402

pytestmark = pytest.mark.usefixtures("recovery_dir")


@pytest.fixture
def window(qtbot, room_probe):
    win = MainWindow(EnvyDepthPanel(preview_width=W, autosave_ms=10 ** 8))
    qtbot.addWidget(win)
    win.show()
    p = win.panel
    p.asked = []
    p.answer = 1.5

    def ask_number(title, text, value, lo, hi):
        p.asked.append((title, text, value))
        return p.answer
    p.ask_number = ask_number
    p.ask = lambda kind, text: "discard"        # closing with unsaved changes
    assert p.open_path(str(room_probe[0])), p.last_error
    yield win
    p.shutdown()


def wait_preview(qtbot, p):
    qtbot.waitUntil(lambda: p.last_result is not None and p.image_ready()
                    and p.generations.applied > 0
                    and p.generations.latest == p.applied_generation(), timeout=WAIT_MS)


def test_propose_layout_fills_the_document_in_one_undoable_edit(qtbot, window, room_probe, tmp_path):
    p = window.panel
    _, sid = room_probe
    before = p.doc.layers
    n = p.undo.count()
    window.actions["propose"].trigger()
    assert [a[0] for a in p.asked] == ["Propose layout"] and "height" in p.asked[0][1]
    assert [lay.name for lay in p.doc.layers] == ["floor", "ceiling", "walls"]
    assert p.doc.layers[0].primitive.params["height"] == -1.5
    assert p.undo.count() == n + 1 and p.undo.undoText() == "Propose layout"
    assert "ceiling: estimated at" in p.status.text()
    wait_preview(qtbot, p)
    owner = p.last_result.owner
    for k, truth in enumerate([sid == synthetic.FLOOR, sid == synthetic.CEILING, sid >= 2]):
        iou = ((owner == k) & truth).sum() / ((owner == k) | truth).sum()
        assert iou > 0.9, (k, iou)
    # ordinary strokes: erasable one by one, saved and read back as they are
    proposed = p.doc.layers
    assert p.save(str(tmp_path / "room.json"))
    saved = load_annotations(tmp_path / "room.json")
    assert [lay.strokes for lay in saved.layers] == [lay.strokes for lay in proposed]
    p.undo.undo()
    assert p.doc.layers == before
    p.undo.redo()
    assert p.doc.layers == proposed


def test_a_cancelled_question_changes_nothing(window):
    p = window.panel
    p.answer = None
    before, n = p.doc.layers, p.undo.count()
    assert not p.propose_layout()
    assert p.doc.layers == before and p.undo.count() == n


def test_the_question_is_a_number_dialog(qtbot, window, monkeypatch):
    """The panel's own question asks QInputDialog for metres."""
    seen = []
    monkeypatch.setattr(QtWidgets.QInputDialog, "getDouble",
                        staticmethod(lambda *a: (seen.append(a), (2.0, True))[1]))
    assert dialogs.ask_number(window.panel, "Propose layout", "height (m):", 1.5, 0.01, 1000.0) == 2.0
    assert seen[0][1:] == ("Propose layout", "height (m):", 1.5, 0.01, 1000.0, 2)
    p = window.panel
    del p.ask_number                     # the panel's method again
    assert p.propose_layout()
    assert p.doc.layers[0].primitive.params["height"] == -2.0
    assert p.doc.layers[2].primitive.params == {"reference": "floor"}
