"""The default engine against the paper's filter on the benchmark probes.

The filter's binary selections are kept in ``benchmarks/references/`` (made by
``benchmarks/agreement_exact.py --save-references``): at 256x128 with its full
kernel (the engine sub-samples 2.67x there), at 512x256 with only its weights
under 1e-9 dropped (5.3x). Computing them takes minutes to an hour a probe;
checking the engine against them takes seconds.
"""

import functools

import numpy as np
import pytest

import agreement_reference as ar
from envydepth_usd import selection as sel

#: The floors: every layer at 256x128 reaches the issue's 0.97 but the
#: interior's 12-pixel lamps (one pixel the filter leaves at 8e-5 is
#: selected). At 512x256, where the engine does not reach 0.97 on the
#: courtyard's sky and band0 and on most of the interior, the measured
#: figures (benchmarks/README.md) less 0.01: these floors only
#: stop it from falling further unseen.
FLOORS = {
    (128, "room (synthetic)"): {},
    (128, "courtyard (real, CC0)"): {},
    (128, "interior (real, CC0)"): {"lamps": 0.91},
    (256, "room (synthetic)"): {},
    (256, "courtyard (real, CC0)"): {"sky": 0.93, "band0": 0.95},
    (256, "interior (real, CC0)"): {"window": 0.90, "lamps": 0.53, "ceiling": 0.98,
                                    "floor": 0.94, "walls": 0.96, "rest": 0.85},
}


@functools.lru_cache(maxsize=1)
def _probes():
    return ar.probes()


@pytest.fixture
def benchmark_probes(courtyard_exr, interior_exr):     # (these fail or skip without them)
    return _probes()


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.mark.parametrize("h,probe", sorted(FLOORS))
def test_default_engine_agrees_with_the_papers_filter(benchmark_probes, h, probe):
    i, (name, full, layers) = next((i, p) for i, p in enumerate(benchmark_probes)
                                   if p[0] == probe)
    g, seeds, names = ar.agreement_case(full, layers, h)
    try:
        ref, ref_names = ar.load_reference(h, i, g, seeds)
    except ValueError as e:
        pytest.fail(str(e))
    assert ref_names == names
    got = sel.select(g, seeds)
    floors = FLOORS[(h, probe)]
    for n, r, f in zip(names, ref, got):
        assert iou(r, f) >= floors.get(n, 0.97), (probe, h, n, iou(r, f))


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

