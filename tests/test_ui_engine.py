"""The panel's 3D preview takes the overlay's selections (ui/engine.py)."""

import numpy as np

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.pipeline import extract
from envydepth_usd.ui.engine import PREVIEW3D_WIDTH, PropagationEngine


def _room(width):
    room = synthetic.box_room()
    rad, _, _ = room.render(width // 2, width)
    ann = parse_annotations(synthetic.room_annotation(room, window_distance=3.0))
    return rad, ann


def test_the_3d_preview_shows_the_overlays_selections():
    rad, ann = _room(512)
    eng = PropagationEngine(rad, ann.selection.resolved(), preview_width=320)
    strokes = [tuple(lay.strokes) for lay in ann.layers]
    res = eng.preview3d(ann, eng.preview(strokes))
    owner = res.owner                                     # the overlay: 160 x 320
    h, w = PREVIEW3D_WIDTH // 2, PREVIEW3D_WIDTH
    assert len(res.points) > 0.5 * h * w
    # every point's layer is the overlay's owner at its pixel's centre
    recon_pixels = []
    rows = ((np.arange(h) + 0.5) * 160 / h).astype(int)
    cols = ((np.arange(w) + 0.5) * 320 / w).astype(int)
    sel = np.stack([owner[rows][:, cols] == k for k in range(len(ann.layers))])
    recon = extract(ann, probe=eng.small_probe(), selections=sel)
    for k, lr in enumerate(recon.layers):
        recon_pixels += [k] * len(lr.vpls)
        r, c = lr.vpls.pixels[:, 0], lr.vpls.pixels[:, 1]
        ro, co = ((r + 0.5) * 160 / h).astype(int), ((c + 0.5) * 320 / w).astype(int)
        np.testing.assert_array_equal(owner[ro, co], k)
    np.testing.assert_array_equal(res.point_layer, recon_pixels)
    np.testing.assert_allclose(res.points, np.concatenate(
        [lr.vpls.positions for lr in recon.layers if len(lr.vpls)]).astype(np.float32))


def test_without_a_session_the_3d_preview_runs_its_own_propagation():
    rad, ann = _room(256)
    eng = PropagationEngine(rad, ann.selection.resolved(), preview_width=256)
    res = eng.preview3d(ann, eng.preview([]))             # no strokes: no session
    want = extract(ann, probe=eng.small_probe())
    assert len(res.points) == want.vpl_count() > 0


def test_extract_with_given_selections_is_extract():
    import pytest

    from envydepth_usd.pipeline import compute_selections
    from envydepth_usd.probe import probe_from_array
    rad, ann = _room(128)
    probe = probe_from_array(rad)
    _, sel = compute_selections(ann, np.asarray(probe.radiance))
    a, b = extract(ann, probe=probe), extract(ann, probe=probe, selections=sel)
    np.testing.assert_array_equal(a.owner, b.owner)
    for la, lb in zip(a.layers, b.layers):
        np.testing.assert_array_equal(la.vpls.positions, lb.vpls.positions)
    with pytest.raises(ValueError, match="shape"):
        extract(ann, probe=probe, selections=sel[:, ::2])
