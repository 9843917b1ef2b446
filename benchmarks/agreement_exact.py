"""Agreement of the fast engine with the paper's filter itself, untruncated,
at 256x128, where the fast engine sub-samples (2.67x, onto its 48x96 grid).

    .venv/bin/python benchmarks/agreement_exact.py [--height 128] [--cache DIR]

``selection.propagate_exact`` holds its N x N kernel in float64 and stops at
8192 pixels (128x64), a size the fast engine iterates at its own resolution.
This script runs the same filter (eq. 7-8, full kernel, 200 passes, seeds
held) with the kernel in float32, built in blocks of rows: 4.3 GB at 256x128,
about 3-4 minutes a probe on 2 cores. A measurement, not a test; the float32
filter agrees with ``propagate_exact`` to 1.3e-5 on a 32x64 check (printed).
``--cache DIR`` keeps each probe's exact result there (``exact<H>_<probe>.npz``,
with the inputs it was computed from) and reuses it while the inputs match.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_selection import agreement_case, probes  # noqa: E402
from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd.latlong import pixel_directions  # noqa: E402


def exact_float32(guide, seeds, sigma_r=0.05, sigma_s=0.02, iterations=200, block=256):
    """The paper's filter with the full kernel, float32, blockwise."""
    h, w = guide.shape[:2]
    n = h * w
    g = guide.reshape(n, -1).astype(np.float64)
    d = pixel_directions(h, w).reshape(n, 3).astype(np.float64)
    gg = (g * g).sum(1)
    P = np.empty((n, n), np.float32)
    # reused buffers: fresh multi-GB temporaries page-fault slowly here
    A = np.empty((block, n))
    B = np.empty((block, n))
    for a in range(0, n, block):
        b = min(n, a + block)
        x, y = A[:b - a], B[:b - a]
        np.matmul(d[a:b], d.T, out=x)                     # cos of the angle
        x *= -2.0; x += 2.0; np.maximum(x, 0.0, out=x)
        np.sqrt(x, out=x); x *= 0.5; np.minimum(x, 1.0, out=x)
        np.arcsin(x, out=x); x *= 2.0                     # great-circle distance (chord form)
        np.square(x, out=x); x *= -1.0 / sigma_s
        np.matmul(g[a:b], g.T, out=y); y *= -2.0
        y += gg[a:b, None]; y += gg[None, :]
        np.maximum(y, 0.0, out=y); y *= -1.0 / sigma_r
        x += y
        np.exp(x, out=x)
        x /= x.sum(axis=1, keepdims=True)
        x[x < 1e-30] = 0.0          # float32 subnormals would make every pass ~100x slower
        P[a:b] = x
    k = seeds.shape[0]
    S = np.ascontiguousarray(seeds.reshape(k, n).T, dtype=np.float32)
    held = S != 0
    vals = S[held]
    for _ in range(iterations):
        S = P @ S
        S[held] = vals
    return S.T.reshape(k, h, w)


def check():
    rng = np.random.default_rng(0)
    g = (rng.normal(size=(32, 64, 3)) * 0.1).astype(np.float32)
    s = np.zeros((2, 32, 64), np.float32)
    s[0, 10, 10] = 1; s[0, 20, 40] = -1; s[1, 5, :] = 1; s[1, 25, :] = -1
    a, b = exact_float32(g, s), sel.propagate_exact(g, s)
    print(f"float32 filter vs propagate_exact at 64x32: max |diff| {abs(a - b).max():.1e}, "
          f"binary pixels that differ: {int(((a > 1e-4) != (b > 1e-4)).sum())}")


def stages(guide, seeds, soft_ref, epsilon=1e-4, nodes="fast"):
    """Which stage of the fast engine loses agreement: the work-grid solve
    (its ``S > epsilon`` at each node's sample against the exact filter's
    there) and the final pass (taken at every pixel from the exact filter's
    values at the node samples, against the exact filter everywhere). The
    same steps as ``selection.propagate``."""
    g = guide.astype(np.float32)
    s0 = seeds.astype(np.float32)
    k, h, w = s0.shape
    hc, wc = sel.work_shape(h, w, 0.02)
    rep = sel._representatives(s0, hc, wc)[0]
    m = sel.NODE_MODELS[nodes]
    extra, node_rep, modes, variance, mass, free, pinned = sel.cell_nodes(
        g, s0, rep, hc, wc, 0.05, max_nodes=m.max_nodes, mode_window=m.mode_window,
        grey_axis=m.grey_axis, texture_window=m.texture_window)
    P = sel.work_operator(modes, hc, wc, 0.05, 0.02, variance, mass, extra, prune=m.prune)
    coarse = sel._iterate(P, pinned.copy(), free, pinned, 200) > epsilon
    at_nodes = soft_ref.reshape(k, -1).T[node_rep]
    pixels = np.arange(h * w)
    up = sel._final_pass(at_nodes, node_rep, modes, variance, mass, extra, g, hc, wc, 0.05, 0.02,
                         pixels, 200, s0.reshape(k, -1)).T.reshape(k, h, w)
    up[s0 != 0] = s0[s0 != 0]
    up = up > epsilon
    full = soft_ref > epsilon

    def iou(a, b):
        return (a & b).sum() / max((a | b).sum(), 1)
    return ([iou(at_nodes[:, j] > epsilon, coarse[:, j]) for j in range(k)],
            [iou(full[j], up[j]) for j in range(k)])


def cached_exact(g, seeds, cache, name):
    """The exact filter's result, from ``cache`` when its inputs match."""
    if cache is not None:
        path = Path(cache) / name
        if path.is_file():
            z = np.load(path)
            if np.array_equal(z["g"], g) and np.array_equal(z["seeds"], seeds):
                return z["soft"], True
    soft = exact_float32(g, seeds)
    if cache is not None:
        Path(cache).mkdir(parents=True, exist_ok=True)
        np.savez(path, g=g, seeds=seeds, soft=soft)
    return soft, False


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--cache", help="folder to keep the exact results in")
    ap.add_argument("--engine", choices=sorted(sel.NODE_MODELS), default="fast",
                    help="the fast engine's node model (selection.NODE_MODELS)")
    args = ap.parse_args(argv)
    h = args.height
    check()
    for i, (name, full, layers) in enumerate(probes()):
        g, seeds, names = agreement_case(full, layers, h)
        t0 = time.perf_counter()
        soft, cached = cached_exact(g, seeds, args.cache, f"exact{h}_{i}.npz")
        ref = soft > 1e-4
        t_ref = time.perf_counter() - t0
        fast = sel.select(g, seeds, engine=args.engine)
        ious = [(r & f).sum() / max((r | f).sum(), 1) for r, f in zip(ref, fast)]
        how = "exact filter: cached" if cached else f"exact filter {t_ref:.0f} s"
        print(f"{name} at {2 * h}x{h} ({how}): " +
              ", ".join(f"{n} {x:.3f} ({int(f.sum()) - int(r.sum()):+d} of {int(r.sum())} px)"
                        for n, x, r, f in zip(names, ious, ref, fast)) +
              f"; min {min(ious):.3f}", flush=True)
        solve, upsample = stages(g, seeds, soft, nodes=args.engine)
        print("   work-grid solve alone:  " + ", ".join(f"{n} {x:.3f}" for n, x in zip(names, solve)))
        print("   final pass alone:       " + ", ".join(f"{n} {x:.3f}" for n, x in zip(names, upsample)),
              flush=True)


if __name__ == "__main__":
    main()
