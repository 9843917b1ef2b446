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
import hashlib
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_selection import agreement_case, probes  # noqa: E402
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


@numba.njit(nogil=True)
def _sparse_pairs(r0, r1, h, w, clat, slat, cosdl, g, inv_ss, inv_sr, log_cut,
                  fill, indptr, indices, weights):
    """The kernel's pairs from pixel rows ``r0:r1`` whose exponent is at least
    ``log_cut``: counted into ``indptr[i + 1]`` (``fill=False``), or written
    from ``indptr[i]`` on, their exponents into ``weights``."""
    nch = g.shape[1]
    spatial = np.empty(w // 2 + 1)
    for r in range(r0, r1):
        for r2 in range(h):
            # The spatial exponent depends on the two rows and the column
            # offset only, and falls with the offset: one table a row pair.
            for dc in range(w // 2 + 1):
                cd = slat[r] * slat[r2] + clat[r] * clat[r2] * cosdl[dc]
                x = min(np.sqrt(max(2.0 - 2.0 * cd, 0.0)) * 0.5, 1.0)
                d = 2.0 * np.arcsin(x)                  # great-circle (chord form)
                spatial[dc] = -d * d * inv_ss
            if spatial[0] < log_cut:
                continue
            reach = 0
            while reach < w // 2 and spatial[reach + 1] >= log_cut:
                reach += 1
            lo, hi = (-(w // 2), w - w // 2) if reach >= w // 2 else (-reach, reach + 1)
            for c in range(w):
                i = r * w + c
                p = indptr[i] if fill else 0
                for o in range(lo, hi):
                    c2 = (c + o) % w
                    j = r2 * w + c2
                    rr = 0.0
                    for q in range(nch):
                        t = g[i, q] - g[j, q]
                        rr += t * t
                    e = spatial[abs(o)] - rr * inv_sr
                    if e >= log_cut:
                        if fill:
                            indices[p] = j
                            weights[p] = e
                        p += 1
                if fill:
                    indptr[i] = p
                else:
                    indptr[i + 1] += p


@numba.njit(nogil=True)
def _sparse_normalise(lo, hi, indptr, weights):
    """Exponents to row-normalised weights, in place (sums in float64)."""
    for i in range(lo, hi):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            e = np.exp(np.float64(weights[p]))
            weights[p] = e
            s += e
        for p in range(indptr[i], indptr[i + 1]):
            weights[p] = weights[p] / s


@numba.njit(nogil=True, fastmath=True, boundscheck=False)
def _sparse_pass(lo, hi, indptr, indices, weights, S, out):
    """``out = P S`` on rows ``lo:hi``, eight float64 columns (a fixed width
    the compiler unrolls)."""
    acc = np.empty(8)
    for i in range(lo, hi):
        for q in range(8):
            acc[q] = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            a = np.float64(weights[p])
            c = indices[p]
            for q in range(8):
                acc[q] += a * S[c, q]
        for q in range(8):
            out[i, q] = acc[q]


def _on_two_threads(kernel, lo, hi, *args, split=None):
    """``kernel`` on ``lo:split`` here and ``split:hi`` on the engine's pass
    pool (``selection.passes.run_parts``; the kernels release the GIL)."""
    mid = (lo + hi) // 2 if split is None else split
    ps.run_parts(kernel, [(lo, mid), (mid, hi)], *args)


def exact_sparse(guide, seeds, sigma_r=0.05, sigma_s=0.02, iterations=200, cutoff=1e-9,
                 verbose=False):
    """The paper's filter with the kernel weights under ``cutoff`` (of a
    pixel's weight on itself, 1) dropped: the pairs found row pair by row
    pair (no pixel-distance window), 200 literal passes, seeds held.
    At most 8 layers."""
    h, w = guide.shape[:2]
    n = h * w
    k = seeds.shape[0]
    if k > 8:
        raise ValueError(f"exact_sparse takes at most 8 layers, not {k}")
    g = np.ascontiguousarray(guide.reshape(n, -1), dtype=np.float64)
    theta = 0.5 * np.pi - np.pi * (np.arange(h) + 0.5) / h     # as latlong.pixel_directions
    cosdl = np.cos(2 * np.pi * np.arange(w // 2 + 1) / w)
    t0 = time.perf_counter()
    args = (h, w, np.cos(theta), np.sin(theta), cosdl, g, 1 / sigma_s, 1 / sigma_r,
            float(np.log(cutoff)))
    indptr = np.zeros(n + 1, np.int64)
    _on_two_threads(_sparse_pairs, 0, h, *args, False, indptr,
                    np.zeros(1, np.int32), np.zeros(1, np.float32))
    np.cumsum(indptr, out=indptr)
    nnz = int(indptr[-1])
    indices = np.empty(nnz, np.int32)
    weights = np.empty(nnz, np.float32)
    ends = indptr.copy()
    _on_two_threads(_sparse_pairs, 0, h, *args, True, ends, indices, weights)
    assert np.array_equal(ends[:-1], indptr[1:])
    _on_two_threads(_sparse_normalise, 0, n, indptr, weights)
    if verbose:
        print(f"   sparse kernel: {nnz / 1e6:.0f} M weights ({nnz / n:.0f} a pixel), "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    S = np.zeros((n, 8))
    S[:, :k] = seeds.reshape(k, n).T
    held = S != 0
    vals = S[held]
    out = np.empty_like(S)
    split = int(np.searchsorted(indptr, nnz // 2))
    for _ in range(iterations):
        _on_two_threads(_sparse_pass, 0, n, indptr, indices, weights, S, out, split=split)
        S, out = out, S
        S[held] = vals
    return S[:, :k].T.reshape(k, h, w)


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


#: The filter's binary selections, kept in the repository so that agreement
#: can be checked without recomputing them (tests/test_agreement.py).
REFERENCES = Path(__file__).resolve().parent / "references"


def reference_path(h):
    return REFERENCES / f"filter_{2 * h}x{h}.npz"


def _fingerprint(g, seeds):
    """What a kept reference was computed from: the seeds exactly (a hash),
    the range guide by its per-channel mean and spread (resampling may move
    its last bits from one library version to the next)."""
    g = np.asarray(g, np.float64).reshape(-1, np.shape(g)[-1])
    return (hashlib.sha256(np.ascontiguousarray(seeds, np.float32).tobytes()).hexdigest(),
            g.mean(axis=0), g.std(axis=0))


def save_references(h, entries, kind, cutoff=None):
    """Write ``reference_path(h)`` from ``entries``: (probe index, probe name,
    layer names, guide, seeds, the filter's soft result) each. The other
    probes a file already holds are kept when it was made the same way."""
    path = reference_path(h)
    out = {"kind": np.array(kind), "cutoff": np.array(np.nan if cutoff is None else cutoff)}
    if path.is_file():
        with np.load(path) as old:
            if str(old["kind"]) == kind and np.array_equal(old["cutoff"], out["cutoff"],
                                                           equal_nan=True):
                out.update({key: old[key] for key in old.files if key.startswith("p")})
    for i, probe, names, g, seeds, soft in entries:
        sha, mean, std = _fingerprint(g, seeds)
        selected = soft > 1e-4
        out.update({f"p{i}_probe": np.array(probe), f"p{i}_names": np.array(list(names)),
                    f"p{i}_shape": np.array(selected.shape),
                    f"p{i}_bits": np.packbits(selected.ravel()),
                    f"p{i}_seeds_sha256": np.array(sha), f"p{i}_guide_mean": mean,
                    f"p{i}_guide_std": std})
    REFERENCES.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **out)
    tmp.replace(path)
    return path


def load_reference(h, i, g, seeds):
    """The kept binary selection of probe ``i`` at ``2h x h`` and its layer
    names, or a ``ValueError`` that says why it does not apply."""
    path = reference_path(h)
    if not path.is_file():
        raise ValueError(f"{path} missing: run benchmarks/agreement_exact.py --height {h} "
                         f"--save-references")
    with np.load(path) as z:
        if f"p{i}_bits" not in z:
            raise ValueError(f"{path} holds no reference for probe {i}")
        sha, mean, std = _fingerprint(g, seeds)
        if str(z[f"p{i}_seeds_sha256"]) != sha:
            raise ValueError(f"{path}: probe {i}'s seeds differ from those its reference was "
                             f"computed from (strokes or rasterisation changed): recompute it")
        if not (np.allclose(z[f"p{i}_guide_mean"], mean, rtol=1e-4, atol=1e-5)
                and np.allclose(z[f"p{i}_guide_std"], std, rtol=1e-4, atol=1e-5)):
            raise ValueError(f"{path}: probe {i}'s range guide differs from the one its reference "
                             f"was computed from (probe or resampling changed): recompute it")
        shape = tuple(int(x) for x in z[f"p{i}_shape"])
        bits = np.unpackbits(z[f"p{i}_bits"], count=int(np.prod(shape))).astype(bool)
        return bits.reshape(shape), [str(x) for x in z[f"p{i}_names"]]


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
