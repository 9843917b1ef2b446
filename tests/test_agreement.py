"""The default engine against the paper's filter on the benchmark probes.

The filter's binary selections are kept in ``benchmarks/references/`` (made by
``benchmarks/agreement_exact.py --save-references``): at 256x128 with its full
kernel (the engine sub-samples 2.67x there), at 512x256 with only its weights
under 1e-9 dropped (5.3x). Computing them takes minutes to an hour a probe;
checking the engine against them takes seconds.

Every layer is held to the project's agreement target, IoU >= 0.97, but
those in :data:`KNOWN_LIMITS`, where the engine is known not to reach it
(docs/selection-engine.md, "Known limits", whose table lists each of them
with its reason): each is held to what that reason allows, a property of
where and how the engine differs, with a tolerance argued from the engine's
construction. The figures themselves are the benchmark's to print.
"""

import functools

import numpy as np
import pytest

import agreement_reference as ar
from envydepth_usd import selection as sel
from envydepth_usd.selection import engine as eng

TARGET = 0.97


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def neighbours(a):
    """The pixels 8-adjacent to ``a`` (longitude wraps, rows stop at the poles)."""
    p = np.concatenate([a[:1], a, a[-1:]])
    out = np.zeros_like(a)
    for dr in (0, 1, 2):
        for dc in (-1, 0, 1):
            out |= np.roll(p[dr:dr + a.shape[0]], dc, axis=1)
    return out & ~a


def perimeter(a):
    """How many pixels of ``a`` have a 4-neighbour outside it."""
    p = np.concatenate([a[:1], a, a[-1:]])
    inner = p[:-2] & p[2:] & np.roll(a, 1, axis=1) & np.roll(a, -1, axis=1)
    return int((a & ~inner).sum())


def pitch(h):
    """The work grid's pitch in pixels at ``2h x h``."""
    return h / eng.work_shape(h, 2 * h, 0.02)[0]


def boundary_band(ref, got, h):
    """The wrong pixels as a band along the filter's boundary: its mean width
    in work-grid cells (wrong pixels / boundary pixels / pitch)."""
    return (ref ^ got).sum() / max(perimeter(ref), 1) / pitch(h)


def one_pixel_at_epsilon(ref, got, h):
    # the filter's selection kept whole, at most one pixel more, next to it
    extra = got & ~ref
    assert not (ref & ~got).any() and extra.sum() <= 1
    assert not (extra & ~neighbours(ref)).any()


def lamp_cores(ref, got, h):
    # no pixel that is not the filter's, every lamp (8-connected) found,
    # at least half of the filter's pixels
    from scipy.ndimage import label
    assert not (got & ~ref).any()
    lamps, n = label(ref, np.ones((3, 3)))
    assert n >= 2 and set(np.unique(lamps[got])) == set(range(1, n + 1))
    assert got.sum() >= 0.5 * ref.sum()


def boundary_within_half_a_cell(ref, got, h):
    # the solve's resolution: the engine places a boundary from a grid one
    # cell wide, so on average it may be off by up to half a cell there
    assert boundary_band(ref, got, h) <= 0.5


def conducts_within_half_a_cell(ref, got, h):
    # the filter's selection kept (the engine adds where it conducts)
    assert (ref & got).sum() >= 0.99 * ref.sum()
    boundary_within_half_a_cell(ref, got, h)


def conducts_through_the_rug(ref, got, h):
    # a region the filter stops at and the engine crosses (the striped rug,
    # 14% of the layer), not a band: kept whole, at most a fifth more (room
    # for that region's edges, not for a second one)
    assert (ref & got).sum() >= 0.99 * ref.sum()
    assert (got & ~ref).sum() <= 0.2 * ref.sum()


#: The layers the engine is known not to bring to the target, and what holds
#: there instead (docs/selection-engine.md, "Known limits": the reasons).
KNOWN_LIMITS = {
    (128, "interior (real, CC0)", "lamps"): one_pixel_at_epsilon,
    (256, "courtyard (real, CC0)", "sky"): conducts_within_half_a_cell,
    (256, "courtyard (real, CC0)", "band0"): boundary_within_half_a_cell,
    (256, "interior (real, CC0)", "window"): conducts_within_half_a_cell,
    (256, "interior (real, CC0)", "lamps"): lamp_cores,
    (256, "interior (real, CC0)", "floor"): boundary_within_half_a_cell,
    (256, "interior (real, CC0)", "walls"): conducts_within_half_a_cell,
    (256, "interior (real, CC0)", "rest"): conducts_through_the_rug,
}
CASES = [(h, p) for h in (128, 256)
         for p in ("room (synthetic)", "courtyard (real, CC0)", "interior (real, CC0)")]


@functools.lru_cache(maxsize=1)
def _probes():
    return ar.probes()


@pytest.fixture
def benchmark_probes(courtyard_exr, interior_exr):     # (these fail or skip without them)
    return _probes()


@pytest.mark.parametrize("h,probe", CASES)
def test_default_engine_agrees_with_the_papers_filter(benchmark_probes, h, probe):
    i, (name, full, layers) = next((i, p) for i, p in enumerate(benchmark_probes)
                                   if p[0] == probe)
    g, seeds, names = ar.agreement_case(full, layers, h)
    try:
        ref, ref_names = ar.load_reference(h, i, g, seeds)
    except ValueError as e:
        pytest.fail(str(e))
    assert ref_names == names
    assert {n for hh, p, n in KNOWN_LIMITS if (hh, p) == (h, probe)} <= set(names)
    got = sel.select(g, seeds)
    for n, r, f in zip(names, ref, got):
        limit = KNOWN_LIMITS.get((h, probe, n))
        if limit is None:
            assert iou(r, f) >= TARGET, (probe, h, n, iou(r, f))
        else:
            try:
                limit(r, f, h)
            except AssertionError as e:
                raise AssertionError(f"{probe} at {2 * h}x{h}, {n}: {limit.__name__} fails "
                                     f"(IoU {iou(r, f):.3f}, boundary band "
                                     f"{boundary_band(r, f, h):.2f} cells) {e}") from None


def test_the_known_limits_checks_tell_their_cases_apart():
    # Each property on a made-up case it holds for and on one it refuses.
    ref = np.zeros((128, 256), bool)
    ref[40:44, 10:13] = True                       # a 12-pixel lamp
    ref[80:83, 100:103] = True                     # and another, of 9
    assert perimeter(ref) == 10 + 8
    one_pixel_at_epsilon(ref, ref | (np.arange(256) == 13)[None] & (np.arange(128) == 41)[:, None], 128)
    with pytest.raises(AssertionError):
        one_pixel_at_epsilon(ref, ref & ~(np.arange(256) == 10)[None], 128)     # one lost
    far = ref.copy()
    far[60, 200] = True
    with pytest.raises(AssertionError):
        one_pixel_at_epsilon(ref, far, 128)                                  # away from them
    cores = ref.copy()
    cores[40, 10:13] = cores[43, 10:13] = False
    lamp_cores(ref, cores, 128)
    with pytest.raises(AssertionError):
        lamp_cores(ref, cores & (np.arange(128) < 60)[:, None], 128)        # a lamp lost
    with pytest.raises(AssertionError):
        lamp_cores(ref, far, 128)                                            # a pixel added
    # a half-plane whose boundary moves by about a cell, by a fifth of one,
    # or back by three eighths of one
    h = 256
    half = np.zeros((h, 2 * h), bool)
    half[:128] = True
    assert perimeter(half) == 2 * h and pitch(h) == pytest.approx(16 / 3)
    rows = np.arange(h)[:, None]

    def to(n):
        return np.broadcast_to(rows < n, half.shape)
    assert boundary_band(half, to(133), h) == pytest.approx(5 / pitch(h))
    with pytest.raises(AssertionError):
        boundary_within_half_a_cell(half, to(133), h)
    conducts_within_half_a_cell(half, to(129), h)
    boundary_within_half_a_cell(half, to(126), h)
    with pytest.raises(AssertionError):
        conducts_within_half_a_cell(half, to(126), h)              # 1.6% of it lost
    conducts_through_the_rug(half, to(128) | (rows >= 200) & (rows < 220), h)      # 16% more
    with pytest.raises(AssertionError):
        conducts_through_the_rug(half, to(128) | (rows >= 200) & (rows < 230), h)  # 23% more


def test_kept_references_round_trip_and_refuse_other_inputs(tmp_path, monkeypatch):
    monkeypatch.setattr(ar, "REFERENCES", tmp_path)
    rng = np.random.default_rng(5)
    g = rng.random((8, 16, 3)).astype(np.float32)
    seeds = np.zeros((2, 8, 16), np.float32)
    seeds[0, 2, 3] = 1
    soft = rng.random((2, 8, 16)) * 2e-4                    # about half above 1e-4
    ar.save_references(8, [(0, "a", ["x", "y"], g, seeds, soft)], "dense")
    ar.save_references(8, [(1, "b", ["z"], g, seeds[:1], soft[:1])], "dense")   # kept beside
    got, names = ar.load_reference(8, 0, g, seeds)
    assert names == ["x", "y"] and np.array_equal(got, soft > 1e-4)
    assert np.array_equal(ar.load_reference(8, 1, g, seeds[:1])[0], soft[:1] > 1e-4)
    with pytest.raises(ValueError, match="seeds differ"):
        ar.load_reference(8, 0, g, seeds[::-1])
    with pytest.raises(ValueError, match="range guide differs"):
        ar.load_reference(8, 0, g + 0.01, seeds)
    with pytest.raises(ValueError, match="holds no reference for probe 2"):
        ar.load_reference(8, 2, g, seeds)
    with pytest.raises(ValueError, match="filter_32x16.npz missing"):
        ar.load_reference(16, 0, g, seeds)
    # made another way (sparse): the other probes are not kept beside it
    ar.save_references(8, [(1, "b", ["z"], g, seeds[:1], soft[:1])], "sparse", 1e-9)
    with pytest.raises(ValueError, match="holds no reference for probe 0"):
        ar.load_reference(8, 0, g, seeds)

