"""What the ``emissive`` representation adds to a stage's write: time and bytes.

    .venv/bin/python benchmarks/bench_representation.py [--runs 3] [--width 1600]
    .venv/bin/python benchmarks/bench_representation.py --reference [--runs 5] [--sizes 1600 4096]

Every stage carries both representations (docs/formats/output-stage.md,
"Representations"). Cases: the bundled ``room`` and ``courtyard`` samples
(1024x512) and the synthetic six-layer box room at ``--width`` x
``width / 2`` (every pixel but a distant catch-all local: the worst case);
the default light budget. Per case, median of ``--runs`` in this process:
the emissive representation's computation
(:func:`envydepth_usd.emissive.emissive_representation`), the whole
``write_stage_files`` given it, and of that write the steps ``authoring``,
``texture write`` (the filled dome and the layers' EXRs) and ``layer
write`` (:mod:`envydepth_usd.timing`). Sizes: the stage file, the same
stage with the ``emissive`` variant removed (Sdf, re-exported: what the
variant adds to the file), the residual and the emissive textures.

``--reference``: the emissive representation's computation alone against
its reference composition (tests/reference_emissive.py: the cells, meshes,
textures and fill as they were before their compiled loops), on the
synthetic six-layer box room at each ``--sizes`` width: median wall and CPU
seconds (both threads) of ``--runs`` alternating runs in this process, the
ratio, whether the two are bit for bit the same, and each one's peak
resident memory above what the process held before the call (sampled every
5 ms, in a fresh process per size and implementation).
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import envydepth_usd.usd  # noqa: E402,F401  (registers the schema first)
from envydepth_usd import synthetic  # noqa: E402
from envydepth_usd.annotations import load_annotations, parse_annotations  # noqa: E402
from envydepth_usd.emissive import emissive_representation  # noqa: E402
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.pipeline import extract  # noqa: E402
from envydepth_usd.probe import probe_from_array  # noqa: E402
from envydepth_usd.resources import sample_annotations  # noqa: E402
from envydepth_usd.timing import collect  # noqa: E402
from envydepth_usd.usd.author import REPRESENTATION_SET, write_stage_files  # noqa: E402

import reference_emissive  # noqa: E402
from pxr import Sdf  # noqa: E402

STEPS = ("authoring", "texture write", "layer write")


def synthetic_room(width):
    """The six-layer box room extracted at ``width x width / 2``."""
    room = synthetic.box_room()
    doc = synthetic.room_annotation(room, window_distance=3.0, distant_rest=True)
    probe = probe_from_array(room.render(width // 2, width)[0])
    return extract(parse_annotations(doc), probe=probe)


def cases(width):
    for name in ("room", "courtyard"):
        yield f"bundled {name} (1024x512)", extract(load_annotations(sample_annotations(name)))
    yield f"synthetic room, 6 layers ({width}x{width // 2})", synthetic_room(width)


IMPLEMENTATIONS = {"now": emissive_representation,
                   "reference": reference_emissive.reference_emissive_representation}


def identical(a, b) -> bool:
    """Every array of two representations bit for bit."""
    def same(x, y):
        x, y = np.asarray(x), np.asarray(y)
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()

    fields = ("points", "st", "face_vertex_counts", "face_vertex_indices", "pixels", "texture")
    return (len(a.surfaces) == len(b.surfaces)
            and all(same(getattr(s, f), getattr(t, f))
                    for s, t in zip(a.surfaces, b.surfaces) for f in fields)
            and same(a.dome, b.dome) and same(a.filled, b.filled))


def peak_above(fn):
    """``fn()``'s peak resident memory above the process's before it, bytes
    (``/proc/self/statm`` sampled every 5 ms on a thread)."""
    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    gc.collect()
    base = rss()
    peak, done = [base], threading.Event()

    def sample():
        while not done.wait(0.005):
            peak[0] = max(peak[0], rss())

    th = threading.Thread(target=sample)
    th.start()
    try:
        fn()
    finally:
        done.set()
        th.join()
    return max(peak[0], rss()) - base


def against_reference(sizes, runs):
    """The ``--reference`` table (module docstring)."""
    print("| probe | reference, s (CPU) | now, s (CPU) | ratio | same bits | peak above, GB: "
          "reference / now |")
    print("| --- | --- | --- | --- | --- | --- |")
    small = synthetic_room(256)
    for fn in IMPLEMENTATIONS.values():          # compiled kernels loaded
        fn(small)
    for width in sizes:
        recon = synthetic_room(width)
        wall = {k: [] for k in IMPLEMENTATIONS}
        cpu = {k: [] for k in IMPLEMENTATIONS}
        out = {}
        for _ in range(runs):
            for name, fn in IMPLEMENTATIONS.items():
                out.pop(name, None)
                gc.collect()
                t0, c0 = time.perf_counter(), time.process_time()
                out[name] = fn(recon)
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
        same = identical(out["now"], out["reference"])
        out.clear()
        peaks = [_peak_in_fresh_process(name, width) for name in ("reference", "now")]
        med = statistics.median
        print(f"| {width}x{width // 2} | {med(wall['reference']):.2f} ({med(cpu['reference']):.2f})"
              f" | {med(wall['now']):.2f} ({med(cpu['now']):.2f}) | "
              f"{med(wall['now']) / med(wall['reference']):.2f} | {'yes' if same else 'NO'} | "
              f"{peaks[0] / 1e9:.2f} / {peaks[1] / 1e9:.2f} |", flush=True)


def _peak_in_fresh_process(name, width):
    code = (f"import sys; sys.argv = ['x']; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); "
            "import warnings, bench_representation as b; "
            "warnings.simplefilter('ignore'); "
            f"r = b.synthetic_room({width}); s = b.synthetic_room(256); "
            f"fn = b.IMPLEMENTATIONS[{name!r}]; fn(s); del s; "
            "print(b.peak_above(lambda: fn(r)))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(res.stdout.split()[-1])


def size_without_emissive(stage: Path) -> int:
    """Bytes of the stage re-exported with its ``emissive`` variant removed."""
    layer = Sdf.Layer.OpenAsAnonymous(str(stage))
    vset = layer.GetPrimAtPath("/EnvyDepth").variantSets[REPRESENTATION_SET]
    vset.RemoveVariant(vset.variants["emissive"])
    out = stage.with_name("lights_only" + stage.suffix)
    layer.Export(str(out))
    return out.stat().st_size


def mb(n):
    return f"{n / 1e6:.1f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--reference", action="store_true",
                    help="the computation alone against its reference composition")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1600, 4096])
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EnvyDepthWarning)
    if args.reference:
        against_reference(args.sizes, args.runs)
        return
    print("| case | emissive computed, s | whole write, s | authoring | texture write | "
          "layer write | stage, MB | without `emissive`, MB | residual, MB | "
          "emissive textures, MB (files) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for label, recon in cases(args.width):
        compute, whole, steps = [], [], {k: [] for k in STEPS}
        for _ in range(args.runs):
            t0 = time.perf_counter()
            emissive = emissive_representation(recon)
            compute.append(time.perf_counter() - t0)
            with tempfile.TemporaryDirectory() as tmp:
                with collect() as prof:
                    t0 = time.perf_counter()
                    w = write_stage_files(recon, Path(tmp) / "s.usdc", emissive=emissive)
                    whole.append(time.perf_counter() - t0)
                for k in STEPS:
                    steps[k].append(prof.seconds.get(k, 0.0))
                sizes = (w.stage.stat().st_size, size_without_emissive(w.stage),
                         w.residual.stat().st_size, sum(p.stat().st_size for p in w.textures),
                         len(w.textures))
        med = statistics.median
        print(f"| {label} | {med(compute):.2f} | {med(whole):.2f} | "
              + " | ".join(f"{med(steps[k]):.2f}" for k in STEPS)
              + f" | {mb(sizes[0])} | {mb(sizes[1])} | {mb(sizes[2])} | {mb(sizes[3])} "
              f"({sizes[4]}) |", flush=True)


if __name__ == "__main__":
    main()
