"""Edit propagation (paper, section 4.1) against independent truth."""

from pathlib import Path

import numpy as np
import pytest

from envydepth_usd import selection as sel
from envydepth_usd.selection import engine as eng
from envydepth_usd.selection import final_pass as fp
from envydepth_usd.selection import nodes as nd
from envydepth_usd.selection import operator as op
from envydepth_usd.selection import passes as ps
import paper_filter
import reference_selection as refsel
from envydepth_usd.selection import workgrid as wg
from envydepth_usd.latlong import pixel_directions, great_circle_distance
from envydepth_usd.synthetic import box_room

REPO_ROOT = Path(__file__).resolve().parent.parent


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def brute_force_filter(guide, seeds, sigma_r, sigma_s, iterations, hold):
    """Eq. 7-8 written out with explicit loops over pixel pairs."""
    h, w = seeds.shape
    d = pixel_directions(h, w).reshape(-1, 3)
    g = guide.reshape(-1, guide.shape[2]).astype(np.float64)
    n = h * w
    z = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            delta = great_circle_distance(d[i], d[j])
            z[i, j] = np.exp(-np.sum((g[i] - g[j]) ** 2) / sigma_r) * np.exp(-delta ** 2 / sigma_s)
    s = seeds.reshape(-1).astype(np.float64)
    s0 = s.copy()
    for _ in range(iterations):
        s = np.array([np.dot(z[i], s) / z[i].sum() for i in range(n)])
        if hold:
            s[s0 != 0] = s0[s0 != 0]
    return s.reshape(h, w)


@pytest.mark.parametrize("hold", [False, True])
def test_exact_engine_is_the_papers_filter(hold):
    rng = np.random.default_rng(7)            # results depend on this seed only through the data
    guide = rng.random((6, 12, 3)).astype(np.float32)
    seeds = np.zeros((6, 12))
    seeds[1, 2] = 1
    seeds[4, 9] = -1
    ref = brute_force_filter(guide, seeds, 0.3, 0.5, 5, hold)
    got = sel.propagate_exact(guide, seeds, sigma_r=0.3, sigma_s=0.5, iterations=5, hold_seeds=hold)
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)


def test_the_benchmarks_sparse_reference_is_the_papers_filter():
    # benchmarks/agreement_exact.py measures the engines at 512x256 against
    # the filter with its negligible kernel weights dropped (the dense kernel
    # would take 68 GB). With every weight kept it is propagate_exact, across
    # the seam and at the poles; at its cutoff no binary pixel moves.
    from agreement_reference import exact_sparse
    rng = np.random.default_rng(3)
    guide = (rng.normal(size=(24, 48, 3)) * 0.1).astype(np.float32)
    guide[:, 20:28] += 0.4                           # an edge the range term sees
    seeds = np.zeros((3, 24, 48), np.float32)
    seeds[0, 5, 5] = 1
    seeds[0, 18, 30] = -1
    seeds[1, 0, :] = 1
    seeds[1, 12, :] = -1         # a polar row
    seeds[2, 10, 47] = 1
    seeds[2, 10, 24] = -1      # beside the seam
    ref = paper_filter.propagate_exact(guide, seeds)
    kept = exact_sparse(guide, seeds, cutoff=1e-300)
    np.testing.assert_allclose(kept, ref, rtol=0, atol=2e-6)     # float32 weights
    assert (kept[2][:, 0] > 1e-4).any()                            # reached across the seam
    pruned = exact_sparse(guide, seeds)
    assert 0 < np.abs(pruned - ref).max() < 1e-5
    assert np.array_equal(pruned > 1e-4, ref > 1e-4)
    with pytest.raises(ValueError, match="at most 8 layers"):
        exact_sparse(guide, np.zeros((9, 24, 48), np.float32))


def test_holding_seeds_keeps_a_thin_include_stroke():
    # Uniform probe: only the seeds decide. A thin include line beside a broad
    # exclude band: without holding, the include pixels are averaged away.
    h, w = 32, 64
    guide = np.zeros((h, w, 3), np.float32)
    seeds = np.zeros((h, w))
    seeds[10:22, 20:30] = -1
    seeds[16, 31] = 1
    free = paper_filter.propagate_exact(guide, seeds, iterations=50, hold_seeds=False)
    held = paper_filter.propagate_exact(guide, seeds, iterations=50, hold_seeds=True)
    assert free[16, 31] < 0                      # the stroke the artist painted is lost
    assert held[16, 31] == 1 and (held[seeds < 0] == -1).all()
    assert sel.threshold(held)[16, 31] and not sel.threshold(held)[seeds < 0].any()


def two_region_probe(h, w, boundary_lat_deg=-20.0):
    """Floor (dark) below a latitude, walls (bright) above: known boundary."""
    d = pixel_directions(h, w)
    below = d[..., 1] < np.sin(np.deg2rad(boundary_lat_deg))
    rad = np.where(below[..., None], [0.1, 0.08, 0.05], [0.6, 0.55, 0.5]).astype(np.float32)
    return rad, below


def test_selection_stops_at_an_image_edge():
    rad, truth = two_region_probe(32, 64)
    seeds = np.zeros((32, 64))
    seeds[28, 5:15] = 1
    seeds[10, 30:40] = -1
    got = paper_filter.select_exact(sel.range_guide(rad), seeds)
    assert iou(got, truth) > 0.98


def cases(h, w):
    """(guide, seeds) cases: box room layers, a seam-crossing region, a polar cap."""
    room = box_room()
    rad, _, sid = room.render(h, w, supersample=2)
    out = []
    seeds = np.zeros((3, h, w))
    seeds[0, int(0.85 * h), :] = 1
    seeds[0, h // 2, :] = -1          # floor
    seeds[1, int(0.15 * h), :] = 1
    seeds[1, h // 2, :] = -1          # ceiling
    seeds[2, h // 2, : int(0.45 * w)] = 1
    seeds[2, h // 2, int(0.55 * w):] = 1   # walls, not the window
    seeds[2, int(0.85 * h), :] = -1
    seeds[2, int(0.15 * h), :] = -1
    out.append(("room", sel.range_guide(rad), seeds))
    # A bright patch straddling the u seam and a polar cap, on a dim background.
    d = pixel_directions(h, w)
    patch = (d[..., 2] < -0.8) & (np.abs(d[..., 1]) < 0.4)
    cap = d[..., 1] > 0.85
    r2 = np.full((h, w, 3), 0.2, np.float32)
    r2[patch] = (3.0, 2.5, 2.0)
    r2[cap] = (0.02, 0.03, 0.05)
    s2 = np.zeros((2, h, w))
    s2[0, h // 2, 1] = 1                      # one side of the seam only
    s2[0, h // 2, w // 2] = -1
    s2[1, 1, 3] = 1                           # one side of the pole only
    s2[1, h // 2, w // 2] = -1
    out.append(("seam+pole", sel.range_guide(r2), s2, patch, cap))
    return out


def test_subsampled_engine_front_in_a_flat_region():
    # Where no image edge bounds a selection, its extent is where the include
    # and exclude influences balance at the 1e-4 level: a front in a flat
    # region that any approximation moves by a fraction of its grid pitch.
    # Measured and bounded here, not hidden (see ARCHITECTURE.md).
    _, g, s = cases(48, 96)[0]
    s = s.copy()
    s[2, 24, 32:] = 0                                   # walls stroked on a third only
    for ss, bound in ((0.02, 0.97), (0.08, 0.85)):     # 0.08: a 24-row work grid here
        ex = paper_filter.select_exact(g, s[2], sigma_s=ss)
        fa = sel.select(g, s[2], engine="fast", sigma_s=ss)
        assert iou(ex, fa) >= bound, (ss, iou(ex, fa))


def test_seam_and_pole_regions_select_as_one():
    _, g, s, patch, cap = cases(48, 96)[1]
    got = paper_filter.select_exact(g, s)
    assert iou(got[0], patch) > 0.97
    assert got[0][:, 0].any() and got[0][:, -1].any()   # both sides of the seam
    assert iou(got[1], cap) > 0.97


@pytest.mark.parametrize("sigma_s,work_height", [(0.02, None), (0.02, 32), (0.02, 24),
                                                 (0.08, None)])
def test_subsampled_engine_agrees_with_exact(sigma_s, work_height):
    # (0.02, None) iterates at full resolution (truncated sparse kernel); the
    # others sub-sample and upsample. work_height=32 on 48 rows is a 1.5x
    # factor (cells of one and two rows alternate, and the kernel's deviation
    # is one cell): the room's walls, whose extent is a front between one-row
    # strokes held in part, agree to 0.947 there; the engine itself never
    # sub-samples by less than 2 (see work_shape).
    bound = 0.94 if work_height == 32 else 0.97
    for case in cases(48, 96):
        name, g, s = case[:3]
        ex = paper_filter.select_exact(g, s, sigma_s=sigma_s)
        fa = sel.select(g, s, engine="fast", sigma_s=sigma_s, work_height=work_height)
        for k in range(len(s)):
            assert iou(ex[k], fa[k]) >= bound, (name, k, iou(ex[k], fa[k]))


def test_held_share_of_each_cell_is_its_seeded_fraction():
    # Brute force over the cells: free = unseeded share of the cell's
    # pixels, pinned = sum of the cell's seeds over its pixel count.
    rng = np.random.default_rng(3)
    k, h, w, hc, wc = 2, 30, 60, 8, 16                 # non-integer factors: 3.75
    S0 = rng.choice([-1.0, 0.0, 0.0, 0.0, 1.0], size=(k, h, w)).astype(np.float32)
    S0[1, :15] = 0
    rep, free, pinned = refsel.coarse_samples(S0, hc, wc)
    rows = np.arange(h) * hc // h
    cols = np.arange(w) * wc // w
    for a in range(hc):
        for b in range(wc):
            block = S0[:, rows == a][:, :, cols == b].reshape(k, -1)
            c = a * wc + b
            np.testing.assert_allclose(free[c], (block == 0).mean(axis=1), atol=1e-12)
            np.testing.assert_allclose(pinned[c], block.mean(axis=1), atol=1e-12)
            r, col = divmod(int(rep[c]), w)
            assert rows[r] == a and cols[col] == b          # its own cell's pixel
            if (block != 0).any():
                assert (S0[:, r, col] != 0).any()           # a painted pixel
    np.testing.assert_allclose(refsel.cell_pixel_counts(h, w, hc, wc).reshape(hc, wc).sum(), h * w)


def test_representative_is_the_seeded_pixel_nearest_the_cell_centre():
    # Brute force per cell: the seeded pixel at the least squared distance
    # from the cell's centre, the first in raster order among equals (an
    # even cell size makes equal distances common).
    rng = np.random.default_rng(4)
    for h, hc, wc in ((32, 8, 16), (30, 8, 16)):
        w = 2 * h
        S0 = (rng.random((2, h, w)) < 0.2) * rng.choice([-1.0, 1.0], (2, h, w))
        rep = nd.representatives(S0, hc, wc)[0]
        rows, cols = np.arange(h) * hc // h, np.arange(w) * wc // w
        seeded = (S0 != 0).any(axis=0)
        for a in range(hc):
            for b in range(wc):
                r, c = np.nonzero((rows[:, None] == a) & (cols[None, :] == b) & seeded)
                if not r.size:
                    continue
                d = (r + 0.5 - (a + 0.5) * h / hc) ** 2 + (c + 0.5 - (b + 0.5) * w / wc) ** 2
                best = min(zip(d, r * w + c))[1]
                assert rep[a * wc + b] == best, (h, a, b)


def test_a_layer_keeps_a_stroke_that_shares_cells_with_another_layers():
    # A small include stroke of layer 1 inside the area layer 0's stroke
    # covers: before the held share was per layer, the cells' representative
    # pixels were layer 0's and layer 1 lost its seed on the work grid (its
    # selection was the stroke alone; IoU 0.01 on the room at 256x128).
    h, w = 64, 128
    d = pixel_directions(h, w)
    window = d[..., 2] > 0.9                                        # a bright patch
    rad = np.where(window[..., None], 4.0, 0.2).astype(np.float32)
    g = sel.range_guide(rad)
    seeds = np.zeros((2, h, w))
    seeds[0, 27:37, 56:72] = 1                                      # the patch's middle
    seeds[1, 31:33, 63:65] = 1                                      # inside layer 0's stroke
    ex = paper_filter.select_exact(g, seeds[1])
    assert iou(ex, window) > 0.9
    both = sel.select(g, seeds, work_height=24)
    alone = sel.select(g, seeds[1], work_height=24)
    assert iou(both[1], ex) > 0.9, iou(both[1], ex)
    assert iou(both[1], alone) > 0.97


def test_subsampled_engine_on_a_real_probe_agrees_with_exact(courtyard_exr):
    # The largest size the exact engine takes (64x128); work grids of 48 rows
    # (the default for sigma_s = 0.02) and 32 rows (a 2x sub-sampling).
    from envydepth_usd.probe import read_probe
    from skimage.transform import resize
    h = 64
    p = read_probe(courtyard_exr)
    rad = resize(np.asarray(p.radiance), (h, 2 * h), anti_aliasing=True).astype(np.float32)
    g = sel.range_guide(rad)
    s = np.zeros((2, h, 2 * h))
    s[0, 56, :] = 1
    s[0, 27, :] = -1                         # paving; walls
    s[1, 4, :] = 1
    s[1, 24, 30:77] = -1
    s[1, 56, :] = -1    # porch roof; sky; paving
    ex = paper_filter.select_exact(g, s)
    for wh in (None, 32):
        fa = sel.select(g, s, engine="fast", work_height=wh)
        for k in range(2):
            assert ex[k].sum() > 500
            assert iou(ex[k], fa[k]) >= 0.97, (wh, k, iou(ex[k], fa[k]))


def test_selection_is_deterministic_and_exposure_invariant():
    _, g, s = cases(48, 96)[0]
    rad, _, _ = box_room().render(48, 96, supersample=2)
    a = sel.propagate(sel.range_guide(rad), s)
    b = sel.propagate(sel.range_guide(rad), s)
    c = sel.propagate(sel.range_guide(rad * 8.0), s)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sel.threshold(a), sel.threshold(c))


def test_partition_rule():
    a = np.zeros((3, 4, 8), bool)
    a[0, 0, :4] = True
    a[1, 0, 2:6] = True          # overlaps layer 0 on columns 2-3
    a[2, 3, :] = True
    owner = sel.partition(a)
    assert (owner[0, :4] == 0).all() and (owner[0, 4:6] == 1).all()
    assert (owner[3] == 2).all() and (owner[1:3] == -1).all()
    # no pixel in two layers, every selected pixel owned
    assert ((owner >= 0) == a.any(0)).all()


def test_neighbourhood_pattern_is_the_brute_force_one():
    from envydepth_usd.latlong import pixel_directions
    hc, wc, radius = 12, 24, 0.6
    indptr, indices, dist = wg.regular_neighbourhood(hc, wc, radius)
    d = pixel_directions(hc, wc).reshape(-1, 3)
    ang = np.arctan2(np.linalg.norm(np.cross(d[:, None], d[None]), axis=-1), d @ d.T)
    for i in range(hc * wc):
        got = indices[indptr[i]:indptr[i + 1]]
        want = np.nonzero(ang[i] <= radius + 1e-9)[0]
        assert set(got.tolist()) == set(want.tolist()), i
        np.testing.assert_allclose(np.sort(dist[indptr[i]:indptr[i + 1]]), np.sort(ang[i][want]),
                                   atol=1e-9)


def test_bad_arguments():
    g = np.zeros((4, 8, 3))
    with pytest.raises(ValueError, match="does not match"):
        sel.propagate(g, np.zeros((4, 9)))
    with pytest.raises(ValueError, match="sigma"):
        sel.propagate(g, np.zeros((4, 8)), sigma_r=0)
    with pytest.raises(ValueError, match="small maps"):
        sel.propagate_exact(np.zeros((128, 256, 3)), np.zeros((128, 256)))
    with pytest.raises(ValueError, match="engine"):
        sel.select(g, np.zeros((4, 8)), engine="gpu")


def _boundary(m):
    from scipy import ndimage as ndi
    return m & ~ndi.binary_erosion(m, border_value=1)


def test_full_resolution_boundaries_follow_image_edges():
    """At 1024x512, >= 95% of each selection's boundary pixels lie within
    2 px of the true region boundary (known from the synthetic geometry)."""
    from scipy import ndimage as ndi
    from envydepth_usd.annotations import parse_annotations
    from envydepth_usd.strokes import rasterize_strokes
    h, w = 512, 1024
    room = box_room()
    rad, _, sid = room.render(h, w)
    ann = parse_annotations(synthetic_room_doc(room))
    seeds = np.stack([rasterize_strokes(l.strokes, h, w) for l in ann.layers])
    got = sel.threshold(sel.propagate(sel.range_guide(rad), seeds))
    window = (sid >= 2) & (rad[..., 0] > 20)
    lamp = (sid == 1) & (rad[..., 0] > 40)
    truths = {"window": window, "lamp": lamp, "floor": sid == 0,
              "ceiling": (sid == 1) & ~lamp, "walls": (sid >= 2) & ~window}
    for k, lay in enumerate(ann.layers):
        if lay.name not in truths:
            continue
        # the distance to the true boundary, across the seam too (wrap by tiling)
        tb = np.tile(_boundary(truths[lay.name]), (1, 3))
        dist = ndi.distance_transform_edt(~tb)[:, w:2 * w]
        sb = _boundary(got[k])
        assert sb.sum() > 50
        assert (dist[sb] <= 2).mean() >= 0.95, (lay.name, (dist[sb] <= 2).mean())


def synthetic_room_doc(room):
    from envydepth_usd.synthetic import room_annotation
    return room_annotation(room, window_distance=3.0)


def test_subsampled_engine_seam_and_pole_at_full_resolution():
    _, g, s, patch, cap = cases(256, 512)[1]
    got = sel.select(g, s, engine="fast")
    assert iou(got[0], patch) > 0.97
    assert got[0][:, 0].any() and got[0][:, -1].any()
    assert iou(got[1], cap) > 0.97


def test_spatial_kernel_is_great_circle_near_the_pole():
    # One pass from one seed near the north pole reaches exactly the pixels
    # within the kernel's great-circle radius: across the pole, and not along
    # the whole top rows as a pixel-distance kernel would.
    h, w = 48, 96
    guide = np.zeros((h, w, 3), np.float32)
    seeds = np.zeros((h, w))
    seeds[1, 10] = 1
    one = sel.propagate(guide, seeds, iterations=1, hold_seeds=False)
    d = pixel_directions(h, w)
    ang = great_circle_distance(d, d[1, 10])
    radius = op.TRUNCATION * np.sqrt(0.02 / 2)
    reached = one > 0
    np.testing.assert_array_equal(reached, ang <= radius + 1e-9)
    assert reached[0, 10 + w // 2]                 # across the pole
    assert not reached[h // 2].any()               # but not down to the equator


def test_expected_range_weight_is_the_monte_carlo_mean():
    # Independent truth: sample the two cells' pixels and average the weight.
    rng = np.random.default_rng(3)
    a, b = np.array([0.1, 0.2, -0.1]), np.array([0.3, 0.1, 0.0])
    for va, vb in ((0.0, 0.0), (0.01, 0.0), (0.02, 0.03)):
        x = a + np.sqrt(va) * rng.standard_normal((400_000, 3))
        y = b + np.sqrt(vb) * rng.standard_normal((400_000, 3))
        mc = np.exp(-((x - y) ** 2).sum(1) / 0.05).mean()
        got = np.exp(refsel.log_expected_range_weight(((a - b) ** 2).sum(), va + vb, 0.05, 3))
        assert got == pytest.approx(mc, rel=0.01), (va, vb)


def test_cell_modes_are_the_brute_force_ones():
    # Per cell, written out: the fine pixels within MODE_WINDOW * sigma_r of
    # the cell's sample, their mean and their per-channel variance averaged
    # over channels.
    rng = np.random.default_rng(4)
    h, w, hc, wc, sr = 40, 80, 8, 16, 0.05
    g = rng.normal(0.0, 0.15, (h, w, 3)).astype(np.float32)
    g[:, :30] += 2.0                                # an edge: a second mode
    rep = rng.integers(0, h * w, hc * wc)
    # each cell's sample must lie in the cell: draw it inside
    r, c = np.divmod(np.arange(hc * wc), wc)
    rep = ((r * (h // hc) + rng.integers(0, h // hc, hc * wc)) * w
           + c * (w // wc) + rng.integers(0, w // wc, hc * wc))
    gc = g.reshape(-1, 3)[rep]
    modes, got = nd.cell_modes(g, gc, hc, wc, sr)
    for cell in range(hc * wc):
        a, b = divmod(cell, wc)
        px = g[a * h // hc:(a + 1) * h // hc, b * w // wc:(b + 1) * w // wc].reshape(-1, 3)
        same = px[((px - gc[cell]) ** 2).sum(1) <= nd.MODE_WINDOW * sr]
        assert got[cell] == pytest.approx(same.var(axis=0).mean(), rel=1e-4, abs=1e-7), cell
        np.testing.assert_allclose(modes[cell], same.mean(axis=0), atol=1e-5)
    # cells straddling the edge are not counted as textured by it
    edge = [a * wc + 30 * wc // w for a in range(hc)]
    assert got[edge].max() < 0.1


def test_texture_aware_cell_weights_are_the_pixel_pair_average():
    # Independent truth, brute force: the paper's filter links two cells of
    # a textured region through the average range weight of all their pixel
    # pairs. One sample per cell gets that wrong at random; the texture-aware
    # weight (the cells' mode means and variances) is close.
    rng = np.random.default_rng(7)
    h, w, hc, wc, sr = 32, 64, 8, 16, 0.05
    g = rng.normal(0.0, 0.1, (h, w, 3)).astype(np.float32)
    r, c = np.divmod(np.arange(hc * wc), wc)
    rep = (r * 4 + 2) * w + c * 4 + 2
    gc = g.reshape(-1, 3)[rep].astype(np.float64)
    modes, v = nd.cell_modes(g, gc, hc, wc, sr)
    err_plain, err_tex = [], []
    for a in range(hc):
        for b in range(wc - 1):
            i, j = a * wc + b, a * wc + b + 1          # horizontal neighbours
            pi = g[4 * a:4 * a + 4, 4 * b:4 * b + 4].reshape(-1, 3)
            pj = g[4 * a:4 * a + 4, 4 * b + 4:4 * b + 8].reshape(-1, 3)
            truth = np.log(np.exp(-((pi[:, None] - pj[None]) ** 2).sum(-1) / sr).mean())
            d2 = ((gc[i] - gc[j]) ** 2).sum()
            err_plain.append(abs(-d2 / sr - truth))
            dm = ((modes[i] - modes[j]) ** 2).sum()
            err_tex.append(abs(refsel.log_expected_range_weight(dm, v[i] + v[j], sr, 3) - truth))
    # measured: median |log error| 0.047 against 0.49 for the samples alone
    assert np.median(err_tex) < 0.15 * np.median(err_plain), (np.median(err_tex), np.median(err_plain))


def test_upsampling_finds_a_feature_smaller_than_a_cell():
    # A 3x3-pixel bright patch whose only coarse sample lies outside the
    # 2x2 taps of its edge pixels: those pixels look further and take the
    # patch's value, not the background's.
    hc, wc, h, w = 8, 16, 64, 128
    guide = np.zeros((h, w, 3), np.float32)
    gc = np.zeros((hc * wc, 3), np.float32)
    S = np.zeros((hc * wc, 1))
    cell = 3 * wc + 5
    gc[cell] = 2.0
    S[cell] = 1.0
    guide[28:31, 44:47] = 2.0                       # cell (3, 5) spans rows 24-31, cols 40-47
    out = refsel.jbu(S, gc, guide, hc, wc, 0.05)[0]
    np.testing.assert_allclose(out[28:31, 44:47], 1.0, atol=1e-3)
    assert out[guide[..., 0] == 0].max() < 1e-3


def _random_further_nodes(rng, n, further):
    """Further nodes numbered as cell_nodes numbers them: rank by rank, in
    cell order, a cell's third node only where it has a second."""
    extra = np.full((further, n), -1)
    has = np.ones(n, bool)
    n_nodes = n
    for x in extra:
        has &= rng.random(n) < 0.5
        x[has] = n_nodes + np.arange(has.sum())
        n_nodes += has.sum()
    return extra, n_nodes


def brute_force_node_pairs(hc, wc, radius, extra):
    """(row, col, cell distance) of every node pair of neighbouring cells."""
    indptr, indices, dist = wg.regular_neighbourhood(hc, wc, radius)
    rows = np.repeat(np.arange(hc * wc), np.diff(indptr))
    pairs = []
    for a, b, dd in zip(rows, indices, dist):
        for x in (a, *extra[:, a]):
            for y in (b, *extra[:, b]):
                if x >= 0 and y >= 0:
                    pairs.append((int(x), int(y), float(dd)))
    return pairs


@pytest.mark.parametrize("further", [1, 2])
def test_node_pairs_are_every_pair_of_nodes_of_neighbouring_cells(further):
    # Brute force: for each pair of neighbouring cells, every node of one
    # with every node of the other, at the cells' distance; nothing pruned
    # (prune=0), plain range weights, so each weight can be checked too.
    rng = np.random.default_rng(5)
    hc, wc = 6, 12
    extra, n_nodes = _random_further_nodes(rng, hc * wc, further)
    sigma_s = 2 * (0.9 / op.TRUNCATION) ** 2                 # a 0.9 rad reach
    g = rng.normal(size=(n_nodes, 3)) * 0.1
    P = op.work_operator(g, hc, wc, 0.05, sigma_s, extra=extra, prune=0.0)
    want = brute_force_node_pairs(hc, wc, 0.9, extra)
    P = P.tocoo()
    assert P.shape == (n_nodes, n_nodes) and P.nnz == len(want)
    assert set(zip(P.row.tolist(), P.col.tolist())) == {(x, y) for x, y, _ in want}
    s_eff = op.calibrated_sigma_s(hc, wc, 0.9, sigma_s)
    z = {(x, y): np.exp(-((g[x] - g[y]) ** 2).sum() / 0.05 - dd ** 2 / s_eff)
         for x, y, dd in want}
    rowsum = np.zeros(n_nodes)
    for (x, _), v in z.items():
        rowsum[x] += v
    for x, y, v in zip(P.row, P.col, P.data):
        assert abs(v - z[x, y] / rowsum[x]) <= 1e-12


def test_final_pass_is_the_brute_force_pixel_node_sum():
    # The final pass written out pair by pair: each pixel against every node
    # of the cells whose centre lies within reach of its own cell's centre,
    # weighed by mass * expected range weight * exp(-arc^2 / sigma_s), then
    # the pixel's own inertia over T passes from its start value. (A 2x
    # sub-sampled grid at the engine's pitch, sigma_s / 2 = 0.1^2.)
    rng = np.random.default_rng(3)
    h, w, hc, wc = 96, 192, 48, 96
    sr, ss, T = 0.05, 0.02, 200
    rad = np.exp(rng.normal(size=(h, w, 3)) * 0.3).astype(np.float32)
    rad[30, 60:90] = 30.0                                 # a feature under a cell high
    g = sel.range_guide(rad)
    seeds = np.zeros((2, h, w), np.float32)
    seeds[0, 30, 62:70] = 1
    seeds[0, 75, :] = -1
    seeds[1, 9, :] = 1
    rep = nd.representatives(seeds, hc, wc)[0]
    extra, node_rep, modes, var, mass, free, pinned = nd.cell_nodes(g, seeds, rep, hc, wc, sr)
    second = extra[0]
    assert (second >= 0).sum() > wc / 2                   # second nodes on the feature
    S = rng.uniform(-1, 1, size=(len(modes), 2))
    pixels = np.r_[rng.choice(h * w, 150, replace=False), 30 * w + np.arange(60, 90)]
    start = seeds.reshape(2, -1)[:, pixels]
    got = fp.final_pass(S, node_rep, modes, var, mass, extra, g, hc, wc, sr, ss,
                          pixels, T, start)
    d = pixel_directions(h, w).reshape(-1, 3)
    centre = pixel_directions(hc, wc).reshape(-1, 3)
    reach = fp.FINAL_PASS_REACH * np.sqrt(ss / 2) + fp.FINAL_PASS_MARGIN * np.pi / hc
    node_cell = np.r_[np.arange(hc * wc), np.flatnonzero(second >= 0)]
    assert len(extra) == 1                                # (two nodes a cell at most)
    flat = g.reshape(-1, 3)
    for n_i, i in enumerate(pixels):
        r, c = divmod(int(i), w)
        own = (r * hc // h) * wc + c * wc // w
        near = great_circle_distance(centre[own], centre[node_cell]) <= reach
        D = sr + 2 * var[near]
        range_w = (sr / D) ** 1.5 * np.exp(-((flat[i] - modes[near]) ** 2).sum(1) / D)
        arc = great_circle_distance(d[i], d[node_rep[near]])
        wgt = mass[near] * range_w * np.exp(-arc ** 2 / ss)
        f = (wgt[:, None] * S[near]).sum(0) / wgt.sum()
        want = f + (1 + wgt.sum()) ** -T * (start[:, n_i] - f)
        # (the pass uses the chord for the arc, 0.6% apart in weight at 3 sigma)
        np.testing.assert_allclose(got[n_i], want, rtol=1e-2, atol=1e-3)


def test_a_pixel_unlike_every_node_stays_at_its_start():
    # The paper's filter gives every pixel weight 1 for itself: a pixel whose
    # weights to all others sum to a << 1/T barely moves in T passes, where a
    # normalised blend of its neighbours would take their value outright.
    h, w, hc, wc = 32, 64, 8, 16
    rad = np.full((h, w, 3), 0.5, np.float32)
    rad[5, 5] = 1e4                                       # one pixel, like nothing else
    g = sel.range_guide(rad)
    seeds = np.zeros((1, h, w), np.float32)
    seeds[0, 20, :] = 1
    rep = nd.representatives(seeds, hc, wc)[0]
    extra, node_rep, modes, var, mass, free, pinned = nd.cell_nodes(g, seeds, rep, hc, wc, 0.05)
    S = np.ones((len(modes), 1))
    out = fp.final_pass(S, node_rep, modes, var, mass, extra, g, hc, wc, 0.05, 0.02,
                          np.array([5 * w + 5, 5 * w + 30]), 200)
    assert abs(out[0, 0]) < 1e-6                          # stays at 0
    assert out[1, 0] == pytest.approx(1.0, abs=1e-6)      # an ordinary pixel: the blend


@pytest.mark.parametrize("engine", ["fast", "fine"])
def test_lamps_smaller_than_a_cell_agree_with_the_papers_filter(interior_exr, engine):
    # The interior's ceiling spots are 1-3 px at 128x64; sub-sampled onto a
    # 32x64 grid, each cell holds a lamp pixel or two among the ceiling's.
    # Seeded on three lamps, the paper's filter selects those and the others
    # like them; the full-resolution final pass must find the same pixels
    # (a joint bilateral upsampling of the nodes gave IoU 0.78 here).
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.probe import read_probe
    from envydepth_usd.strokes import rasterize_strokes
    from skimage.transform import resize
    h = 64
    rad = resize(np.asarray(read_probe(interior_exr).radiance), (h, 2 * h), order=1,
                 anti_aliasing=True).astype(np.float32)
    ann = load_annotations(REPO_ROOT / "benchmarks" / "annotations" / "interior.json")
    lamps = next(layer for layer in ann.layers if layer.name == "lamps")
    seeds = rasterize_strokes(lamps.strokes, h, 2 * h)[None]
    g = sel.range_guide(rad)
    exact = paper_filter.select_exact(g, seeds)[0]
    got = sel.select(g, seeds, work_height=32, engine=engine)[0]
    assert exact.sum() > (seeds > 0).sum()                # the filter found more lamp pixels
    assert iou(exact, got) >= 0.97, iou(exact, got)


def test_skipping_the_final_pass_away_from_boundaries(courtyard_exr):
    # With epsilon given, the last pass is taken at full resolution only
    # where the nearest nodes straddle epsilon; select() is exactly that
    # result thresholded, and it agrees with the pass taken everywhere.
    from envydepth_usd.probe import read_probe
    from skimage.transform import resize
    h = 256
    rad = resize(np.asarray(read_probe(courtyard_exr).radiance), (h, 2 * h),
                 anti_aliasing=True).astype(np.float32)
    g = sel.range_guide(rad)
    s = np.zeros((2, h, 2 * h), np.float32)
    s[0, 224, :] = 1
    s[0, 108, :] = -1
    s[1, 16, :] = 1
    s[1, 96, 120:300] = -1
    s[1, 224, :] = -1
    full = sel.propagate(g, s)
    quick = sel.propagate(g, s, epsilon=1e-4)
    assert (full != quick).any()                    # the skip did skip something
    np.testing.assert_array_equal(sel.select(g, s), quick > 1e-4)
    np.testing.assert_array_equal(sel.select(g, s, epsilon=0.3),
                                  sel.propagate(g, s, epsilon=0.3) > 0.3)
    a, b = full > 1e-4, quick > 1e-4
    for j in range(2):
        assert (a[j] & b[j]).sum() / (a[j] | b[j]).sum() > 0.995
    assert (a != b).mean() < 1e-3


def test_a_cell_of_three_colours_gets_three_nodes_when_allowed():
    # A two-pixel band of alternately bright and dark columns through
    # 4x4-pixel cells on a flat background: each of those cells holds three
    # modes of 8, 4 and 4 pixels. With up to three nodes a cell, each mode
    # is a node of its own, weighing its pixels; with two (the default), one
    # of the band's colours is the second node and the other's pixels count
    # with the nearer sample, the background's.
    h, w, hc, wc = 64, 128, 16, 32
    rad = np.full((h, w, 3), 0.2, np.float32)
    rad[29:31, ::2] = 5.0                      # rows 29-30, even columns: bright
    rad[29:31, 1::2] = 0.01                    # odd columns: dark
    g = sel.range_guide(rad)
    seeds = np.zeros((1, h, w), np.float32)
    seeds[0, 10, 10:14] = 1
    rep, _, _ = refsel.coarse_samples(seeds, hc, wc)
    n = hc * wc
    extra, node_rep, modes, variance, mass, free, pinned = nd.cell_nodes(
        g, seeds, rep, hc, wc, 0.05, max_nodes=3)
    assert extra.shape == (2, n)
    line = np.arange(n) // wc == 29 // 4
    assert np.array_equal(extra[0] >= 0, line) and np.array_equal(extra[1] >= 0, line)
    cells = np.flatnonzero(line)
    nodes = np.stack([cells, extra[0, cells], extra[1, cells]])
    colour = np.round(g.reshape(-1, 3)[node_rep[nodes], 0], 3)
    want = np.round(g[[0, 29, 29], [0, 0, 1], 0], 3)           # background, bright, dark
    assert all(sorted(colour[:, i]) == sorted(want) for i in range(cells.size))
    np.testing.assert_allclose(np.sort(mass[nodes], axis=0), [[4.0] * wc, [4.0] * wc, [8.0] * wc])
    np.testing.assert_allclose(mass.sum(), h * w)
    np.testing.assert_allclose(variance[nodes], 0.0, atol=1e-9)  # each node is one colour
    two = nd.cell_nodes(g, seeds, rep, hc, wc, 0.05, max_nodes=2)
    assert two[0].shape == (1, n) and np.array_equal(two[0][0] >= 0, line)
    np.testing.assert_allclose(np.sort(two[4][np.stack([cells, two[0][0, cells]])], axis=0),
                               [[4.0] * wc, [12.0] * wc])
    one = nd.cell_nodes(g, seeds, rep, hc, wc, 0.05, max_nodes=1)
    assert one[0].shape == (0, n) and len(one[1]) == n


def test_grey_two_point_weight_is_the_mean_over_pixel_pairs():
    # Each node's pixels written out: along the grey axis two halves at its
    # mean +- sd; across it, normal (sampled). The brute-force mean of the
    # pair weights over them is the closed form.
    rng = np.random.default_rng(11)
    sr, C = 0.05, 3
    u = np.ones(C) / np.sqrt(C)
    basis = np.linalg.qr(np.c_[u, rng.normal(size=(C, C - 1))])[0][:, 1:]   # across u
    for _ in range(6):
        a, b = rng.normal(size=C) * 0.2, rng.normal(size=C) * 0.2
        sa, sb = rng.uniform(0, 0.15, size=2)
        va, vb = rng.uniform(0, 0.004, size=2)
        m = 100_000
        xa = a + np.where(rng.random(m) < 0.5, sa, -sa)[:, None] * u \
            + (rng.normal(size=(m, C - 1)) * np.sqrt(va)) @ basis.T
        xb = b + np.where(rng.random(m) < 0.5, sb, -sb)[:, None] * u \
            + (rng.normal(size=(m, C - 1)) * np.sqrt(vb)) @ basis.T
        truth = np.log(np.exp(-((xa - xb) ** 2).sum(1) / sr).mean())
        got = refsel.log_grey_two_point_weight(((a - b) ** 2).sum(), (a - b) @ u, sa, sb,
                                            va + vb, sr, C)
        assert abs(float(got) - truth) < 0.02 + 0.005 * abs(truth), (got, truth)
    # no spread across: exactly the mean over the four pairs of grey points
    a, b = np.array([0.1, 0.1, 0.1]), np.array([0.3, 0.3, 0.3])
    pairs = [np.exp(-(((a + i * 0.05 * u) - (b + j * 0.02 * u)) ** 2).sum() / sr)
             for i in (-1, 1) for j in (-1, 1)]
    got = refsel.log_grey_two_point_weight(((a - b) ** 2).sum(), (a - b) @ u, 0.05, 0.02, 0.0, sr, C)
    np.testing.assert_allclose(float(got), np.log(np.mean(pairs)), rtol=1e-5)


def test_node_variance_along_the_grey_axis():
    # A cell whose pixels differ in brightness only: all their variance is
    # along the grey axis (3 var(t) for g = base + t (1, 1, 1)); one whose
    # pixels differ in hue only: none of it.
    h, w, hc, wc = 64, 128, 16, 32
    rng = np.random.default_rng(2)
    g = np.zeros((h, w, 3), np.float32)
    t = rng.uniform(-0.05, 0.05, size=(h, w // 2)).astype(np.float32)
    g[:, : w // 2] = -0.5 + t[..., None]                                # brightness
    hue = rng.uniform(-0.05, 0.05, size=(h, w // 2)).astype(np.float32)
    g[:, w // 2:, 0] = hue
    g[:, w // 2:, 1] = -hue                    # hue, same grey
    seeds = np.zeros((1, h, w), np.float32)
    seeds[0, 5, 5] = 1
    rep, _, _ = refsel.coarse_samples(seeds, hc, wc)
    extra, node_rep, modes, var, mass, free, pinned = nd.cell_nodes(
        g, seeds, rep, hc, wc, 0.05, grey_axis=True)
    assert var.shape == (hc * wc + (extra >= 0).sum(), 2)
    left = (np.arange(hc * wc) % wc) < wc // 2
    cells = np.arange(hc * wc)
    np.testing.assert_allclose(var[cells[left], 1], 0.0, atol=1e-7)
    np.testing.assert_allclose(np.median(var[cells[left], 0]), 3 * 0.1 ** 2 / 12, rtol=0.25)
    np.testing.assert_allclose(var[cells[~left], 0], 0.0, atol=1e-7)
    assert np.median(var[cells[~left], 1]) > 1e-4
    # the same total as without the split
    iso = nd.cell_nodes(g, seeds, rep, hc, wc, 0.05)[3]
    np.testing.assert_allclose(var[:, 0] + 2 * var[:, 1], 3 * iso, rtol=1e-6, atol=1e-9)


def test_a_nodes_texture_is_read_over_its_texture_window():
    # One node a cell (max_nodes=1), every cell the same four grey levels
    # about its sample: 0 (the sample), 0.1 (in the 1 sigma_r mode: 3 *
    # 0.01 <= 0.05), 0.2 (outside it but within 3 sigma_r: 0.12 <= 0.15) and
    # 0.5 (beyond both: 0.75). The node's mean and variance are those of the
    # levels within the window; its mass counts all four.
    h, w, hc, wc = 16, 32, 4, 8
    levels = np.array([0.0, 0.1, 0.2, 0.5], np.float32)
    g = np.zeros((h, w, 3), np.float32)
    g[...] = levels[(np.arange(h)[:, None] + 2 * np.arange(w)[None, :] + 2) % 4][..., None]
    seeds = np.zeros((1, h, w), np.float32)
    rs, cs = refsel.subsample_rows_cols(h, w, hc, wc)
    assert (g[rs][:, cs, 0] == 0.0).all()                     # every sample at level 0
    rep = (rs[:, None] * w + cs[None, :]).ravel()
    for window, inside in ((None, [0.0, 0.1]), (3.0, [0.0, 0.1, 0.2])):
        _, _, modes, var, mass, _, _ = nd.cell_nodes(
            g, seeds, rep, hc, wc, 0.05, samples_per_cell=4, max_nodes=1, mode_window=1.0,
            texture_window=window)
        np.testing.assert_allclose(modes[:, 0], np.mean(inside), atol=1e-6)
        np.testing.assert_allclose(var, np.var(inside), atol=1e-7)   # per channel
        np.testing.assert_allclose(mass, 16.0)
    assert nd.NODE_MODELS["fine"].texture_window == nd.MODE_WINDOW


def test_fine_nodes_let_an_anti_aliased_edge_through_as_the_filter_does():
    # benchmarks/edge_leak.py's hardest case: a band one grey step 0.6 away,
    # its edges blurred 0.7 px, between an include and an exclude stroke.
    # Through the blend the paper's filter leaks 7.5e-5 to the band's centre;
    # the fast node model lets through an eighth of that and loses a third
    # of the selection, the fine one agrees.
    from agreement_reference import band_probe
    guide, seeds = band_probe(0.7, 0.6)
    exact = paper_filter.propagate_exact(guide, seeds)[0]
    fast = sel.propagate(guide, seeds, work_height=32, nodes="fast")[0]
    fine = sel.propagate(guide, seeds, work_height=32, nodes="fine")[0]

    def iou(a, b):
        return ((a > 1e-4) & (b > 1e-4)).sum() / ((a > 1e-4) | (b > 1e-4)).sum()
    assert fast[32, 64] / exact[32, 64] < 0.2 and iou(fast, exact) < 0.7
    assert 0.6 < fine[32, 64] / exact[32, 64] < 1.5 and iou(fine, exact) > 0.9
    assert np.array_equal(sel.select(guide, seeds, engine="fine", work_height=32),
                          sel.propagate(guide, seeds, work_height=32, nodes="fine",
                                        epsilon=1e-4) > 1e-4)
    with pytest.raises(ValueError, match="node model"):
        sel.propagate(guide, seeds, work_height=32, nodes="coarse")


def test_cells_holding_a_feature_smaller_than_a_cell_get_a_second_node():
    # A one-pixel bright line through 4x4-pixel cells: a quarter of each of
    # those cells lies outside its sample's mode, so exactly those cells get
    # a second node, sampled on the line, weighing its four pixels.
    h, w, hc, wc = 64, 128, 16, 32
    rad = np.full((h, w, 3), 0.2, np.float32)
    rad[30] = 5.0
    g = sel.range_guide(rad)
    seeds = np.zeros((1, h, w), np.float32)
    seeds[0, 30, 8:16] = 1                       # on the line, two whole cells
    seeds[0, 10, 10:14] = -1                     # on the background
    rep, _, _ = refsel.coarse_samples(seeds, hc, wc)
    extra, node_rep, modes, variance, mass, free, pinned = nd.cell_nodes(
        g, seeds, rep, hc, wc, 0.05)
    assert extra.shape == (1, hc * wc)
    second = extra[0]
    cells = np.flatnonzero(second >= 0)
    assert set(cells // wc) == {30 // 4} and cells.size == wc
    on_line = node_rep // w == 30
    assert (on_line[cells] ^ on_line[second[cells]]).all()   # one node of each on the line
    line_node = np.where(on_line[cells], cells, second[cells])
    rest_node = np.where(on_line[cells], second[cells], cells)
    np.testing.assert_allclose(mass[line_node], 4.0)
    np.testing.assert_allclose(mass[rest_node], 12.0)
    np.testing.assert_allclose(mass.sum(), h * w)
    # the include stroke on the line pins the line's nodes only (a quarter
    # of a cell per stroke pixel row: all four pixels of the line node)
    hit = pinned[:, 0] > 0
    assert hit.any() and on_line[hit].all()
    np.testing.assert_allclose(pinned[hit, 0], 1.0)
    assert (pinned[:, 0] < 0).any() and not on_line[pinned[:, 0] < 0].any()


def _fine_work_problem(probe_exr, k=3, h=200):
    """A real probe's fine-model operator and holding on the default work
    grid, with k layers of horizontal strokes."""
    from envydepth_usd.probe import read_probe
    from skimage.transform import resize
    p = read_probe(probe_exr)
    rad = resize(np.asarray(p.radiance), (h, 2 * h), anti_aliasing=True).astype(np.float32)
    g = sel.range_guide(rad)
    s0 = np.zeros((k, h, 2 * h), dtype=np.float32)
    rows = np.linspace(0.15, 0.85, k + 1)
    for i in range(k):
        s0[i, int(rows[i] * h), 40:200] = 1
        s0[i, int(rows[i + 1] * h), 200:360] = -1
    hc, wc = eng.work_shape(h, 2 * h, 0.02)
    rep = nd.representatives(s0, hc, wc)[0]
    m = nd.NODE_MODELS["fine"]
    extra, _, modes, var, mass, free, pinned = nd.cell_nodes(
        g, s0, rep, hc, wc, 0.05, max_nodes=m.max_nodes, mode_window=m.mode_window,
        grey_axis=m.grey_axis)
    P, measure = op.work_operator(modes, hc, wc, 0.05, 0.02, var, mass, extra,
                                   prune=m.prune, with_measure=True)
    return P, measure, free, pinned


def test_operator_is_self_adjoint_under_its_measure(courtyard_exr):
    # What the Krylov passes rest on: diag(measure) P symmetric, rows
    # stochastic, pruning symmetric (the pattern is its own transpose).
    P, measure, _, _ = _fine_work_problem(courtyard_exr, k=1)
    A = P.multiply(measure[:, None]).tocsr()
    assert abs(A - A.T).max() <= 1e-12 * abs(A).max()
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    pattern = (P != 0).astype(np.int8)
    assert (pattern != pattern.T).nnz == 0
    assert P.nnz < P.shape[0] * 400                  # the neighbourhood, not dense


def test_krylov_passes_are_the_passes(courtyard_exr):
    # Truth: the 199 passes themselves. Also: a layer's result does not
    # depend on the layers run beside it (beyond rounding), a layer without seeds stays zero,
    # and the Krylov method takes far fewer products than passes.
    P, measure, free, pinned = _fine_work_problem(courtyard_exr, k=3)
    free = np.c_[free, np.ones(len(free))]
    pinned = np.c_[pinned, np.zeros(len(pinned))]      # a fourth layer, unseeded
    ref = ps.iterate(P, pinned.copy(), free, pinned, 199)
    products = []
    product = ps.product

    def counted(P_, S_, blocks=None):
        products.append(1)
        return product(P_, S_, blocks)

    ps.product = counted
    try:
        got = ps.run_passes(P, pinned.copy(), free, pinned, 199, measure)
    finally:
        ps.product = product
    assert np.abs(got - ref).max() < 1e-8
    assert ((got > 1e-4) == (ref > 1e-4)).all()
    assert (got[:, 3] == 0).all()
    assert len(products) < 100, len(products)
    alone = ps.run_passes(P, pinned[:, 1:2].copy(), free[:, 1:2], pinned[:, 1:2], 199, measure)
    np.testing.assert_allclose(alone[:, 0], got[:, 1], rtol=0, atol=1e-12)   # to rounding
    # few passes, or no measure: the passes are run as they are
    np.testing.assert_array_equal(ps.run_passes(P, pinned.copy(), free, pinned, 10, measure),
                                  ps.iterate(P, pinned.copy(), free, pinned, 10))


def numpy_work_operator(gc, hc, wc, sigma_r, sigma_s, variance=None, mass=None, extra=None,
                        prune=op.PRUNE):
    """The work operator (eq. 7-8 on the nodes) in numpy, pair by pair,
    from the cell pattern of regular_neighbourhood (tested against brute force)
    and the range
    weights of log_expected_range_weight / log_grey_two_point_weight (each
    tested against brute force): the reference of the compiled one."""
    radius = float(op.TRUNCATION * np.sqrt(sigma_s / 2.0))
    indptr, indices, dist = wg.regular_neighbourhood(hc, wc, radius)
    n = len(gc)
    rows = np.repeat(np.arange(hc * wc), np.diff(indptr))
    indices, dist = np.asarray(indices), np.asarray(dist)
    if extra is not None:
        # every node of a cell with every node of each neighbouring cell
        ranks = np.concatenate([np.arange(hc * wc)[None], np.atleast_2d(extra)])
        r, c, d = [], [], []
        for x in ranks:
            for y in ranks:
                ok = (x[rows] >= 0) & (y[indices] >= 0)
                r.append(x[rows][ok])
                c.append(y[indices][ok])
                d.append(dist[ok])
        rows, indices, dist = np.concatenate(r), np.concatenate(c), np.concatenate(d)
    g = np.asarray(gc, dtype=np.float64)
    diff = g[rows] - g[indices]
    gd2 = (diff * diff).sum(1)
    nch = g.shape[1]
    if variance is None:
        log_range = -gd2 / sigma_r
    elif np.ndim(variance) == 2:
        v = np.asarray(variance, dtype=np.float64)
        sd = np.sqrt(v[:, 0])
        log_range = refsel.log_grey_two_point_weight(gd2, diff.sum(1) / np.sqrt(nch), sd[rows],
                                                  sd[indices], v[rows, 1] + v[indices, 1],
                                                  sigma_r, nch).astype(np.float64)
    else:
        v = np.asarray(variance, dtype=np.float64)
        log_range = refsel.log_expected_range_weight(gd2, v[rows] + v[indices], sigma_r, nch)
    s_eff = op.calibrated_sigma_s(hc, wc, radius, float(sigma_s))
    raw = np.exp(log_range - dist ** 2 / s_eff)
    m = np.ones(n) if mass is None else np.asarray(mass, dtype=np.float64)
    d = np.bincount(rows, weights=raw * m[indices], minlength=n)
    keep = raw * np.sqrt(m[rows] / d[rows]) * np.sqrt(m[indices] / d[indices]) >= prune
    rows, indices, raw = rows[keep], indices[keep], raw[keep]
    import scipy.sparse as sp
    W = sp.csr_matrix((raw * m[indices], (rows, indices)), shape=(n, n))
    d = np.asarray(W.sum(axis=1)).ravel()
    return sp.diags(1.0 / d) @ W, d * m


@pytest.mark.parametrize("model", ["plain", "fast", "fine", "fine, four channels"])
def test_work_operator_is_the_numpy_statement(courtyard_exr, model):
    # The compiled pair loop against the same weights written with numpy
    # arrays (the two-point weight in float32 there: 1e-5 relative); four
    # channels take the loop's general branch, not its RGB one.
    from envydepth_usd.probe import read_probe
    from skimage.transform import resize
    h = 120
    p = read_probe(courtyard_exr)
    rad = resize(np.asarray(p.radiance), (h, 2 * h), anti_aliasing=True).astype(np.float32)
    g = sel.range_guide(rad)
    if model.endswith("four channels"):
        g = np.concatenate([g, g[..., :1] - g[..., 2:]], axis=2)
        model = "fine"
    s0 = np.zeros((1, h, 2 * h), np.float32)
    s0[0, 100, :] = 1
    hc, wc = 24, 48
    if model == "plain":
        gc = g[::5, ::5].reshape(-1, 3)
        args = (gc, hc, wc, 0.05, 0.02)
        kwargs = {}
    else:
        m = nd.NODE_MODELS[model]
        rep = nd.representatives(s0, hc, wc)[0]
        extra, _, modes, var, mass, _, _ = nd.cell_nodes(
            g, s0, rep, hc, wc, 0.05, max_nodes=m.max_nodes, mode_window=m.mode_window,
            grey_axis=m.grey_axis)
        assert (extra >= 0).sum() > 50                   # further nodes to link
        args = (modes, hc, wc, 0.05, 0.02, var, mass, extra)
        kwargs = {"prune": m.prune}
    P, measure = op.work_operator(*args, with_measure=True, **kwargs)
    ref, ref_measure = numpy_work_operator(*args, **kwargs)
    tol = 1e-5 if model == "fine" else 1e-12
    diff = abs(P - ref)
    assert diff.max() <= tol * abs(ref).max() + 1e-15
    assert (P != 0).nnz == (ref != 0).nnz
    np.testing.assert_allclose(measure, ref_measure, rtol=tol)


@pytest.mark.parametrize("model", ["plain", "fast", "fine"])
def test_updated_operator_is_a_fresh_one(model):
    # A kept build brought to a few changed node samples (across the seam
    # and at a pole among them) against work_operator on the new samples:
    # identical, bit for bit, and the rows far from the change untouched.
    rng = np.random.default_rng(5)
    hc, wc = 16, 32
    n = hc * wc
    extra = mass = None
    var = None if model == "plain" else rng.uniform(0, 0.01, n)
    if model == "fine":
        extra = np.where(rng.random((1, n)) < 0.3, 0, -1)
        extra[extra == 0] = n + np.arange((extra == 0).sum())
        n += int((extra >= 0).sum())
        var = rng.uniform(0, 0.01, (n, 2))
        mass = rng.uniform(1, 9, n)
    g = rng.uniform(0, 0.5, (n, 3))
    build = op.work_operator_build(g, hc, wc, 0.05, 0.02, var, mass, extra)
    P0 = build.operator()
    g2 = g.copy()
    changed = [0, 7 * wc + wc - 1, 8 * wc, 12 * wc + 5, n - 1]
    g2[changed] += 0.2
    var2 = None if var is None else var.copy()
    if var2 is not None:
        var2[3 * wc + 3] *= 2.0
    P, measure = op.update_work_operator(build, g2, var2)
    ref, ref_measure = op.work_operator(g2, hc, wc, 0.05, 0.02, var2, mass, extra,
                                         with_measure=True)
    assert (P != ref).nnz == 0
    np.testing.assert_array_equal(measure, ref_measure)
    assert (P != P0).nnz > 0                              # it did change
    with pytest.raises(ValueError):
        op.update_work_operator(build, g2[:-1], None if var2 is None else var2[:-1])


def test_a_painted_pixel_unlike_its_node_does_not_hold_the_halo_beside_it():
    # A lamp of two painted pixels of different brightness (the dimmer one
    # off the cell's centre) in a ring of unpainted halo pixels, on a 4x4
    # cell: the dimmer painted pixel is nearer in colour to the halo's node
    # than to the core's. The paper's filter leaves the halo below the
    # threshold (4e-5); holding the halo's node with that painted pixel
    # selected the whole halo (1.0) under the fine model.
    h, w = 64, 128
    rad = np.full((h, w, 3), 0.5, np.float32)
    painted = [(21, 65), (20, 64)]
    halo = [(20, 65), (21, 64), (22, 65), (21, 66), (22, 64)]
    rad[21, 65], rad[20, 64] = 6000.0, 1800.0
    for r, c in halo:
        rad[r, c] = 600.0
    g = sel.range_guide(rad)
    s = np.zeros((h, w), np.float32)
    for r, c in painted:
        s[r, c] = 1
    s[40, :] = -1
    s[5, :] = -1
    ex = paper_filter.propagate_exact(g, s)
    rows, cols = np.array(halo).T
    assert (ex[rows, cols] < 1e-4).all() and (ex[rows, cols] > 1e-5).all()
    for nodes in ("fast", "fine"):
        got = sel.select(g, s, engine=nodes, work_height=16)
        assert not got[rows, cols].any(), nodes
        assert got[tuple(np.array(painted).T)].all()


def test_the_threaded_product_is_the_product_and_leaves_the_matrix_alone(monkeypatch):
    # Split over the pass pool's thread (forced on for a small matrix), the
    # product is bit for bit scipy's, nothing is attached to the matrix, and
    # the pool is shut down (and made again on the next product).
    import threading

    import scipy.sparse as sp
    monkeypatch.setattr(ps, "THREADED_NNZ", 10)
    monkeypatch.setattr(ps, "workers", lambda: 2)
    rng = np.random.default_rng(2)
    P = sp.random(300, 300, density=0.1, format="csr", random_state=3)
    S = rng.normal(size=(300, 4))
    before = dict(vars(P))
    assert len(ps.row_blocks(P)) == 2
    np.testing.assert_array_equal(ps.product(P, S), P @ S)
    free = (rng.random((300, 4)) > 0.2).astype(float)
    pinned = np.where(free == 0, 1.0, 0.0)
    alone = ps.iterate(P, pinned.copy(), free, pinned, 5)
    monkeypatch.setattr(ps, "THREADED_NNZ", 10 ** 9)
    np.testing.assert_array_equal(alone, ps.iterate(P, pinned.copy(), free, pinned, 5))
    assert vars(P).keys() == before.keys()
    assert all(vars(P)[k] is v for k, v in before.items())
    assert any(t.name.startswith("envydepth-pass") for t in threading.enumerate())
    ps.shutdown_pool()
    assert not any(t.name.startswith("envydepth-pass") for t in threading.enumerate())
    monkeypatch.setattr(ps, "THREADED_NNZ", 10)
    np.testing.assert_array_equal(ps.product(P, S), P @ S)
