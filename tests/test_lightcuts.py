"""The compiled light-budget reduction gives numpy's clusters, to the bit.

The reference is the reduction as first written (numpy, a Python heap) and
the budget's split over layers, frozen in ``tests/reference_lights.py``; the product runs the same split
compiled (``envydepth_usd.lightcuts``), falling back to numpy's statistics
where a decision is within rounding. Compared on the bundled samples (the
stage must stay the same, value for value) and on large synthetic sets: a
random one, a mirror-symmetric one (whose clusters tie) and degenerate ones.
"""

import warnings

import numba
import numpy as np
import pytest

from envydepth_usd import lightcuts
from envydepth_usd import lights as L
from envydepth_usd.annotations import load_annotations
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.pipeline import extract
from envydepth_usd.reconstruction import VPLSet
from envydepth_usd.resources import sample_annotations

from reference_lights import reference_allocate_budget, reference_reduce_vpls


def _assert_same(got, want):
    np.testing.assert_array_equal(got.labels, want.labels)
    np.testing.assert_array_equal(got.counts, want.counts)
    for name in ("positions", "axes", "intensity", "radii"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12, atol=0,
                                   err_msg=name)


def _vpls(p, n, intensity):
    k = len(p)
    return VPLSet(positions=p, normals=n, intensity=intensity, radiance=intensity,
                  solid_angle=np.full(k, 1e-5), distance=np.linalg.norm(p, axis=1),
                  pixels=np.zeros((k, 2), np.int64))


def _planes(n, rng, symmetric=False):
    """VPLs on a floor and a wall; ``symmetric``: mirrored in x, in the
    probe's pixel order (row by row, each row mirrored), with mirrored colours."""
    half = n // 2
    x = rng.uniform(0.05, 3.0, half)
    z = rng.uniform(-3.0, 3.0, half)
    floor = np.stack([x, np.full(half, -1.5), z], 1)
    col = rng.uniform(0.1, 5.0, (half, 3))
    if symmetric:
        p = np.empty((2 * half, 3))
        p[0::2] = floor
        p[1::2] = floor * [-1, 1, 1]
        c = np.repeat(col, 2, axis=0)
        nrm = np.tile([0.0, 1.0, 0.0], (2 * half, 1))
        return _vpls(p, nrm, c)
    wall = np.stack([np.full(half, 2.5), rng.uniform(-1.5, 2.0, half), z], 1)
    p = np.concatenate([floor, wall])
    nrm = np.concatenate([np.tile([0.0, 1.0, 0.0], (half, 1)), np.tile([-1.0, 0, 0], (half, 1))])
    return _vpls(p, nrm, np.concatenate([col, rng.uniform(0.0, 2.0, (half, 3))]))


@pytest.fixture(scope="module")
def sample_sets():
    sets = []
    for name in ("room", "courtyard"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EnvyDepthWarning)
            rec = extract(load_annotations(sample_annotations(name)))
        sets.append([lr.vpls for lr in rec.layers if len(lr.vpls)])
    return sets


@pytest.mark.parametrize("sample", [0, 1], ids=["room", "courtyard"])
def test_the_bundled_samples_reduce_as_the_reference_does(sample_sets, sample):
    sets = sample_sets[sample]
    assert sum(len(v) for v in sets) > 100_000
    shares = L.allocate_budget(sets, L.DEFAULT_BUDGET)
    assert shares == reference_allocate_budget(sets, L.DEFAULT_BUDGET)
    for v, budget in zip(sets, shares):
        _assert_same(L.reduce_vpls(v, budget), reference_reduce_vpls(v, budget))


@pytest.mark.parametrize("symmetric", [False, True], ids=["random", "mirrored"])
def test_large_synthetic_sets_reduce_as_the_reference_does(symmetric, monkeypatch):
    v = _planes(300_000, np.random.default_rng(7), symmetric)
    calls = []
    numpy_stats = lightcuts.exact_stats
    monkeypatch.setattr(lightcuts, "exact_stats",
                        lambda *a: calls.append(1) or numpy_stats(*a))
    got = L.reduce_vpls(v, 4096)
    assert len(got) == 4096
    _assert_same(got, reference_reduce_vpls(v, 4096))
    if symmetric:
        # mirrored clusters tie within rounding: numpy had to decide them
        assert len(calls) > 100
    else:
        assert len(calls) < 100


def test_degenerate_sets_reduce_as_the_reference_does():
    rng = np.random.default_rng(3)
    v = _planes(20_000, rng)
    away = _vpls(v.positions, -v.normals, v.intensity)          # every weight 0
    grey = _vpls(v.positions, v.normals, np.ones_like(v.intensity))  # one colour
    dup = _vpls(np.repeat(v.positions[:50], 40, 0), np.repeat(v.normals[:50], 40, 0),
                np.repeat(v.intensity[:50], 40, 0))               # few distinct VPLs
    for s in (away, grey, dup):
        for budget in (1, 2, 37, 5000, 10 ** 12):      # (a budget beyond the VPLs: all of them)
            _assert_same(L.reduce_vpls(s, budget), reference_reduce_vpls(s, budget))


def test_the_compiled_statistics_are_within_their_error_bounds():
    # the bound is what lets the loop trust its own numbers; check it
    # against numpy's on clusters of every size, far and near the probe
    rng = np.random.default_rng(11)
    for n in (2, 3, 9, 100, 2047, 5000, 40_000):
        scale = rng.choice([1e-3, 1.0, 1e3])
        v = _planes(n + n % 2, rng)
        p = v.positions + [50.0 * scale, 0, 0]
        d, e = np.linalg.norm(p, axis=1), rng.uniform(0.0, 1.0, len(p))
        nrm = rng.normal(size=(len(p), 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        f = np.ascontiguousarray(np.concatenate([p, nrm * 0.5, rng.uniform(0, 1, (len(p), 3))], 1))
        members = np.arange(len(p))
        cost, axis, thr = lightcuts.exact_stats(f, e, d, members, 2048)
        scratch = [np.empty(9) for _ in range(4)]
        c, a, t, cerr, terr, sure = lightcuts.stats_with_bounds(f, e, d, members, 0, len(p), 2048,
                                                                *scratch)
        assert sure                     # no tie in random features
        assert a == axis
        assert abs(c - cost) <= cerr and 0 < cerr < 1e-6 * cost
        assert abs(t - thr) <= terr


def test_decisions_within_rounding_go_to_numpy_and_agree():
    # every weight 0 (facing away): plain means, so a member can sit exactly
    # on a child's threshold (-2 of -3, -2, -1), the case the compiled split
    # hands back; and two normals' spreads that tie (a floor and a wall VPL)
    x = np.array([-3.0, -2, -1, 5, 7, 9.5])
    on_threshold = _vpls(np.stack([x, np.full(6, -1.5), np.ones(6)], 1),
                         np.tile([0.0, -1.0, 0.0], (6, 1)), np.ones((6, 3)))
    scratch = [np.empty(9) for _ in range(4)]
    f = np.concatenate([on_threshold.positions, on_threshold.normals * 0.5,
                        np.full((6, 3), 1 / 3)], 1)
    _, axis, thr, _, terr, sure = lightcuts.stats_with_bounds(
        f, np.zeros(6), np.linalg.norm(on_threshold.positions, axis=1), np.arange(3), 0, 3,
        2048, *scratch)
    assert sure and axis == 0 and abs(-2.0 - thr) <= terr
    tie = _vpls(np.tile([0.0, -1.5, 1.0], (2, 1)), np.array([[0.0, 1, 0], [-1.0, 0, 0]]),
                np.ones((2, 3)))
    f = np.concatenate([tie.positions, tie.normals * 0.5, np.full((2, 3), 1 / 3)], 1)
    assert not lightcuts.stats_with_bounds(f, np.ones(2), np.linalg.norm(tie.positions, axis=1),
                                           np.arange(2), 0, 2, 2048, *scratch)[5]
    with np.errstate(all="ignore"):
        for v in (on_threshold, tie, _planes(40, np.random.default_rng(5))):
            for budget in range(1, len(v) + 1):
                _assert_same(L.reduce_vpls(v, budget), reference_reduce_vpls(v, budget))


def test_the_compiled_per_vpl_terms_are_numpys_to_the_bit():
    rng = np.random.default_rng(2)
    p = np.concatenate([rng.normal(size=(5000, 3)), [[0, 0, 0.0], [0, 0, 1], [np.inf, 0, 0]]])
    n = np.concatenate([rng.normal(size=(5000, 3)), [[0, 1, 0.0], [1, 0, 0], [1, 0, 0]]])
    intensity = np.concatenate([rng.uniform(0, 3, (5000, 3)), np.ones((3, 3))])
    dw = rng.uniform(1e-6, 1e-4, len(p))
    dot = np.einsum("ij,ij->i", n, p)
    with np.errstate(all="ignore"):
        d = np.linalg.norm(p, axis=1)
        cos = -dot / d
        e = np.nan_to_num(intensity * (np.maximum(cos, 0.0) / (d * d))[:, None], nan=0.0,
                          posinf=0.0)
        area = dw * d * d / np.maximum(np.nan_to_num(cos, nan=1.0), 1e-3)
        cos_i = np.maximum(-dot / np.maximum(d, 1e-12), 0.0)
        f = np.concatenate([p, n * 0.5, intensity / np.maximum(intensity.sum(1, keepdims=True),
                                                                1e-30)], 1)
    for got, want in zip(lightcuts.centre_terms(p, n, intensity, dot, dw), (d, e, area, cos_i)):
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
    np.testing.assert_array_equal(lightcuts.features(p, n, intensity, 0.5, 1.0), f)


def test_layers_reduced_side_by_side_are_the_same_lights(sample_sets):
    sets = sample_sets[0]
    shares = L.allocate_budget(sets, L.DEFAULT_BUDGET)
    alone = [L.reduce_vpls(v, b) for v, b in zip(sets, shares)]
    for threads in (1, 2, 3):
        for a, b in zip(L.reduce_layers(sets, shares, threads=threads), alone):
            _assert_same(a, b)


def test_every_compiled_kernel_releases_the_gil_and_is_cached():
    # the writer reduces the lights beside other work on another thread:
    # a kernel holding the GIL (or compiling on each run) would stall it
    kernels = {name: k for name, k in vars(lightcuts).items()
               if isinstance(k, numba.core.registry.CPUDispatcher)}
    assert {"_run", "stats_with_bounds", "features", "centre_terms", "cluster_sums"} <= set(kernels)
    for name, kernel in kernels.items():
        assert kernel.targetoptions.get("nogil") is True, name
        assert kernel.targetoptions.get("nopython") is True, name
        assert type(kernel._cache).__name__ != "NullCache", name


def test_a_reduction_beside_numpy_work_on_another_thread_is_the_same(sample_sets):
    from concurrent.futures import ThreadPoolExecutor

    sets = sample_sets[0]
    shares = L.allocate_budget(sets, L.DEFAULT_BUDGET)
    alone = [L.reduce_vpls(v, b) for v, b in zip(sets, shares)]
    with ThreadPoolExecutor(max_workers=1) as pool:
        fut = pool.submit(lambda: [L.reduce_vpls(v, b) for v, b in zip(sets, shares)])
        # the main thread reads the same arrays meanwhile
        sums = [float(np.asarray(v.positions).sum()) for _ in range(20) for v in sets]
        beside = fut.result()
    assert all(np.isfinite(sums))
    for a, b in zip(beside, alone):
        _assert_same(a, b)
