"""Agreement of the sub-sampled engine with the paper's filter at a realistic
sub-sampling factor.

    .venv/bin/python benchmarks/agreement_fullres.py [--height 192]

The exact filter (full N x N kernel) stops at 128x64. Here the reference is
the same filter with its kernel truncated at 3 sigma but iterated at the
probe's full resolution (``propagate(..., work_height=H)``: no sub-sampling,
no upsampling), at 384x192 by default: the sub-sampled engine then sub-samples by 4x
as it does (more so) on production probes; each of its node models
(``selection.NODE_MODELS``) is compared with the one reference. Slow (2-3
minutes a probe, about 4 GB of memory): a measurement, not a test.
"""

import argparse
import sys
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# the benchmark probes are the agreement tests' too: they live beside them
sys.path.insert(0, str(ROOT / "tests"))

from agreement_reference import agreement_case, probes  # noqa: E402
from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd.selection import nodes as nd  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=192)
    h = ap.parse_args(argv).height
    for name, full, layers in probes():
        g, seeds, names = agreement_case(full, layers, h)
        t0 = time.perf_counter()
        ref = sel.threshold(sel.propagate(g, seeds, work_height=h))
        t_ref = time.perf_counter() - t0
        print(f"{name} at {2 * h}x{h} (reference {t_ref:.0f} s):", flush=True)
        for model in nd.NODE_MODELS:
            fast = sel.select(g, seeds, engine=model)
            ious = [(r & f).sum() / max((r | f).sum(), 1) for r, f in zip(ref, fast)]
            print(f"   {model}: " + ", ".join(f"{n} {x:.3f}" for n, x in zip(names, ious)) +
                  f"; min {min(ious):.3f}", flush=True)


if __name__ == "__main__":
    main()
