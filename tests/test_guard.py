"""The brightness guard (selection/guard.py): closed-form cases, the street
canyon's sun, what it must leave alone, and the panel's agreement with the
extraction."""

import copy
import json

import numpy as np
import pytest

from envydepth_usd import synthetic
from envydepth_usd.annotations import SELECTION_DEFAULTS, Stroke, load_annotations, parse_annotations
from envydepth_usd.errors import AnnotationError
from envydepth_usd.latlong import direction_to_uv, pixel_uv
from envydepth_usd.pipeline import compute_selections
from envydepth_usd.probe import read_probe
from envydepth_usd.resources import sample_annotations
from envydepth_usd.selection import GUARD_RATIO, SelectionSession, partition
from envydepth_usd.selection import range_guide as sel_range_guide
from envydepth_usd.selection import guard as G
from envydepth_usd.strokes import rasterize_strokes


def _off(doc):
    """The same document with the guard off (a ratio no probe reaches)."""
    doc = copy.deepcopy(doc)
    doc["version"] = 2
    doc.setdefault("selection", {})["guard_ratio"] = 1e30
    return doc


# ---------------------------------------------------------------- closed form

def test_brightness_is_the_channel_mean_above_the_range_encodings_delta():
    rgb = np.array([[[1.0, 2.0, 6.0], [-3.0, 0.0, 0.0]]])
    # one row: the solid-angle-weighted mean is the plain mean, (3 - 1) / 2
    np.testing.assert_allclose(G.brightness(rgb), [[3.0, 1e-3]], rtol=1e-6)
    rad = np.random.default_rng(2).random((8, 16, 3)).astype(np.float32)
    rad[:4] = 0.0
    delta = 10.0 ** sel_range_guide(rad).min()
    np.testing.assert_allclose(G.brightness(rad)[:4], delta, rtol=1e-5)
    # strokes on black: only what is 1000 x the delta counts as bright
    inc = np.zeros((8, 16), dtype=bool)
    inc[1, :] = True
    assert G.guard_threshold(G.brightness(rad), inc) == pytest.approx(1000 * delta, rel=1e-5)


def test_threshold_is_ratio_times_the_quantile_under_the_strokes():
    b = np.arange(1, 101, dtype=np.float32).reshape(10, 10)
    inc = np.ones_like(b, dtype=bool)
    # linear interpolation between the 99th and 100th of 100 sorted values
    assert G.guard_threshold(b, inc, 10.0) == pytest.approx(10.0 * (99 + 0.01 * 1))
    assert G.guard_threshold(b, inc, 10.0, quantile=0.5) == pytest.approx(10.0 * 50.5)
    assert G.guard_threshold(b, np.zeros_like(inc)) is None
    assert not G.guarded_pixels(b, np.zeros_like(inc)).any()


def _field(h=16, w=32, level=1.0):
    return np.full((h, w), level, dtype=np.float32)


def test_a_pixel_just_above_the_threshold_is_guarded_one_at_it_is_not():
    b = _field()
    inc = np.zeros_like(b, dtype=bool)
    inc[10:12, 2:6] = True                      # strokes on brightness 1
    b[3, 20] = 100.0                            # exactly 100 x: not above
    assert not G.guarded_pixels(b, inc, ratio=100.0).any()
    b[3, 20] = np.nextafter(np.float32(100.0), np.float32(200.0))
    got = G.guarded_pixels(b, inc, ratio=100.0)
    assert got.sum() == 1 and got[3, 20]


def test_a_stroke_touching_a_bright_region_gives_all_of_it_back():
    b = _field()
    b[2:6, 10:20] = 5000.0                      # a lamp, 40 pixels
    inc = np.zeros_like(b, dtype=bool)
    inc[12:14, :] = True
    assert G.guarded_pixels(b, inc).sum() == 40  # untouched: all of it
    inc[5, 19] = True                           # one corner pixel under a stroke
    assert not G.guarded_pixels(b, inc).any()
    # diagonal contact joins (8-connected)
    b2 = b.copy()
    b2[6, 20] = 5000.0                          # one more pixel, diagonal to the corner
    inc2 = np.zeros_like(inc)
    inc2[12:14, :] = True
    inc2[6, 20] = True
    assert not G.guarded_pixels(b2, inc2).any()


def test_regions_join_across_the_seam():
    b = _field()
    b[4:7, :2] = 5000.0
    b[4:7, -2:] = 5000.0
    inc = np.zeros_like(b, dtype=bool)
    inc[12:14, 8:20] = True
    assert G.guarded_pixels(b, inc).sum() == 12
    inc[5, -1] = True                           # touch the right half only
    assert not G.guarded_pixels(b, inc).any()    # the left half is the same region


def test_the_slope_down_to_the_layers_level_is_guarded_and_nothing_past_a_dip():
    h, w = 32, 64
    rr, cc = np.mgrid[0:h, 0:w]
    r2 = (rr - 10.0) ** 2 + (cc - 20.0) ** 2
    b = (1.0 + 1e4 * np.exp(-r2 / 8.0)).astype(np.float32)   # a sun and its halo
    # a second bump beside it, above the layer's level but not rising to the sun
    b += (3.0 * np.exp(-((rr - 10.0) ** 2 + (cc - 34.0) ** 2) / 6.0)).astype(np.float32)
    inc = np.zeros((h, w), dtype=bool)
    inc[25:28, 5:60] = True                     # strokes on brightness 1 (q99 = max = 1)
    top = float(b[inc].max())
    got = G.guarded_pixels(b, inc)
    # brute force: from every pixel brighter than the strokes, climb to the
    # brightest of the 8 neighbours while it is brighter; guarded iff it ends
    # at the sun's centre
    want = np.zeros_like(got)
    for r in range(h):
        for c in range(w):
            if b[r, c] <= top:
                continue
            pr, pc = r, c
            while True:
                nb = [(b[(pr + dr), (pc + dc) % w], pr + dr, (pc + dc) % w)
                      for dr in (-1, 0, 1) for dc in (-1, 0, 1)
                      if (dr or dc) and 0 <= pr + dr < h]
                best = max(nb, key=lambda t: t[0])
                if best[0] <= b[pr, pc]:
                    break
                pr, pc = best[1], best[2]
            want[r, c] = (pr, pc) == (10, 20)
    np.testing.assert_array_equal(got, want)
    assert got[10, 20] and got[10, 26] and not got[10, 34]
    assert not (got & (b <= top)).any()


def test_ascent_roots_are_the_brute_force_ones():
    rng = np.random.default_rng(5)
    b = rng.random((7, 9)).astype(np.float32)
    roots = G.ascent_roots(b)
    h, w = b.shape
    for i in range(h * w):
        r, c = divmod(i, w)
        while True:
            best = (b[r, c], r, c)
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, (c + dc) % w
                    if (dr or dc) and 0 <= rr < h and b[rr, cc] > best[0]:
                        best = (b[rr, cc], rr, cc)
            if best[1:] == (r, c):
                break
            r, c = best[1], best[2]
        assert roots[i] == r * w + c


def test_include_pixels_are_never_guarded_and_exclude_seeds_stay():
    b = _field()
    b[2:6, 10:20] = 5000.0
    seeds = np.zeros((2,) + b.shape, dtype=np.float32)
    seeds[0, 12:14, :] = 1.0
    seeds[0, 2, 10] = -1.0                       # an exclude stroke on the lamp
    seeds[1, 2:4, 12:14] = 1.0                  # another layer strokes the lamp
    out = G.guard_seeds(seeds, b)
    assert (out[0, 2:6, 10:20] == -1).all()
    np.testing.assert_array_equal(out[1], seeds[1])     # touched: left alone
    np.testing.assert_array_equal(out[0, 12:14], seeds[0, 12:14])
    assert SELECTION_DEFAULTS["guard_ratio"] == GUARD_RATIO


# ---------------------------------------------------------------- the canyon

@pytest.mark.parametrize("height", [128, 256])
def test_canyon_facade_takes_none_of_the_sun_with_the_guard(height):
    canyon = synthetic.canyon_probe(height)
    doc = synthetic.canyon_annotation()
    names = [lay["name"] for lay in doc["layers"]]
    facade = names.index("sunlit facade")
    seeds, sel = compute_selections(parse_annotations(doc), canyon.radiance)
    _, sel_off = compute_selections(parse_annotations(_off(doc)), canyon.radiance)
    owner, owner_off = partition(sel), partition(sel_off)
    # without the guard the facade takes the halo (and at 256 rows the sun)
    assert (owner_off[canyon.halo] == facade).mean() > 0.9
    if height >= 256:
        assert (owner_off[canyon.sun] == facade).all()
    # with it, none of either, in no layer's selection but the sky's
    assert not (owner[canyon.sun | canyon.halo] == facade).any()
    assert not sel[:3][:, canyon.sun | canyon.halo].any()
    # off its surface, the facade holds nothing brighter than its strokes
    b = G.brightness(canyon.radiance)
    assert b[(owner == facade) & (canyon.surface != 3)].max() <= b[seeds[facade] > 0].max()
    # and finds its surface as well as before
    truth = canyon.surface == 3
    iou = ((owner == facade) & truth).sum() / ((owner == facade) | truth).sum()
    iou_off = ((owner_off == facade) & truth).sum() / ((owner_off == facade) | truth).sum()
    assert iou >= iou_off > 0.98


# ------------------------------------------------- what the guard leaves alone

def test_a_lamp_a_ceiling_stroke_touches_stays_in_the_ceiling():
    room = synthetic.box_room(window=False)
    room.lamp = (0.6, -0.8, 0.25, (3000.0, 2800.0, 2500.0))     # 3500 x the ceiling
    rad, _, sid = room.render(128, 256, supersample=2)
    doc = synthetic.room_annotation(room)
    doc["layers"] = [lay for lay in doc["layers"] if lay["name"] != "lamp"]
    names = [lay["name"] for lay in doc["layers"]]
    k = names.index("ceiling")
    u, v = direction_to_uv(np.array([0.6, room.ceiling_y, -0.8]))
    lamp = G.brightness(rad) > 100.0
    assert lamp.sum() >= 6
    # a stroke that does not touch it: the ceiling leaves the lamp out
    seeds, sel = compute_selections(parse_annotations(doc), rad)
    assert (seeds[k][lamp] == -1).all() and not sel[k][lamp].any()
    # one that brushes its rim: all of it is the ceiling's
    doc["layers"][k]["strokes"].append(
        {"mode": "include", "radius_deg": 0.5, "points": [[round(float(u) + 0.012, 4), round(float(v), 4)]]})
    seeds, sel = compute_selections(parse_annotations(doc), rad)
    assert (seeds[k][lamp] == 1).sum() < lamp.sum() / 2          # the stroke covers a part
    assert not (seeds[k] < 0)[lamp].any()
    assert (partition(sel)[lamp] == k).all()


def _sunlit_wall_probe(h=128, ratio=20.0):
    """Sky above, a wall in shade on the left turning sunlit (``ratio``
    times brighter) to the right through a soft penumbra, a floor below."""
    u, v = (np.broadcast_to(a, (h, 2 * h)) for a in pixel_uv(h, 2 * h))
    rad = np.empty((h, 2 * h, 3), np.float32)
    rad[:] = (0.25, 0.4, 0.9)                  # a deep blue sky, unlike the wall
    wall = (v >= 0.3) & (v < 0.6)
    t = np.clip((u - 0.4) / 0.2, 0.0, 1.0)
    level = 0.3 * ratio ** (t * t * (3 - 2 * t))
    rad[wall] = level[wall][:, None] * np.array([1.0, 0.9, 0.75])
    rad[v >= 0.6] = (0.15, 0.14, 0.12)
    return rad, wall & (u > 0.62)


def _wall_doc(ratio=None):
    line = lambda v, u0, u1: [[float(x), v] for x in np.linspace(u0, u1, 7)]   # noqa: E731
    doc = {"format": "envydepth-annotations", "version": 2, "probe": "p.exr", "layers": [
        {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5},
         "strokes": [{"mode": "include", "radius_deg": 3.0, "points": line(0.8, 0.02, 0.98)},
                     {"mode": "exclude", "radius_deg": 3.0, "points": line(0.45, 0.02, 0.98)}]},
        {"name": "wall", "primitive": {"type": "vertical_plane", "distance": 2.0},
         "strokes": [{"mode": "include", "radius_deg": 3.0, "points": line(0.45, 0.1, 0.3)},
                     {"mode": "exclude", "radius_deg": 3.0, "points": line(0.8, 0.02, 0.98)},
                     {"mode": "exclude", "radius_deg": 3.0, "points": line(0.1, 0.02, 0.98)}]},
        {"name": "sky", "primitive": {"type": "distant"},
         "strokes": [{"mode": "include", "radius_deg": 3.0, "points": line(0.1, 0.02, 0.98)}]}]}
    if ratio is not None:
        doc["selection"] = {"guard_ratio": ratio}
    return doc


def test_a_sunlit_wall_brighter_than_its_stroke_stays_in_the_wall():
    rad, sunlit = _sunlit_wall_probe()
    _, sel = compute_selections(parse_annotations(_wall_doc()), rad)
    _, sel_off = compute_selections(parse_annotations(_wall_doc(1e30)), rad)
    np.testing.assert_array_equal(sel, sel_off)            # the default leaves it alone
    assert sel[1][sunlit].mean() > 0.99                    # propagation climbed the penumbra
    # a ratio below the sun-to-shade ratio (20) would take it away
    _, sel_low = compute_selections(parse_annotations(_wall_doc(10.0)), rad)
    assert sel_low[1][sunlit].mean() < 0.01


@pytest.mark.parametrize("name", ["room", "courtyard"])
def test_the_bundled_samples_are_not_guarded(name):
    """No pixel of the samples is GUARD_RATIO times brighter than a layer's
    strokes (at most 296 x, the room's lamp over its floor's strokes), so
    the seeds, and with them the selections, are the unguarded ones."""
    for path in sorted(sample_annotations(name).parent.glob("*.json")):
        ann = load_annotations(path)
        rad = np.asarray(read_probe(ann.probe_path(), ann.probe_colorspace).radiance, np.float32)
        seeds = np.stack([rasterize_strokes(lay.strokes, *rad.shape[:2]) for lay in ann.layers])
        np.testing.assert_array_equal(G.guard_seeds(seeds, G.brightness(rad)), seeds)


# ----------------------------------------------- the panel agrees with extract

def test_the_panel_and_the_extraction_guard_alike():
    canyon = synthetic.canyon_probe(128)
    ann = parse_annotations(synthetic.canyon_annotation())
    seeds, sel = compute_selections(ann, canyon.radiance)
    assert (seeds != np.stack([rasterize_strokes(lay.strokes, 128, 256) for lay in ann.layers])).any()
    ses = SelectionSession(canyon.radiance, len(ann.layers), ann.selection.resolved(), preview_width=128)
    for k, lay in enumerate(ann.layers):
        for st in lay.strokes:
            ses.add_stroke(k, st)
    np.testing.assert_array_equal(ses.seeds(), seeds)
    np.testing.assert_array_equal(ses.full(), sel)
    fresh = SelectionSession(canyon.radiance, len(ann.layers), ann.selection.resolved())
    for k, lay in enumerate(ann.layers):
        fresh.set_strokes(k, lay.strokes)
    np.testing.assert_array_equal(fresh.seeds(), seeds)


def test_guard_changes_stroke_by_stroke_are_what_a_fresh_session_computes():
    """A stroke on the sun gives it back, an exclude stroke over it takes
    it again, an undo restores: the kept state (held shares,
    representatives) and the previews equal a fresh session's bit for bit."""
    canyon = synthetic.canyon_probe(128)
    ann = parse_annotations(synthetic.canyon_annotation())
    sun_u, sun_v = direction_to_uv(canyon.scene.sun.unit())
    on_sun = Stroke("include", 0.5, ((float(sun_u), float(sun_v)),))
    strokes = [list(lay.strokes) for lay in ann.layers]
    ses = SelectionSession(canyon.radiance, len(strokes), preview_width=128)
    assert ses._pooled
    for k, s in enumerate(strokes):
        ses.set_strokes(k, s)
    ses.update()
    guarded = ses.guarded[1].sum()
    assert guarded > 0
    ses.add_stroke(1, on_sun)                               # the facade asks for the sun
    strokes[1].append(on_sun)
    ses.update()
    assert ses.guarded[1].sum() == 0
    over = Stroke("exclude", 0.5, ((float(sun_u), float(sun_v)),))
    ses.add_stroke(1, over)                                 # and excludes it again
    strokes[1].append(over)
    ses.update()
    assert ses.guarded[1].sum() > 0
    ses.set_strokes(1, strokes[1][:-2])                     # undo both
    strokes[1] = strokes[1][:-2]
    ses.update()
    assert ses.guarded[1].sum() == guarded
    ses.add_stroke(3, on_sun)                               # the sky asks for it
    strokes[3].append(on_sun)
    ses.update()
    fresh = SelectionSession(canyon.radiance, len(strokes), preview_width=128)
    for k, s in enumerate(strokes):
        fresh.set_strokes(k, s)
    np.testing.assert_array_equal(ses.seeds(), fresh.seeds())
    np.testing.assert_array_equal(ses.guarded, fresh.guarded)
    f1, p1 = ses._refresh_operator()
    f2, p2 = fresh._refresh_operator()
    np.testing.assert_array_equal(ses._rep, fresh._rep)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(p1, p2)
    ses._dirty = set(range(len(strokes)))
    np.testing.assert_array_equal(ses.update(), fresh.update())


# ------------------------------------------------------------ the document

def test_guard_ratio_is_a_version_2_field_in_range():
    doc = synthetic.room_annotation(synthetic.box_room())
    doc["selection"]["guard_ratio"] = 50.0
    with pytest.raises(AnnotationError, match=r"selection\.guard_ratio.*new in version 2"):
        parse_annotations(copy.deepcopy(doc))
    doc["version"] = 2
    a = parse_annotations(copy.deepcopy(doc))
    assert a.selection.resolved()["guard_ratio"] == 50.0
    assert a.required_version() == 2
    assert json.loads(a.to_json())["selection"]["guard_ratio"] == 50.0
    for bad in (1.5, 2e30, 0, -10):
        d = copy.deepcopy(doc)
        d["selection"]["guard_ratio"] = bad
        with pytest.raises(AnnotationError, match=r"selection\.guard_ratio"):
            parse_annotations(d)
    del doc["selection"]["guard_ratio"]
    assert parse_annotations(doc).required_version() == 1
