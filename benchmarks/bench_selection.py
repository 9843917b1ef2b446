"""Selection speed and agreement (the interactive-selection targets).

    .venv/bin/python benchmarks/bench_selection.py [--runs 5] [--engine fine]

Cases (each printed as median and spread of ``--runs`` runs):

1. 1600x800, one layer, from scratch (range encoding, stroke rasterisation,
   propagation, threshold; the engine's caches are cleared before each run);
2. 1600x800, six layers at once, from scratch (and, apart, its strokes' rasterisation);
3. one new stroke on an existing SelectionSession (the preview a panel shows);
4. 4096x2048, one layer, full resolution, from scratch;
5. peak extra memory of case 4 (tracemalloc: numpy allocations included).

Probes: the synthetic box room (envydepth_usd.synthetic) and Debian
blender-data's CC0 courtyard (the sample's annotation plus three front-defined
bands) and interior (its own annotation, benchmarks/annotations/interior.json),
resampled to each size. The
baseline is the paper's straightforward filter (propagate_exact: the same
kernel, 200 passes, vectorised numpy). Its N x N kernel makes it infeasible
beyond a few thousand pixels, so it is run in this process at 128x64 (the largest
size it takes; the sub-sampled engine sub-samples that to its 48x96 work grid), next
to the sub-sampled engine at the same size (a measured ratio), and extrapolated to
the benchmark sizes by its O(N^2) cost (labelled as an estimate). The
agreement column is the binary IoU of the sub-sampled engine against it at 128x64.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# the benchmark probes are the agreement tests' too: they live beside them
sys.path.insert(0, str(ROOT / "tests"))

from agreement_reference import agreement_case, probes, resample  # noqa: E402

from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd.selection import nodes as nd  # noqa: E402
from envydepth_usd.selection import operator as op  # noqa: E402
from envydepth_usd.selection import workgrid as wg  # noqa: E402
from envydepth_usd.annotations import Stroke  # noqa: E402
from envydepth_usd.selection import SelectionSession  # noqa: E402
from envydepth_usd.strokes import rasterize_strokes  # noqa: E402


def clear_caches():
    wg.clear_caches()
    op.calibrated_sigma_s.cache_clear()


def from_scratch(rad, layers, engine="fast"):
    clear_caches()
    t0 = time.perf_counter()
    h, w = rad.shape[:2]
    g = sel.range_guide(rad)
    seeds = np.stack([rasterize_strokes(l.strokes, h, w) for l in layers])
    out = sel.select(g, seeds, engine=engine)
    return time.perf_counter() - t0, out


def stats(xs):
    return f"{statistics.median(xs):7.3f} s (spread {max(xs) - min(xs):.3f})"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--engine", choices=sorted(nd.NODE_MODELS), default=sel.DEFAULT_ENGINE,
                    help="the sub-sampled engine's node model (default: the product's default, "
                         "%(default)s); the selection session's preview does not depend on it")
    args = ap.parse_args(argv)
    runs = args.runs
    engine = args.engine
    print(f"runs per case: {runs}; median (spread = max - min); engine: {engine}\n")
    for name, full, layers in probes():
        print(f"== {name}")
        # baseline and agreement at 128x64 (the largest the exact filter takes; the fast
        # engine sub-samples it to its 48x96 work grid)
        g, seeds, _ = agreement_case(full, layers, 64)
        t0 = time.perf_counter()
        ex = sel.threshold(sel.propagate_exact(g, seeds))
        t_base = time.perf_counter() - t0
        fast_t = []
        for _ in range(runs):
            clear_caches()
            t0 = time.perf_counter()
            fa = sel.select(g, seeds, engine=engine)
            fast_t.append(time.perf_counter() - t0)
        ious = [((e & f).sum() / max((e | f).sum(), 1)) for e, f in zip(ex, fa)]
        print(f"  baseline (paper's filter) at 128x64, {len(seeds)} layers: {t_base:.2f} s; "
              f"sub-sampled engine "
              f"{statistics.median(fast_t) * 1e3:.1f} ms -> {t_base / statistics.median(fast_t):,.0f}x; "
              f"IoU vs baseline: min {min(ious):.3f} ({', '.join(f'{x:.3f}' for x in ious)})")
        per_pair = t_base / (len(seeds) * (64 * 128) ** 2)

        r1600 = resample(full, 800)
        one = [layers[2] if len(layers) > 2 and layers[2].strokes else layers[0]]
        t1 = [from_scratch(r1600, one, engine)[0] for _ in range(runs)]
        n = 800 * 1600
        print(f"  1600x800 one layer, from scratch:   {stats(t1)}; baseline estimate "
              f"{per_pair * n * n:,.0f} s -> {per_pair * n * n / statistics.median(t1):,.0f}x (estimated)")
        six = list(layers[:6])
        t6 = [from_scratch(r1600, six, engine)[0] for _ in range(runs)]
        print(f"  1600x800 six layers, from scratch:  {stats(t6)}")
        tr = []
        for _ in range(runs):
            t0 = time.perf_counter()
            for lay in six:
                rasterize_strokes(lay.strokes, 800, 1600)
            tr.append(time.perf_counter() - t0)
        print(f"    of which the strokes' rasterisation: {statistics.median(tr) * 1e3:.1f} ms "
              f"(spread {(max(tr) - min(tr)) * 1e3:.1f})")

        ses = SelectionSession(r1600, len(six))
        for k, lay in enumerate(six):
            ses.set_strokes(k, lay.strokes)
        ses.update()
        ti = []
        for i in range(max(runs, 5)):
            st = Stroke("include", 2.0, ((0.05 + 0.09 * i, 0.88), (0.09 + 0.09 * i, 0.9)))
            t0 = time.perf_counter()
            ses.add_stroke(2 % len(six), st)
            ses.update()
            ti.append(time.perf_counter() - t0)
        print(f"  one new stroke on a session (preview {ses.preview_shape[1]}x{ses.preview_shape[0]}): "
              f"{stats(ti)}")

        r4k = resample(full, 2048)
        t4 = [from_scratch(r4k, one, engine)[0] for _ in range(max(1, runs // 2))]
        print(f"  4096x2048 one layer, from scratch:  {stats(t4)}")
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        from_scratch(r4k, one, engine)
        peak = tracemalloc.get_traced_memory()[1] - base
        tracemalloc.stop()
        print(f"  4096x2048 peak extra memory:        {peak / 2 ** 30:.2f} GiB\n")
        del r4k


if __name__ == "__main__":
    main()
