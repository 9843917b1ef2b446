"""How much selection the fast engine lets through an anti-aliased edge,
against the paper's filter itself (a synthetic probe with known geometry).

    .venv/bin/python benchmarks/edge_leak.py [--max-nodes 2]

The probe is 128x64, the largest the exact engine takes, flat grey with a
band 48 pixels wide of another grey, its edges blurred by a Gaussian of
``blur`` pixels (0: hard edges; 0.7 is about what resampling a photograph
leaves). An include stroke lies left of the band and an exclude stroke right
of it, both on the background. The fast engine is forced to sub-sample 2x
(``work_height=32``), as it does (more so) on every production probe.

Printed per case: the soft selection at the band's centre from each engine,
their ratio (the fast engine's *leak* through the edge relative to the
filter's), and the binary IoU. A measurement, not a test: it is where the
work-grid solve's remaining loss on real probes was traced to (see
benchmarks/README.md, "Where the target is still not met").
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envydepth_usd import selection as sel  # noqa: E402

CASES = [(0.0, 0.3), (0.7, 0.3), (0.7, 0.6), (1.5, 0.6), (1.5, 1.0)]


def band_probe(blur, step, h=64, w=128):
    """Range encoding: grey 0, a band of grey ``step`` (log10 units) over
    columns 40-87, edges blurred by ``blur`` pixels; and the two strokes."""
    x = np.arange(w)
    level = np.where((x >= 40) & (x < 88), step, 0.0)
    if blur:
        level = gaussian_filter1d(level, blur, mode="wrap")
    guide = np.repeat(np.repeat(level[None, :, None], h, 0), 3, 2).astype(np.float32)
    seeds = np.zeros((1, h, w), np.float32)
    seeds[0, 20:44, 30] = 1
    seeds[0, 20:44, 110] = -1
    return guide, seeds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-nodes", type=int, default=sel.MAX_NODES_PER_CELL,
                    help="nodes per work-grid cell (selection.MAX_NODES_PER_CELL)")
    args = ap.parse_args(argv)
    sel.MAX_NODES_PER_CELL = args.max_nodes
    print(f"max nodes per cell: {args.max_nodes}; soft selection at the band's centre "
          "(row 32, column 64)")
    for blur, step in CASES:
        guide, seeds = band_probe(blur, step)
        exact = sel.propagate_exact(guide, seeds)[0]
        fast = sel.propagate(guide, seeds, work_height=32)[0]
        a, b = exact > 1e-4, fast > 1e-4
        iou = (a & b).sum() / max((a | b).sum(), 1)
        e, f = exact[32, 64], fast[32, 64]
        print(f"blur {blur:.1f} px, step {step:.1f}: exact {e:+.2e}, fast {f:+.2e} "
              f"(fast / exact {f / e if e else float('nan'):.3f}), IoU {iou:.3f}", flush=True)


if __name__ == "__main__":
    main()
