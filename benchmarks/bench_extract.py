"""Where ``envydepth extract``'s time goes, step by step, and its ratio to the selection.

    .venv/bin/python benchmarks/bench_extract.py [--runs 3] [--sizes 1600 2048 4096]
        [--lights 4096] [--tree PATH] [--start-runs 5]

For each width W the synthetic box room is rendered at W x W/2 and written
as an EXR with a six-layer annotation document (window, lamp, floor,
ceiling, walls and a distant ``rest``); then, in a fresh process per size
(so that its peak resident memory, ``ru_maxrss``, is that size's alone), the
export the CLI runs (``export.export_stage``: probe read, selection,
primitives and VPLs, light-budget reduction, authoring, finite check, layer
write; on the writer's second thread beside them the emissive representation
and the residual and texture writes) runs ``--runs`` times under
``timing.collect``. Printed per size: each step's median (the second
thread's apart), the whole's median, the median ratio
whole / selection (each run's own), and the peak RSS. The imports a cold
``envydepth extract`` pays before any work (numba, the engine, pxr) are
timed once per process, apart. Then the start-up of ``envydepth --help``
and ``envydepth info STAGE`` (median of ``--start-runs`` fresh processes,
beside a bare ``python -c pass``).

``--ab-thread RUNS`` also times the stage write alone (everything after the
extraction) at the first size, in this process, taking turns: the textures
on their second thread (the writer's default) against the same steps one
after the other on the calling thread (``texture_thread=False``): the
median of each and their ratio.

``--fully-local RUNS`` also times ``usd.write_stage`` of a fully local
1024x512 reconstruction (every pixel a VPL on a floor or a ceiling, 524,288
VPLs, built without the pipeline): the stage write's worst case.

``--tree PATH`` runs the same on another checkout of the project (an older
commit, ``git worktree add``), its steps timed by wrapping its functions
(``reduce_vpls``, ``non_finite_attributes``, the residual and layer writes)
where it has no ``timing`` module: the before / after of a change, on the
same machine under the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

STEPS = ("probe read", "distant sources", "selection", "primitives + VPLs", "residual (copy)",
         "emissive representation", "reduction", "authoring",
         "waiting for the emissive representation", "finite check", "residual write",
         "texture write", "layer write", "waiting for the textures", "other")
#: The steps the writer runs on its second thread, overlapping the others.
BESIDE = ("emissive representation", "residual write", "texture write")


def prepare(folder: Path, width: int) -> Path:
    """The room probe (EXR) and its six-layer document in ``folder``."""
    from envydepth_usd.imagefile import write_exr
    from envydepth_usd.synthetic import box_room, room_annotation

    room = box_room()
    write_exr(folder / "probe.exr", room.render(width // 2, width)[0])
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0, distant_rest=True)
    path = folder / "ann.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def _wrap_old_tree(prof):
    """Step timers on a checkout without ``timing``: wrap its functions."""
    from envydepth_usd import lights
    from envydepth_usd.usd import author

    def timed(module, name, step):
        fn = getattr(module, name)

        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                prof[step] = prof.get(step, 0.0) + time.perf_counter() - t0
        setattr(module, name, wrapper)

    for module in (author, lights):
        if hasattr(module, "reduce_vpls"):
            timed(module, "reduce_vpls", "reduction")
    timed(author, "_build_stage", "authoring (with reduction)")
    timed(author, "non_finite_attributes", "finite check")
    timed(author, "_write_residual", "residual write")
    timed(author, "_export_layer", "layer write")


def fully_local_case(h=512, w=1024):
    import numpy as np

    from envydepth_usd.annotations import parse_annotations
    """A reconstruction whose every pixel is a VPL: the top half on a
    ceiling, the bottom half on a floor (the stage write's worst case)."""
    from envydepth_usd.latlong import pixel_directions, pixel_solid_angles
    from envydepth_usd.reconstruction import LayerResult, Reconstruction
    from envydepth_usd.vpl import make_vpls
    rng = np.random.default_rng(0)
    radiance = rng.uniform(0.1, 2.0, size=(h, w, 3)).astype(np.float32)
    ann = parse_annotations({
        "format": "envydepth-annotations", "version": 1, "probe": "p.exr",
        "layers": [{"name": "ceiling", "primitive": {"type": "horizontal_plane", "height": 2.0}},
                   {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -1.5}}]})
    dirs, omega = pixel_directions(h, w), pixel_solid_angles(h, w)
    top = np.zeros((h, w), bool)
    top[: h // 2] = True
    layers = []
    for lay, mask, height in ((ann.layers[0], top, 2.0), (ann.layers[1], ~top, -1.5)):
        r, c = np.nonzero(mask)
        d = dirs[r, c]
        n = np.broadcast_to((0.0, -np.sign(height), 0.0), d.shape).copy()
        vpls = make_vpls(d, height / d[:, 1], n, radiance[r, c].astype(np.float64),
                         omega[r, c], np.stack([r, c], axis=1))
        layers.append(LayerResult(layer=lay, selection=mask, local=mask, vpls=vpls))
    return Reconstruction(annotations=ann, radiance=radiance, residual=np.zeros_like(radiance),
                          owner=np.where(top, 0, 1), layers=layers)


def time_fully_local(runs):
    from envydepth_usd import usd

    rec = fully_local_case()
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            t0 = time.perf_counter()
            usd.write_stage(rec, Path(tmp) / "big.usdc")
            times.append(time.perf_counter() - t0)
    return times, rec.vpl_count()


def ab_thread(width: int, runs: int, lights: int) -> None:
    """The write with its textures beside it against one after the other."""
    import warnings

    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.errors import EnvyDepthWarning
    from envydepth_usd.pipeline import extract
    from envydepth_usd.usd.author import write_stage_files
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        folder = Path(tmp)
        t0 = time.perf_counter()
        recon = extract(load_annotations(prepare(folder, width)))
        extraction = time.perf_counter() - t0
        write_stage_files(recon, folder / "warm.usdc", lights=lights)
        times = {True: [], False: []}
        for i in range(runs):
            for beside in (True, False):
                t0 = time.perf_counter()
                w = write_stage_files(recon, folder / f"s{i}{beside}.usdc", lights=lights,
                                      texture_thread=beside)
                times[beside].append(time.perf_counter() - t0)
                w.stage.unlink()
    a, b = statistics.median(times[True]), statistics.median(times[False])
    print(f"\n{width}x{width // 2} stage write alone (the extraction before it: "
          f"{extraction:.2f} s), median of {runs}, taking turns in one process:\n"
          f"  textures beside the authoring  {a:7.3f} s\n"
          f"  one step after the other       {b:7.3f} s\n"
          f"  ratio {a / b:.2f}; load average {os.getloadavg()[0]:.1f}", flush=True)


def child(folder: str, runs: int, lights: int) -> None:
    """Run the exports in this (fresh) process; print the figures as JSON."""
    import resource
    import warnings

    t0 = time.perf_counter()
    from envydepth_usd import pipeline, usd  # noqa: F401  (numba, the engine, pxr)
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.errors import EnvyDepthWarning
    from envydepth_usd.export import export_stage
    imports = time.perf_counter() - t0
    timing = None
    if (Path.cwd() / "envydepth_usd" / "timing.py").is_file():    # the tree measured
        from envydepth_usd import timing
    folder = Path(folder)
    ann = load_annotations(folder / "ann.json")
    old = {}
    if timing is None:
        _wrap_old_tree(old)
    results = []
    for i in range(runs):
        old.clear()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EnvyDepthWarning)
            t1 = time.perf_counter()
            if timing is not None:
                with timing.collect() as prof:
                    res = export_stage(ann, folder / f"stage{i}.usdc", lights=lights)
                steps = dict(prof.seconds)
                beside = dict(getattr(prof, "beside", {}))
            else:
                res = export_stage(ann, folder / f"stage{i}.usdc", lights=lights)
                steps = dict(old)
                steps["authoring"] = steps.pop("authoring (with reduction)") - steps["reduction"]
                beside = {}
            whole = time.perf_counter() - t1
        labels = {"probe": "probe read", "sun": "distant sources", "selection": "selection",
                  "primitives": "primitives + VPLs", "residual": "residual (copy)"}
        for k, label in labels.items():
            if k in res.recon.timings:          # an older tree may not time every step
                steps[label] = res.recon.timings[k]
        steps["other"] = whole - sum(steps.values())
        results.append({"steps": steps, "beside": beside, "whole": whole,
                        "vpls": res.recon.vpl_count(),
                        "load": os.getloadavg()[0]})
        if i + 1 < runs:            # a new stage name each run: its residual is written too
            res.stage.unlink()
            res.residual.unlink()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
    print(json.dumps({"imports": imports, "runs": results, "peak": peak}))


def start_up(tree: Path, stage: Path, runs: int) -> dict:
    """Median wall seconds of fresh processes: bare Python, --help, info."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    small = tree / "sample_stages" / "room" / "room_256.usdc"
    cases = {"python -c pass": ["-c", "pass"],
             "envydepth --help": ["-m", "envydepth_usd.cli", "--help"],
             "envydepth info (bundled 256x128 stage)": ["-m", "envydepth_usd.cli", "info",
                                                        str(small)],
             "envydepth info (this 1600x800 stage)": ["-m", "envydepth_usd.cli", "info",
                                                      str(stage)]}
    out = {}
    for name, args in cases.items():
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, *args], env=env, cwd=tree, capture_output=True,
                           check=True)
            times.append(time.perf_counter() - t0)
        out[name] = statistics.median(times)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="exports per size (median)")
    ap.add_argument("--large-runs", type=int, default=1,
                    help="exports at widths above 2048 (default 1)")
    ap.add_argument("--sizes", type=int, nargs="*", default=[1600, 2048, 4096])
    ap.add_argument("--lights", type=int, default=4096, help="light budget (the default)")
    ap.add_argument("--tree", type=Path, default=ROOT, help="checkout to measure")
    ap.add_argument("--start-runs", type=int, default=5)
    ap.add_argument("--fully-local", type=int, default=0, metavar="RUNS",
                    help="also time write_stage of a fully local 1024x512 reconstruction "
                         "(524,288 VPLs on a floor and a ceiling, built without the pipeline)")
    ap.add_argument("--ab-thread", type=int, default=0, metavar="RUNS",
                    help="also time the stage write with its textures on a second thread "
                         "against one step after the other, in this process")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child[0], int(args.child[1]), int(args.child[2]))
        return 0
    tree = args.tree.resolve()
    sys.path.insert(0, str(tree))
    env = dict(os.environ, PYTHONPATH=str(tree))
    print(f"tree {tree}, light budget {args.lights}")
    if args.fully_local > 0:
        times, nvpl = time_fully_local(args.fully_local)
        print(f"1024x512 fully local ({nvpl:,} VPLs), write_stage alone: median "
              f"{statistics.median(times):.3f} s (spread {max(times) - min(times):.3f} s)")
    if args.ab_thread > 0 and args.sizes:
        ab_thread(args.sizes[0], args.ab_thread, args.lights)
    stage_for_info = None
    with tempfile.TemporaryDirectory() as tmp:
        for width in args.sizes:
            folder = Path(tmp) / str(width)
            folder.mkdir()
            prepare(folder, width)
            runs = args.runs if width <= 2048 else args.large_runs
            p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child",
                                str(folder), str(runs), str(args.lights)],
                               capture_output=True, text=True, env=env, cwd=tree)
            if p.returncode != 0:
                print(p.stderr[-3000:])
                return 1
            r = json.loads(p.stdout.strip().splitlines()[-1])
            whole = [x["whole"] for x in r["runs"]]
            ratio = [x["whole"] / x["steps"]["selection"] for x in r["runs"]]
            print(f"\n{width}x{width // 2}, six layers, {r['runs'][0]['vpls']:,} VPLs: median of "
                  f"{runs} (imports before the first, once: {r['imports']:.2f} s)")
            names = [s for s in STEPS if any(s in x["steps"] for x in r["runs"])]
            for s in names:
                v = statistics.median(x["steps"].get(s, 0.0) for x in r["runs"])
                print(f"  {s:<40} {v:7.3f} s  {100 * v / statistics.median(whole):5.1f} %")
            beside = [s for s in BESIDE if any(s in x.get("beside", {}) for x in r["runs"])]
            if beside:
                print("  on the writer's second thread, overlapping the steps above:")
            for s in beside:
                v = statistics.median(x["beside"].get(s, 0.0) for x in r["runs"])
                print(f"    {s:<38} {v:7.3f} s")
            print(f"  {'whole':<40} {statistics.median(whole):7.3f} s  "
                  f"(spread {max(whole) - min(whole):.3f} s; the first run {whole[0]:.3f} s)")
            print(f"  whole / selection {statistics.median(ratio):.2f}x (each run's: "
                  f"{', '.join(f'{x:.2f}' for x in ratio)}); peak RSS {r['peak'] / 2 ** 30:.2f} GiB; "
                  f"load average {statistics.median(x['load'] for x in r['runs']):.1f}", flush=True)
            if stage_for_info is None:
                stage_for_info = folder / f"stage{runs - 1}.usdc"
        if stage_for_info is not None and args.start_runs > 0:
            print(f"\nstart-up, median of {args.start_runs} fresh processes:")
            for name, v in start_up(tree, stage_for_info, args.start_runs).items():
                print(f"  {name:<40} {v:6.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
