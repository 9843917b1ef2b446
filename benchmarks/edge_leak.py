"""How much selection the sub-sampled engine lets through an anti-aliased edge,
against the paper's filter itself (a synthetic probe with known geometry).

    .venv/bin/python benchmarks/edge_leak.py

The probe is 128x64, the largest the exact engine takes, flat grey with a
band 48 pixels wide of another grey, its edges blurred by a Gaussian of
``blur`` pixels (0: hard edges; 0.7 is about what resampling a photograph
leaves). An include stroke lies left of the band and an exclude stroke right
of it, both on the background. The sub-sampled engine is forced to sub-sample 2x
(``work_height=32``), as it does (more so) on every production probe, with
each of its node models (``selection.NODE_MODELS``).

Printed per case: the soft selection at the band's centre from the exact
engine, and per node model its ratio to it (the model's *leak* through the
edge relative to the filter's) and the binary IoU. A measurement, not a test
(the test suite checks the hardest case): it is where the fast model's
remaining loss on real probes was traced to (docs/selection-engine.md, "Node models").
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# the band probe is a test reference the benchmark also uses
sys.path.insert(0, str(ROOT / "tests"))

from agreement_reference import band_probe  # noqa: E402

from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd.selection import nodes as nd  # noqa: E402

CASES = [(0.0, 0.3), (0.7, 0.3), (0.7, 0.6), (1.5, 0.6), (1.5, 1.0)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args(argv)
    print("soft selection at the band's centre (row 32, column 64); per node model: "
          "model / exact (IoU)")
    for blur, step in CASES:
        guide, seeds = band_probe(blur, step)
        exact = sel.propagate_exact(guide, seeds)[0]
        e = exact[32, 64]
        cells = []
        for name in nd.NODE_MODELS:
            got = sel.propagate(guide, seeds, work_height=32, nodes=name)[0]
            a, b = exact > 1e-4, got > 1e-4
            iou = (a & b).sum() / max((a | b).sum(), 1)
            cells.append(f"{name} {got[32, 64] / e if e else float('nan'):.2f} ({iou:.3f})")
        print(f"blur {blur:.1f} px, step {step:.1f}: exact {e:+.2e}; " + ", ".join(cells),
              flush=True)


if __name__ == "__main__":
    main()
