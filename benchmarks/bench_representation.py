"""What the ``emissive`` representation adds to a stage's write: time and bytes.

    .venv/bin/python benchmarks/bench_representation.py [--runs 3] [--width 1600]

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
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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

from pxr import Sdf  # noqa: E402

STEPS = ("authoring", "texture write", "layer write")


def cases(width):
    for name in ("room", "courtyard"):
        yield f"bundled {name} (1024x512)", extract(load_annotations(sample_annotations(name)))
    room = synthetic.box_room()
    doc = synthetic.room_annotation(room, window_distance=3.0)
    doc["layers"].append({"name": "rest", "primitive": {"type": "distant"},
                          "strokes": [{"mode": "include", "radius_deg": 2.0,
                                       "points": [[0.5, 0.5]]}]})
    probe = probe_from_array(room.render(width // 2, width)[0])
    yield (f"synthetic room, 6 layers ({width}x{width // 2})",
           extract(parse_annotations(doc), probe=probe))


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
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EnvyDepthWarning)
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
