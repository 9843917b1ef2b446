"""Agreement of the sub-sampled engine with the paper's filter itself: untruncated
at 256x128, where the sub-sampled engine sub-samples 2.67x (onto its 48x96 grid),
and with only its negligible weights dropped at 512x256 (5.3x).

    .venv/bin/python benchmarks/agreement_exact.py [--height 128] [--cache DIR]
    .venv/bin/python benchmarks/agreement_exact.py --height 256 --probes 2
    .venv/bin/python benchmarks/agreement_exact.py --height 256 --kept --pictures out/

``selection.propagate_exact`` holds its N x N kernel in float64 and stops at
8192 pixels (128x64), a size the sub-sampled engine iterates at its own resolution.
This script runs the same filter (eq. 7-8, full kernel, 200 passes, seeds
held) with the kernel in float32, built in blocks of rows: 4.3 GB at 256x128,
about 3-4 minutes a probe on 2 cores. A measurement, not a test; the float32
filter agrees with ``propagate_exact`` to 1.3e-5 on a 32x64 check (printed).
``--cache DIR`` keeps each probe's exact result there (``exact<H>_<probe>.npz``,
with the inputs it was computed from) and reuses it while the inputs match.
``--save-references`` keeps the binary selections of the probes it runs in
``benchmarks/references/filter_<W>x<H>.npz`` (a few kB, with a
fingerprint of their inputs), which ``tests/test_agreement.py`` checks the
engine against; ``--kept`` compares with those instead of computing the
filter, and ``--pictures DIR`` draws each probe's agreement, layer by layer.

Beyond 256x128 the dense kernel does not fit in memory (68 GB at 512x256),
so ``--height 256`` runs ``exact_sparse``: the same filter with every
kernel weight under ``--cutoff`` (1e-9 of a pixel's weight on itself)
dropped, the rest kept exactly, 200 literal passes in float64 with the
weights stored in float32. At 256x128 it agrees with the dense filter to
6.3e-6 on the interior with no binary pixel different (1e-12: 5.8e-6, the
dense filter's own float32 rounding). At 512x256 it holds 1.4-2.0 G weights
(11-16 GB of memory) and takes 20-33 minutes a probe on 2 cores.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# the kept references and the sparse filter are test references the benchmarks also use
sys.path.insert(0, str(ROOT / "tests"))

from agreement_reference import (REFERENCES, agreement_case, exact_sparse,  # noqa: E402
                                 load_reference, probes, reference_path, save_references)
from envydepth_usd import selection as sel  # noqa: E402
from envydepth_usd.selection import engine as eng  # noqa: E402
from envydepth_usd.selection import final_pass as fp  # noqa: E402
from envydepth_usd.selection import nodes as nd  # noqa: E402
from envydepth_usd.selection import operator as op  # noqa: E402
from envydepth_usd.selection import passes as ps  # noqa: E402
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
        x *= -2.0
        x += 2.0
        np.maximum(x, 0.0, out=x)
        np.sqrt(x, out=x)
        x *= 0.5
        np.minimum(x, 1.0, out=x)
        np.arcsin(x, out=x)
        x *= 2.0                     # great-circle distance (chord form)
        np.square(x, out=x)
        x *= -1.0 / sigma_s
        np.matmul(g[a:b], g.T, out=y)
        y *= -2.0
        y += gg[a:b, None]
        y += gg[None, :]
        np.maximum(y, 0.0, out=y)
        y *= -1.0 / sigma_r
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
    s[0, 10, 10] = 1
    s[0, 20, 40] = -1
    s[1, 5, :] = 1
    s[1, 25, :] = -1
    b = sel.propagate_exact(g, s)
    for name, a in (("dense float32", exact_float32(g, s)), ("sparse", exact_sparse(g, s))):
        print(f"{name} filter vs propagate_exact at 64x32: max |diff| {abs(a - b).max():.1e}, "
              f"binary pixels that differ: {int(((a > 1e-4) != (b > 1e-4)).sum())}")


def stages(guide, seeds, soft_ref, epsilon=1e-4, nodes="fast"):
    """Which stage of the sub-sampled engine loses agreement: the work-grid solve
    (its ``S > epsilon`` at each node's sample against the exact filter's
    there) and the final pass (taken at every pixel from the exact filter's
    values at the node samples, against the exact filter everywhere). The
    same steps as ``selection.propagate``."""
    g = guide.astype(np.float32)
    s0 = seeds.astype(np.float32)
    k, h, w = s0.shape
    hc, wc = eng.work_shape(h, w, 0.02)
    rep = nd.representatives(s0, hc, wc)[0]
    m = nd.NODE_MODELS[nodes]
    extra, node_rep, modes, variance, mass, free, pinned = nd.cell_nodes(
        g, s0, rep, hc, wc, 0.05, max_nodes=m.max_nodes, mode_window=m.mode_window,
        grey_axis=m.grey_axis, texture_window=m.texture_window)
    P = op.work_operator(modes, hc, wc, 0.05, 0.02, variance, mass, extra, prune=m.prune)
    coarse = ps.iterate(P, pinned.copy(), free, pinned, 200) > epsilon
    at_nodes = soft_ref.reshape(k, -1).T[node_rep]
    pixels = np.arange(h * w)
    up = fp.final_pass(at_nodes, node_rep, modes, variance, mass, extra, g, hc, wc, 0.05, 0.02,
                         pixels, 200, s0.reshape(k, -1)).T.reshape(k, h, w)
    up[s0 != 0] = s0[s0 != 0]
    up = up > epsilon
    full = soft_ref > epsilon

    def iou(a, b):
        return (a & b).sum() / max((a | b).sum(), 1)
    return ([iou(at_nodes[:, j] > epsilon, coarse[:, j]) for j in range(k)],
            [iou(full[j], up[j]) for j in range(k)])


def cached_exact(g, seeds, cache, name, reference=exact_float32):
    """The exact filter's result, from ``cache`` when its inputs match."""
    if cache is not None:
        path = Path(cache) / name
        if path.is_file():
            z = np.load(path)
            if np.array_equal(z["g"], g) and np.array_equal(z["seeds"], seeds):
                return z["soft"], True
    soft = reference(g, seeds)
    if cache is not None:
        Path(cache).mkdir(parents=True, exist_ok=True)
        np.savez(path, g=g, seeds=seeds, soft=soft)
    return soft, False


def agreement_picture(path, g, seeds, names, ref, got):
    """One row a layer: the probe (its range guide, darkened), both selected
    light, the filter's pixels only red, the engine's only green, include
    strokes blue, exclude strokes yellow; the layer's name on each row."""
    from envydepth_usd.imagefile import draw_text, write_png
    lum = np.asarray(g, np.float64).mean(axis=-1)
    lo, hi = np.percentile(lum, [1, 99])
    base = np.clip((lum - lo) / max(hi - lo, 1e-6), 0, 1)[..., None] * np.ones(3)
    rows = []
    for n, s, r, f in zip(names, seeds, ref, got):
        im = 0.45 * base
        im[r & f] = 0.35 + 0.65 * base[r & f]
        im[r & ~f] = (1, 0, 0)
        im[f & ~r] = (0, 1, 0)
        im[s > 0] = (0.2, 0.4, 1)
        im[s < 0] = (1, 0.9, 0)
        row = (im * 255).astype(np.uint8)
        rows.append(draw_text(row, f"{n}: IoU {(r & f).sum() / max((r | f).sum(), 1):.3f}", 6, 16))
    write_png(path, np.concatenate(rows, axis=0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--cache", help="folder to keep the exact results in")
    ap.add_argument("--engine", choices=sorted(nd.NODE_MODELS), default="fast",
                    help="the sub-sampled engine's node model (selection.NODE_MODELS)")
    ap.add_argument("--reference", choices=("dense", "sparse"),
                    help="the filter's kernel: dense (the default up to 256x128) or sparse "
                         "(its weights under --cutoff dropped; the default beyond)")
    ap.add_argument("--cutoff", type=float, default=1e-9,
                    help="the sparse kernel's smallest weight, of a pixel's weight on itself")
    ap.add_argument("--probes", help="comma-separated probe numbers (0 room, 1 courtyard, "
                                     "2 interior); all by default")
    ap.add_argument("--save-references", action="store_true",
                    help=f"keep the filter's binary selections in {REFERENCES.name}/ "
                         "(with --cache, computed ones are reused)")
    ap.add_argument("--kept", action="store_true",
                    help=f"compare with the selections kept in {REFERENCES.name}/ instead of "
                         "computing the filter (seconds; no per-stage figures)")
    ap.add_argument("--pictures", metavar="DIR",
                    help="write each probe's agreement picture there (<probe>_<W>x<H>.png)")
    args = ap.parse_args(argv)
    h = args.height
    kind = args.reference or ("dense" if h <= 128 else "sparse")
    if kind == "dense":
        reference, stem = exact_float32, "exact"
    else:
        def reference(g, seeds):
            return exact_sparse(g, seeds, cutoff=args.cutoff, verbose=True)
        stem = f"sparse{args.cutoff:g}_"
    if not args.kept:
        check()
    chosen = None if args.probes is None else {int(x) for x in args.probes.split(",")}
    kept = []
    for i, (name, full, layers) in enumerate(probes()):
        if chosen is not None and i not in chosen:
            continue
        g, seeds, names = agreement_case(full, layers, h)
        t0 = time.perf_counter()
        if args.kept:
            try:
                ref, kept_names = load_reference(h, i, g, seeds)
            except ValueError as e:
                print(f"{name}: {e}")
                continue
            assert kept_names == names, (kept_names, names)
            soft, cached = None, True
        else:
            soft, cached = cached_exact(g, seeds, args.cache, f"{stem}{h}_{i}.npz", reference)
            kept.append((i, name, names, g, seeds, soft))
            ref = soft > 1e-4
        t_ref = time.perf_counter() - t0
        fast = sel.select(g, seeds, engine=args.engine)
        ious = [(r & f).sum() / max((r | f).sum(), 1) for r, f in zip(ref, fast)]
        if args.kept:
            how = f"kept {REFERENCES.name}/{reference_path(h).name}"
        else:
            how = (f"{kind} filter: cached" if cached else f"{kind} filter {t_ref:.0f} s")
        print(f"{name} at {2 * h}x{h} ({how}): " +
              ", ".join(f"{n} {x:.3f} ({int(f.sum()) - int(r.sum()):+d} of {int(r.sum())} px)"
                        for n, x, r, f in zip(names, ious, ref, fast)) +
              f"; min {min(ious):.3f}", flush=True)
        if args.pictures:
            Path(args.pictures).mkdir(parents=True, exist_ok=True)
            agreement_picture(Path(args.pictures) / f"{name.split()[0]}_{2 * h}x{h}.png",
                              g, seeds, names, ref, fast)
        if soft is None:
            continue
        solve, upsample = stages(g, seeds, soft, nodes=args.engine)
        print("   work-grid solve alone:  " + ", ".join(f"{n} {x:.3f}" for n, x in zip(names, solve)))
        print("   final pass alone:       " + ", ".join(f"{n} {x:.3f}" for n, x in zip(names, upsample)),
              flush=True)
    if args.save_references and kept:
        print(f"kept in {save_references(h, kept, kind, None if kind == 'dense' else args.cutoff)}")


if __name__ == "__main__":
    main()
