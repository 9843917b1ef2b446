"""Node models against the paper's filter and against the clock: the trade-off.

    .venv/bin/python benchmarks/node_models.py [--runs 3] [--models fine fast "8,0.5"]

For each node model of the sub-sampled engine (``selection.NodeModel``:
named ones from ``selection.NODE_MODELS``, or ``"max_nodes,mode_window"``
for the fine model with other nodes and modes) it prints

* its binary IoU against the paper's filter at 256x128 (untruncated) and
  512x256 (weights under 1e-9 dropped), read from the kept references in
  ``benchmarks/references`` (``agreement_exact.py --save-references``): how
  many of the 18 benchmark layers reach 0.97, and those that do
  not;
* the time of six layers at 1600x800 from the seeds (the propagation and the
  threshold, ``selection.propagate``) on the two real probes, median of
  ``--runs``, and its ratio to the first model's, measured in this process
  with the models taking turns.

Why: more nodes a work-grid cell, with narrower modes, follow the filter
more closely where 512x256 resolves textures (the interior's rug and
curtains), at a cost in time roughly proportional to the operator's pairs;
this script is that trade-off measured in one place (benchmarks/README.md,
"Node models").
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
# the kept references are test references the benchmarks also use
sys.path.insert(0, str(HERE.parent / "tests"))

from agreement_reference import agreement_case, load_reference, probes, resample  # noqa: E402
from bench_selection import clear_caches  # noqa: E402
from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd.selection import nodes as nd  # noqa: E402
from envydepth_usd.strokes import rasterize_strokes  # noqa: E402

BAR = 0.97


def node_model(spec):
    """A named model, or ``"max_nodes,mode_window"`` (the fine model's
    other settings)."""
    if spec in nd.NODE_MODELS:
        return nd.NODE_MODELS[spec]
    try:
        n, mode = spec.split(",")
        return dataclasses.replace(nd.NODE_MODELS["fine"], max_nodes=int(n),
                                   mode_window=float(mode))
    except ValueError:
        raise SystemExit(f"node_models.py: model {spec!r} is neither one of "
                         f"{', '.join(nd.NODE_MODELS)} nor 'max_nodes,mode_window'") from None


def check_node_model():
    """:func:`node_model` reads its forms (run first, in microseconds): a
    named model, the fine model with other nodes and modes, a refusal that
    names the accepted forms."""
    assert node_model("fast") is nd.NODE_MODELS["fast"]
    m, fine = node_model("8,0.5"), nd.NODE_MODELS["fine"]
    assert (m.max_nodes, m.mode_window) == (8, 0.5)
    assert (m.grey_axis, m.prune, m.texture_window) == (fine.grey_axis, fine.prune,
                                                        fine.texture_window)
    try:
        node_model("eight")
    except SystemExit as e:
        assert "'eight' is neither one of fast, fine" in str(e), e
    else:
        raise AssertionError("node_model('eight') was accepted")


def agreement(model, cases):
    """Per (height, probe): the IoU of each layer against the kept reference."""
    out = {}
    for (h, name), (g, seeds, names, ref) in cases.items():
        got = sel.propagate(g, seeds, nodes=model, epsilon=1e-4, binary=True)
        out[(h, name)] = [(n, (r & f).sum() / max((r | f).sum(), 1))
                          for n, r, f in zip(names, ref, got)]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--models", nargs="+", default=["fine", "fast", "6,0.5", "8,0.5"])
    args = ap.parse_args(argv)
    check_node_model()
    models = [(spec, node_model(spec)) for spec in args.models]
    all_probes = probes()
    cases = {}
    for h in (128, 256):
        for i, (name, full, layers) in enumerate(all_probes):
            g, seeds, names = agreement_case(full, layers, h)
            try:
                ref, _ = load_reference(h, i, g, seeds)
            except ValueError as e:
                raise SystemExit(f"node_models.py: {e}") from None
            cases[(h, name)] = (g, seeds, names, ref)
    print(f"IoU against the paper's filter (layers >= {BAR} of 18; those under it)\n")
    for spec, model in models:
        got = agreement(model, cases)
        for h in (128, 256):
            per = [(name.split()[0], n, x) for (hh, name), v in got.items() if hh == h
                   for n, x in v]
            low = [f"{p} {n} {x:.3f}" for p, n, x in per if x < BAR]
            print(f"  {spec:>8}  {2 * h}x{h}: {sum(x >= BAR for _, _, x in per):2d}/{len(per)}"
                  f"  {', '.join(low) or '-'}")
    print(f"\nsix layers at 1600x800 from the seeds, median of {args.runs} "
          f"(ratio to {models[0][0]})\n")
    for name, full, layers in all_probes:
        if "real" not in name:
            continue
        rad = resample(full, 800)
        g = sel.range_guide(rad)
        seeds = np.stack([rasterize_strokes(lay.strokes, 800, 1600) for lay in layers[:6]])
        times = {spec: [] for spec, _ in models}
        for _, model in models:                           # compile and warm each once
            sel.propagate(g, seeds, nodes=model, epsilon=1e-4, binary=True)
        for _ in range(args.runs):
            for spec, model in models:
                clear_caches()
                t0 = time.perf_counter()
                sel.propagate(g, seeds, nodes=model, epsilon=1e-4, binary=True)
                times[spec].append(time.perf_counter() - t0)
        base = statistics.median(times[models[0][0]])
        for spec, _ in models:
            t = times[spec]
            print(f"  {name:<22} {spec:>8}: {statistics.median(t):6.2f} s "
                  f"(spread {max(t) - min(t):.2f}), {statistics.median(t) / base:.2f}x")


if __name__ == "__main__":
    main()
