"""The panel's responsiveness while propagation runs, on a 1600x800 probe.

Measured on the real panel (offscreen Qt), with the synthetic room:

* **UI-thread stall**: a 5 ms ``QTimer`` heartbeat on the UI thread records
  the longest gap between its ticks while the worker propagates (from the
  stroke until the 3D preview is on screen); the stall is that gap minus the
  5 ms period. Target: at most 50 ms.
  Also recorded: the most CPU time the UI thread itself used between two
  ticks (``time.thread_time``), which separates our work from the time the
  OS scheduler or the GIL withheld the CPU.
* **stroke-to-overlay latency**: from the stroke's edit (what the mouse
  release triggers) until the updated partition overlay is on screen
  (``previewApplied``), and until the 3D preview is (``preview3dApplied``).
  Targets: 60 ms and 300 ms.
* **Export stage against the CLI**: the panel's *Export stage* (its export
  thread, the probe already loaded) until ``exported``, and ``envydepth
  extract`` of the same document and probe (written as an EXR) through
  ``cli.main`` in the same process, taking turns (``--export-runs``).

Each run paints one more stroke on a document that already has the room's
layers; the figures are the median (and max) over the runs.

Usage::

    QT_QPA_PLATFORM=offscreen .venv/bin/python benchmarks/bench_gui.py [--runs 7]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from envydepth_usd import synthetic  # noqa: E402
from envydepth_usd.annotations import Stroke, parse_annotations  # noqa: E402
from envydepth_usd.probe import probe_from_array  # noqa: E402
from envydepth_usd.ui import model as m  # noqa: E402
from envydepth_usd.ui.panel import EnvyDepthPanel  # noqa: E402
from envydepth_usd.ui.qt import QtCore, QtWidgets  # noqa: E402


class Heartbeat:
    """Longest gap between ticks of a 5 ms timer on the UI thread."""

    def __init__(self, period_ms=5):
        self.period = period_ms / 1000.0
        self.timer = QtCore.QTimer()
        self.timer.setTimerType(QtCore.Qt.PreciseTimer)
        self.timer.setInterval(period_ms)
        self.timer.timeout.connect(self._tick)
        self.reset()

    def reset(self):
        self.last = time.perf_counter()
        self.last_cpu = time.thread_time()
        self.max_gap = 0.0
        self.max_cpu = 0.0

    def _tick(self):
        # wall gap: what the user sees; CPU the UI thread itself used in the
        # gap: the part that is ours rather than the OS scheduler's
        now, cpu = time.perf_counter(), time.thread_time()
        self.max_gap = max(self.max_gap, now - self.last)
        self.max_cpu = max(self.max_cpu, cpu - self.last_cpu)
        self.last, self.last_cpu = now, cpu


#: Block until an event arrives, as an application's event loop does when idle
#: (the 5 ms heartbeat guarantees one at least every 5 ms). Spinning on
#: processEvents instead would keep the UI thread busy and holding the GIL,
#: competing with the worker in a way no real session does.
_WAIT = QtCore.QEventLoop.AllEvents | QtCore.QEventLoop.WaitForMoreEvents


def wait(app, cond, timeout=60.0):
    t0 = time.perf_counter()
    while not cond():
        app.processEvents(_WAIT)
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError("the panel did not update")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--export-runs", type=int, default=2,
                    help="Export stage / CLI extract pairs (0: none)")
    ap.add_argument("--switch-interval", type=float, default=None,
                    help="sys.setswitchinterval for the run (seconds; Python's default 0.005)")
    args = ap.parse_args(argv)
    if args.switch_interval:
        from envydepth_usd.ui import worker
        worker.SWITCH_INTERVAL = args.switch_interval       # what the worker would set
        sys.setswitchinterval(args.switch_interval)
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])
    room = synthetic.box_room()
    w = args.width
    rad, _, _ = room.render(w // 2, w)
    probe = probe_from_array(rad, path="room.exr")
    ann = parse_annotations(synthetic.room_annotation(room, window_distance=3.0))
    doc = m.Document.from_annotations(ann)
    panel = EnvyDepthPanel()
    panel.resize(1400, 800)
    panel.show()
    beat = Heartbeat()
    beat.timer.start()

    # The machine's own noise floor: the same heartbeat with nothing running.
    idle = []
    for _ in range(3):
        beat.reset()
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 1.0:
            app.processEvents(_WAIT)
        idle.append(beat.max_gap - beat.period)
    print(f"idle heartbeat (nothing running), longest gap beyond 5 ms: "
          f"median {1000 * np.median(idle):.0f} ms, max {1000 * max(idle):.0f} ms; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")

    t0 = time.perf_counter()
    beat.reset()
    panel.set_document(doc, probe)
    wait(app, lambda: panel.preview3d_gen == panel.generations.latest and panel.image_ready())
    first = time.perf_counter() - t0
    first_stall = beat.max_gap - beat.period
    print(f"{w}x{w // 2}, {len(doc.layers)} layers: open + first propagation {first:.2f} s "
          f"(tone mapping, session set-up, 3D preview), longest stall {1000 * first_stall:.0f} ms")

    stalls, busy, overlay, full = [], [], [], []
    rng = np.random.default_rng(1)
    for run in range(args.runs):
        k = run % len(doc.layers)
        u = float(rng.uniform(0.05, 0.9))
        v = 0.86 if doc.layers[k].primitive.type == "horizontal_plane" and \
            doc.layers[k].primitive.params["height"] < 0 else 0.5
        stroke = Stroke("include", 2.0, ((u, v), (min(u + 0.05, 0.99), v)))
        app.processEvents()
        beat.reset()
        t0 = time.perf_counter()
        panel.edit(m.add_stroke, k, stroke)
        gen = panel.generations.latest
        wait(app, lambda gen=gen: panel.applied_generation() == gen)
        overlay.append(time.perf_counter() - t0)
        wait(app, lambda gen=gen: panel.preview3d_gen == gen)
        full.append(time.perf_counter() - t0)
        stalls.append(beat.max_gap - beat.period)
        busy.append(beat.max_cpu)
    exports = time_exports(app, panel, rad, args.export_runs)
    panel.shutdown()

    def fmt(xs):
        xs = 1000 * np.asarray(xs)
        return f"median {np.median(xs):.0f} ms, max {xs.max():.0f} ms"

    print(f"GIL switch interval {sys.getswitchinterval() * 1000:.0f} ms")
    print(f"one stroke ({args.runs} runs): longest UI-thread stall {fmt(stalls)} (target <= 50 ms)")
    print(f"  most UI-thread CPU between two ticks: {fmt(busy)}")
    print(f"  stroke -> partition overlay on screen: {fmt(overlay)}")
    print(f"  stroke -> 3D preview on screen:        {fmt(full)} (target <= 300 ms)")
    if exports:
        gui, cli = (np.median(x) for x in exports)
        print(f"Export stage ({len(exports[0])} runs): median {gui:.2f} s; envydepth extract "
              f"(cli.main, same process, probe read from EXR): {cli:.2f} s; "
              f"Export stage / CLI {gui / cli:.2f}x")
    return 0


def time_exports(app, panel, rad, runs):
    """(panel seconds, CLI seconds) of ``runs`` exports each, taking turns."""
    import json
    import tempfile

    from envydepth_usd.cli import main as cli_main
    from envydepth_usd.imagefile import write_exr

    if runs <= 0:
        return None
    gui, cli = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_exr(tmp / "room.exr", rad)
        doc = panel.doc.to_annotations().to_dict()
        doc["probe"] = "room.exr"
        (tmp / "room.json").write_text(json.dumps(doc), encoding="utf-8")
        for i in range(runs):
            done = []
            panel.exported.connect(done.append)
            panel.exportFailed.connect(done.append)
            t0 = time.perf_counter()
            panel.export_stage(str(tmp / f"panel{i}.usdc"))
            wait(app, lambda done=done: done, timeout=900)
            gui.append(time.perf_counter() - t0)
            panel.exported.disconnect(done.append)
            panel.exportFailed.disconnect(done.append)
            assert Path(done[0]).name == f"panel{i}.usdc", done
            t0 = time.perf_counter()
            assert cli_main(["-q", "extract", str(tmp / "room.json"), "-o",
                             str(tmp / f"cli{i}.usdc")]) == 0
            cli.append(time.perf_counter() - t0)
    return gui, cli


if __name__ == "__main__":
    sys.exit(main())
