"""Incremental propagation (the interactive engine) against the extraction's."""

import numpy as np
import pytest

from envydepth_usd import selection as sel
from envydepth_usd.selection import nodes as nd
import reference_selection as refsel
from envydepth_usd import synthetic
from envydepth_usd.annotations import Stroke, parse_annotations
from envydepth_usd.selection import SelectionSession
from envydepth_usd.strokes import rasterize_strokes


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture(scope="module")
def room_session():
    room = synthetic.box_room()
    rad, _, sid = room.render(200, 400, supersample=2)
    ann = parse_annotations(synthetic.room_annotation(room, window_distance=3.0))
    ses = SelectionSession(rad, len(ann.layers), preview_width=200)
    for k, lay in enumerate(ann.layers):
        ses.set_strokes(k, lay.strokes)
    return rad, ann, ses


def test_full_equals_the_extraction_engine(room_session):
    rad, ann, ses = room_session
    seeds = np.stack([rasterize_strokes(l.strokes, *rad.shape[:2]) for l in ann.layers])
    ref = sel.threshold(sel.propagate(sel.range_guide(rad), seeds))
    np.testing.assert_array_equal(ses.full(), ref)


def test_preview_agrees_with_the_full_result(room_session):
    rad, ann, ses = room_session
    prev = ses.update()
    full = ses.full()
    h, w = ses.preview_shape
    rows = ((np.arange(h) + 0.5) * rad.shape[0] / h).astype(int)
    cols = ((np.arange(w) + 0.5) * rad.shape[1] / w).astype(int)
    for k, lay in enumerate(ann.layers):
        # The lamp is a small feature (about 3 preview-grid cells across).
        bound = 0.9 if lay.name == "lamp" else 0.95
        assert iou(prev[k], full[k][rows][:, cols]) >= bound, lay.name


def test_a_stroke_updates_only_its_layer_and_undo_restores():
    room = synthetic.box_room()
    rad, _, sid = room.render(64, 128)
    ses = SelectionSession(rad, 2)
    floor = Stroke("include", 3.0, ((0.2, 0.85), (0.6, 0.85)))
    wall = Stroke("exclude", 3.0, ((0.2, 0.5), (0.6, 0.5)))
    ses.set_strokes(0, [floor, wall])
    ses.set_strokes(1, [Stroke("include", 3.0, ((0.3, 0.5),))])
    before = ses.update()
    assert before[0].sum() > 0 and before[1].sum() > 0
    ses.add_stroke(0, Stroke("include", 3.0, ((0.8, 0.5),)))      # floor brush on a wall
    after = ses.update()
    assert after[0].sum() > before[0].sum()
    np.testing.assert_array_equal(after[1], before[1])           # layer 1 untouched
    ses.set_strokes(0, [floor, wall])                            # undo
    np.testing.assert_array_equal(ses.update()[0], before[0])


def test_exclude_wins_and_deterministic():
    rad = np.full((32, 64, 3), 0.5, np.float32)
    a = SelectionSession(rad, 1)
    a.add_stroke(0, Stroke("include", 5.0, ((0.5, 0.5),)))
    a.add_stroke(0, Stroke("exclude", 2.0, ((0.5, 0.5),)))
    s = a.seeds(0)
    assert s[16, 32] == -1 and (s == 1).any()
    b = SelectionSession(rad, 1)
    b.add_stroke(0, Stroke("include", 5.0, ((0.5, 0.5),)))
    b.add_stroke(0, Stroke("exclude", 2.0, ((0.5, 0.5),)))
    np.testing.assert_array_equal(a.update(), b.update())


def test_stroke_by_stroke_state_is_what_a_fresh_session_computes():
    """The kept representatives, held shares, cell modes, filter matrix and
    upsampling weights, after strokes added one by one and one removed,
    equal those computed from all the seeds at once, and so do the
    previews, bit for bit."""
    room = synthetic.box_room()
    rad, _, _ = room.render(160, 320, supersample=1)
    strokes = [[Stroke("include", 3.0, ((0.2, 0.85), (0.6, 0.85)))],
               [Stroke("include", 2.0, ((0.3, 0.5),))]]
    ses = SelectionSession(rad, 2, preview_width=160)
    assert ses._pooled
    for k, s in enumerate(strokes):
        ses.set_strokes(k, s)
    ses.update()
    more = [(0, Stroke("exclude", 2.0, ((0.2, 0.5), (0.5, 0.52)))),
            (1, Stroke("include", 4.0, ((0.99, 0.1), (0.02, 0.12)))),     # across the seam
            (0, Stroke("include", 1.0, ((0.7, 0.95),))),
            (1, Stroke("exclude", 2.0, ((0.3, 0.5),)))]                   # over an include
    for k, st in more:
        ses.add_stroke(k, st)
        strokes[k].append(st)
        ses.update()
    ses.set_strokes(1, strokes[1][:2])                                    # undo two
    strokes[1] = strokes[1][:2]
    ses.update()
    ses.add_stroke(0, Stroke("include", 2.0, ((0.4, 0.3),)))              # after the recount
    strokes[0].append(Stroke("include", 2.0, ((0.4, 0.3),)))
    ses.update()

    fresh = SelectionSession(rad, 2, preview_width=160)
    for k, s in enumerate(strokes):
        fresh.set_strokes(k, s)
    seeds = np.stack([rasterize_strokes(s, *rad.shape[:2]) for s in strokes])
    np.testing.assert_array_equal(ses.seeds(), seeds)
    rep, free, pinned = refsel.coarse_samples(seeds, ses.hc, ses.wc)
    f2, p2 = ses._refresh_operator()
    np.testing.assert_array_equal(ses._rep, rep)
    np.testing.assert_array_equal(f2, free)
    np.testing.assert_array_equal(p2, pinned)
    gc = sel.range_guide(rad).reshape(-1, 3)[rep].astype(np.float64)
    modes, variance = nd.cell_modes(sel.range_guide(rad), gc, ses.hc, ses.wc, ses.params["sigma_r"])
    np.testing.assert_array_equal(ses._modes, modes)
    np.testing.assert_array_equal(ses._variance, variance)
    fresh._refresh_operator()
    assert (ses._P != fresh._P).nnz == 0
    np.testing.assert_array_equal(ses._measure, fresh._measure)
    for name in ("narrow", "lost"):
        np.testing.assert_array_equal(getattr(ses._taps, name), getattr(fresh._taps, name))
    ses._dirty = {0, 1}
    np.testing.assert_array_equal(ses.update(), fresh.update())


def test_read_outs_preview_seeds_and_work_values():
    room = synthetic.box_room()
    rad, _, _ = room.render(64, 128, supersample=1)
    ses = SelectionSession(rad, 2, preview_width=64)
    floor = Stroke("include", 4.0, ((0.1, 0.85), (0.4, 0.85)))
    wall = Stroke("exclude", 3.0, ((0.2, 0.5),))
    ses.add_stroke(0, floor)
    ses.add_stroke(0, wall)
    ses.add_stroke(1, Stroke("include", 3.0, ((0.6, 0.15),)))
    preview = ses.update()
    # the seeds at the preview: the probe's seeds at the nearest pixel of each preview pixel
    full = rasterize_strokes((floor, wall), 64, 128)
    rows = ((np.arange(32) + 0.5) * 64 / 32).astype(int)
    cols = ((np.arange(64) + 0.5) * 128 / 64).astype(int)
    np.testing.assert_array_equal(ses.preview_seeds(0), full[rows][:, cols])
    np.testing.assert_array_equal(ses.preview_seeds()[0], ses.preview_seeds(0))
    # what update pins: a seeded preview pixel is selected exactly where it is +1
    s = ses.preview_seeds()
    np.testing.assert_array_equal(preview[s != 0], s[s != 0] > 0)
    v = ses.work_values()
    assert v.shape == (2, ses.hc, ses.wc)
    # a cell holding only include pixels of a layer has that layer's value near 1
    r, c = np.argwhere(full > 0)[len(np.argwhere(full > 0)) // 2]
    assert v[0, r * ses.hc // 64, c * ses.wc // 128] > 0.5
