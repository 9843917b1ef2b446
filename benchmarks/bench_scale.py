"""Time and peak memory of ``envydepth extract`` by probe size, beside the
up-front memory estimate (``envydepth_usd.memory``).

    .venv/bin/python benchmarks/bench_scale.py [--sizes 1024 2048 4096] [--selection fine]

For each width W the synthetic box room (5 layers: window, lamp, floor,
ceiling, walls) is rendered at W x W/2 and written as an EXR with its
annotation document; then ``envydepth extract`` runs in a fresh process
(so its peak resident memory, ``ru_maxrss``, is that run's alone) writing a
.usdc stage. Printed per size: wall time, peak RSS, the estimate and the
estimate's error. The estimate must stay within 25 % of the measured peak.

Measured on a 2-core machine (fine engine, default sigma_s; the estimate of
the model as committed; 2026-12-17, both representations)::

         probe     time  peak RSS  estimate
      512x256      2.5s    0.54GB    0.65GB
     1024x512      4.9s    0.75GB    0.78GB
    2048x1024      8.7s    1.36GB    1.29GB
    4096x2048     22.8s    3.36GB    3.37GB

and, before the emissive representation (the model then: 390 MB + 235 B a
pixel), 8192x4096 in 151 s at 11.30 GB (the model now: 11.67 GB); with
``--sigma-s 1e-4`` (a work grid as fine as the probe): 512x256 0.86 GB,
1024x512 4.39 GB; ``--sigma-s 1e-3`` at 1024x512 (a 211x422 grid): 0.82 GB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def child(folder: str, engine: str) -> None:
    """Run one extraction in this (fresh) process and print the figures."""
    import contextlib
    import io
    import resource

    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.cli import main
    from envydepth_usd.memory import available_bytes, run_estimate

    folder = Path(folder)
    ann = load_annotations(folder / "ann.json")
    estimate = run_estimate(ann, None, engine, None)
    t0 = time.perf_counter()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["-q", "extract", str(folder / "ann.json"), "-o", str(folder / "s.usdc"),
                   "--selection", engine])
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
    print(json.dumps({"rc": rc, "seconds": seconds, "peak": peak, "estimate": estimate,
                      "available": available_bytes(), "stderr": err.getvalue()[-500:]}))


def prepare(folder: Path, width: int, sigma_s=None) -> None:
    from envydepth_usd.imagefile import write_exr
    from envydepth_usd.synthetic import box_room, room_annotation

    room = box_room()
    write_exr(folder / "probe.exr", room.render(width // 2, width)[0])
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0)
    if sigma_s is not None:
        doc["selection"]["sigma_s"] = sigma_s
    (folder / "ann.json").write_text(json.dumps(doc), encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048, 4096],
                    help="probe widths (height = width / 2)")
    ap.add_argument("--selection", default="fine")
    ap.add_argument("--sigma-s", type=float, default=None,
                    help="the documents' sigma_s (small: a finer work grid)")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return 0
    print(f"{'probe':>10} {'time':>8} {'peak RSS':>9} {'estimate':>9} {'error':>7}")
    worst = 0.0
    for width in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            prepare(Path(tmp), width, args.sigma_s)
            p = subprocess.run([sys.executable, __file__, "--child", tmp, args.selection],
                               capture_output=True, text=True)
        if p.returncode != 0:
            print(p.stderr[-2000:])
            return 1
        r = json.loads(p.stdout.strip().splitlines()[-1])
        note = "" if r["rc"] == 0 else f"  (exit {r['rc']}: {r['stderr'].strip()[-90:]})"
        error = r["estimate"] / r["peak"] - 1.0
        worst = max(worst, abs(error))
        print(f"{width:>5}x{width // 2:<4} {r['seconds']:>7.1f}s {r['peak'] / 1e9:>7.2f}GB "
              f"{r['estimate'] / 1e9:>7.2f}GB {100 * error:>+6.1f}%{note}", flush=True)
    print(f"largest estimate error: {100 * worst:.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
