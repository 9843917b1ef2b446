"""The agreement cases and the paper's filter at sizes its dense form cannot
take: test references, which the benchmarks use too.

* :func:`probes` and :func:`agreement_case`: the benchmark probes (the
  synthetic room, Debian blender-data's CC0 courtyard and interior with
  their annotations) and their range guide and seeds at ``2h x h``.
* :func:`save_references` and :func:`load_reference`: the filter's binary
  selections kept in ``benchmarks/references/filter_<W>x<H>.npz`` with a
  fingerprint of their inputs (made by ``benchmarks/agreement_exact.py
  --save-references``, checked against in ``test_agreement.py``).
* :func:`exact_sparse`: the filter with only its negligible kernel weights
  dropped, the reference at 512x256 where the dense kernel takes 68 GB
  (checked against ``propagate_exact`` in ``test_selection.py``).
* :func:`band_probe`: a band of another grey between two strokes, its edges
  anti-aliased (``benchmarks/edge_leak.py``).
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import numba
import numpy as np
from scipy.ndimage import gaussian_filter1d

from envydepth_usd import selection as sel
from envydepth_usd import synthetic
from envydepth_usd.annotations import load_annotations, parse_annotations
from envydepth_usd.selection import passes as ps
from envydepth_usd.strokes import rasterize_strokes

ROOT = Path(__file__).resolve().parents[1]

#: Debian's blender-data ships the CC0 probes here (as in conftest.py).
WORLDS = Path(os.environ.get("ENVYDEPTH_BLENDER_WORLDS",
                             "/usr/share/blender/datafiles/studiolights/world"))


def resample(rad, h):
    from skimage.transform import resize
    if rad.shape[0] == h:
        return rad
    return resize(rad, (h, 2 * h), order=1, anti_aliasing=h < rad.shape[0]).astype(np.float32)


def probes():
    """(name, full-res radiance, layers) for each benchmark probe."""
    room = synthetic.box_room()
    rad, _, _ = room.render(1024, 2048, supersample=1)
    doc = synthetic.room_annotation(room, window_distance=3.0)
    doc["layers"].append({"name": "rest", "primitive": {"type": "distant"},
                          "strokes": [{"mode": "include", "radius_deg": 2.0, "points": [[0.5, 0.47]]}]})
    out = [("room (synthetic)", rad, parse_annotations(doc).layers)]
    from envydepth_usd.probe import read_probe
    from envydepth_usd.resources import sample_annotations
    own = {"courtyard": sample_annotations("courtyard"),
           "interior": ROOT / "benchmarks" / "annotations" / "interior.json"}
    for name in ("courtyard", "interior"):
        p = WORLDS / f"{name}.exr"
        if not p.is_file():
            print(f"({name}: skipped, apt-get install blender-data)")
            continue
        layers = list(load_annotations(own[name]).layers)
        if name == "courtyard":
            # The sample's four layers plus three bands whose extent no image
            # edge bounds (a short include stroke and an exclude line each):
            # fronts, the hardest case for any approximation of the filter.
            layers += parse_annotations({
                "format": "envydepth-annotations", "version": 1, "probe": "x",
                "layers": [{"name": f"band{i}", "primitive": {"type": "distant"},
                            "strokes": [{"mode": "include", "radius_deg": 2.0,
                                         "points": [[0.1 + 0.3 * i, 0.55], [0.2 + 0.3 * i, 0.55]]},
                                        {"mode": "exclude", "radius_deg": 2.0,
                                         "points": [[0.05, 0.3], [0.95, 0.3]]}]}
                           for i in range(3)]}).layers
        out.append((f"{name} (real, CC0)", np.asarray(read_probe(p).radiance), tuple(layers)))
    return out


def agreement_case(full, layers, h):
    """The probe at ``2h x h``: its range encoding, the seeds of its first six
    layers that have an include stroke, and those layers' names."""
    g = sel.range_guide(resample(full, h))
    seeds = np.stack([rasterize_strokes(l.strokes, h, 2 * h) for l in layers[:6]])
    active = [k for k in range(len(seeds)) if (seeds[k] > 0).any()]
    return g, seeds[active], [layers[k].name for k in active]


#: The filter's binary selections, kept in the repository so that agreement
#: can be checked without recomputing them (tests/test_agreement.py).
REFERENCES = ROOT / "benchmarks" / "references"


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
