"""The output stage's write: the writer against the frozen reference writer.

    .venv/bin/python benchmarks/bench_write.py [--runs 5] [--width 1600] [--profile] [--room-only]

Cases: the synthetic box room with six layers (window, lamp, floor, ceiling,
walls and a distant catch-all) at ``--width`` x ``width / 2``, and the
bundled ``room`` and ``courtyard`` samples (1024x512); the default light
budget. Each run writes the stage (.usdc) and its residual into a fresh
folder with ``usd.write_stage_files`` and with the reference writer
(tests/reference_writer.py: the per-attribute authoring the bulk authoring
replaced, frozen), alternately, in this process; printed: the median of
each, its spread, and the ratio new / reference. Both stages are compared
value for value once (``layer_differences``). ``--profile`` adds the
writer's own steps, from cProfile (cumulative seconds of one write, with
the profiler's overhead), for the first case.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import sys
import tempfile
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
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.pipeline import extract  # noqa: E402
from envydepth_usd.probe import probe_from_array  # noqa: E402
from envydepth_usd.resources import sample_annotations  # noqa: E402
from envydepth_usd.usd.author import write_stage_files  # noqa: E402

import reference_writer as ref  # noqa: E402
from pxr import Sdf  # noqa: E402

#: The steps shown by --profile: function name -> label (the reference
#: writer's functions of the same name are the same steps).
STEPS = {"write_stage_files": "whole write",
         "write_reference": "whole write",
         "reduce_vpls": "light-budget reduction (lights.reduce_vpls)",
         "allocate_budget": "budget split (lights.allocate_budget)",
         "author_lights": "lightRepresentation variants, one call a spec",
         "lights_layer": "lightRepresentation variants as usda text",
         "lights_prim_text": "  of which: the text",
         "parse_usda": "  of which: its parse",
         "place_lights": "  moving them into place",
         "_author_proxy": "proxy mesh",
         "author_proxy": "proxy mesh",
         "proxy_faces": "  of which: its quads (proxy_faces)",
         "_author_vpls": "VPL points",
         "author_vpls": "VPL points",
         "non_finite_attributes": "non-finite check (walk of the layer)",
         "write_texture": "textures (EXR; cProfile sees the calling thread only)",
         "_export_layer": "usdc write (Sdf.Layer.Export)"}


def room_case(width):
    room = synthetic.box_room()
    doc = synthetic.room_annotation(room, window_distance=3.0, distant_rest=True)
    probe = probe_from_array(room.render(width // 2, width)[0])
    return f"{width}x{width // 2} synthetic room, 6 layers", extract(parse_annotations(doc),
                                                                      probe=probe)


def sample_case(name):
    recon = extract(load_annotations(sample_annotations(name)))
    h, w = recon.radiance.shape[:2]
    return f"{w}x{h} {name} sample, {len(recon.layers)} layers", recon


def time_case(recon, runs):
    new, old = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            for times, write in ((new, write_stage_files), (old, ref.write_reference)):
                folder = Path(tmp) / f"{write.__name__}{i}"
                folder.mkdir()
                t0 = time.perf_counter()
                write(recon, folder / "s.usdc")
                times.append(time.perf_counter() - t0)
        a = Sdf.Layer.OpenAsAnonymous(str(Path(tmp) / "write_stage_files0" / "s.usdc"))
        b = Sdf.Layer.OpenAsAnonymous(str(Path(tmp) / "write_reference0" / "s.usdc"))
        same = ref.layer_differences(a, b) == []
    return new, old, same


def profile_steps(recon, write):
    """{label: cumulative seconds} of one write under cProfile."""
    with tempfile.TemporaryDirectory() as tmp:
        prof = cProfile.Profile()
        prof.enable()
        write(recon, Path(tmp) / "s.usdc")
        prof.disable()
    cumulative = {}
    for (_, _, fn), (_, _, _, ct, _) in pstats.Stats(prof).stats.items():
        if fn in STEPS:
            cumulative[STEPS[fn]] = cumulative.get(STEPS[fn], 0.0) + ct
    return cumulative


def _s(t):
    return "-" if t is None else f"{t:.3f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--room-only", action="store_true",
                    help="only the synthetic room (the bundled samples left out)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EnvyDepthWarning)
    cases = [room_case(args.width)]
    if not args.room_only:
        cases += [sample_case("room"), sample_case("courtyard")]
    print(f"median of {args.runs} runs, default light budget, .usdc\n")
    print(f"{'case':<42} {'VPLs':>9} {'writer':>9} {'reference':>10} {'ratio':>6}  same stage")
    for name, recon in cases:
        new, old, same = time_case(recon, args.runs)
        mn, mo = statistics.median(new), statistics.median(old)
        print(f"{name:<42} {recon.vpl_count():>9,} {mn:8.3f}s {mo:9.3f}s {mn / mo:6.2f}  "
              f"{'yes' if same else 'NO'}   (spread {max(new) - min(new):.3f} s / "
              f"{max(old) - min(old):.3f} s)")
    if args.profile:
        name, recon = cases[0]
        new = profile_steps(recon, write_stage_files)
        old = profile_steps(recon, ref.write_reference)
        print(f"\nsteps, {name} (cProfile: cumulative seconds of one write, with the "
              "profiler's overhead)")
        print(f"  {'step':<50} {'reference':>9} {'writer':>9}")
        for label in dict.fromkeys(STEPS.values()):
            if label in new or label in old:
                print(f"  {label:<50} {_s(old.get(label)):>9} {_s(new.get(label)):>9}")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
