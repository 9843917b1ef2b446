"""Propagation off the UI thread: the latest edit wins.

:class:`PropagationWorker` is one ``QThread`` that owns a
:class:`~.engine.PropagationEngine`. The panel :meth:`~PropagationWorker.submit`\\ s
a request tagged with a generation number after every edit; the worker holds
at most one pending request (a newer one replaces it, so a burst of edits
costs one recomputation) and emits ``resultReady(generation, result)``. The
panel's :class:`LatestWins` drops any result older than the last request,
so a slow stale result can never overwrite a newer one.

Why a thread and not a process: the engine's heavy steps are numpy/scipy
calls that release the GIL (sparse products, JBU, ``np.where``); alone, the
worker keeps the GIL from the UI thread for at most about 17 ms at
1600x800. The stalls measured were the UI thread's own work (now moved off it or
cached) and its waits for the GIL: Python hands the GIL over every 5 ms by
default, so each short wait of a repaint could cost up to 5 ms. The
workers therefore lower the switch interval to :data:`SWITCH_INTERVAL`
while they compute (:data:`switch_interval`; the cost is a little more
switching overhead) and restore the value they found when the last of them
is done: the setting is process-wide, and inside usdview the process is
the host's.
Measured stalls are in ``benchmarks/README.md``; the partition overlay is
also drawn into a ``QImage`` in the worker, leaving the UI thread a blit.
"""

from __future__ import annotations

import sys
import threading
import traceback
from dataclasses import dataclass

from ..selection import DEFAULT_ENGINE
from .engine import WARNINGS_LOCK, PropagationEngine
from .probe_view import overlay_image
from .qt import QtCore, Signal

#: GIL switch interval while the panel runs (seconds; Python's default 0.005).
SWITCH_INTERVAL = 0.001

__all__ = ["SWITCH_INTERVAL", "SwitchInterval", "switch_interval", "PreviewRequest",
           "PropagationWorker", "LatestWins", "ExportWorker", "LatestJobThread", "WARNINGS_LOCK"]


class SwitchInterval:
    """``with`` block: :data:`SWITCH_INTERVAL` as ``sys``'s switch interval
    while at least one block (in any thread) runs; the value found before
    the first is restored when the last ends, unless someone else changed
    it meanwhile. An interval already shorter is left alone."""

    def __init__(self):
        self._lock = threading.Lock()
        self._depth = 0
        self._saved: float | None = None
        self._set: float | None = None

    def __enter__(self):
        with self._lock:
            if self._depth == 0:
                self._saved, self._set = sys.getswitchinterval(), None
                if self._saved > SWITCH_INTERVAL:
                    sys.setswitchinterval(SWITCH_INTERVAL)
                    self._set = sys.getswitchinterval()
            self._depth += 1
        return self

    def __exit__(self, *exc):
        with self._lock:
            self._depth -= 1
            if self._depth == 0 and self._set is not None \
                    and sys.getswitchinterval() == self._set:
                sys.setswitchinterval(self._saved)
        return False


#: The one :class:`SwitchInterval` the panel's workers share.
switch_interval = SwitchInterval()


@dataclass(frozen=True)
class PreviewRequest:
    """What to recompute: immutable snapshots only (safe across threads)."""

    radiance: object                 # (H, W, 3) read-only ndarray; identity keys the engine
    params: tuple                    # resolved selection parameters, sorted items
    strokes: tuple                   # per layer, a tuple of Stroke
    annotations: object = None       # Annotations for the 3D preview, or None
    colours: tuple = ()              # layer colours: the overlay is drawn here, not on the UI thread
    names: tuple = ()                # layer names, for the ownership warnings


class LatestWins:
    """Generation bookkeeping: :meth:`next` for each request, :meth:`accept`
    for each result (False for a stale one, which is counted)."""

    def __init__(self):
        self.latest = 0
        self.discarded = 0
        self.applied = 0

    def next(self) -> int:
        self.latest += 1
        return self.latest

    def accept(self, generation: int) -> bool:
        if generation != self.latest:
            self.discarded += 1
            return False
        self.applied += 1
        return True


class _LatestPendingThread(QtCore.QThread):
    """A thread fed one job at a time: :meth:`_put` replaces any job still
    waiting (the latest wins) and starts the thread; :meth:`_take`, in the
    thread, waits for the next job and returns None once :meth:`stop` was
    called."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self._cond = threading.Condition()
        self._pending = None
        self._stop = False

    def _put(self, job) -> None:
        with self._cond:
            self._pending = job
            self._cond.notify()
        if not self.isRunning():
            self._before_start()
            self.start()

    def _before_start(self) -> None:
        pass

    def _take(self):
        with self._cond:
            while self._pending is None and not self._stop:
                self._cond.wait()
            if self._stop:
                return None
            job, self._pending = self._pending, None
            return job

    def stop(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        self.wait()


class PropagationWorker(_LatestPendingThread):
    """The propagation thread (see the module docstring).

    Signals
    -------
    resultReady(int, object)
        Generation and :class:`~.engine.PreviewResult` with the partition.
    preview3dReady(int, object)
        The same result with the 3D preview added; skipped when a newer
        request is already waiting (the latest edit wins).
    failed(int, str)
        Generation and a message (an unexpected error; the thread goes on).
    progress(int, str, float)
        Generation, step name, fraction.
    """

    resultReady = Signal(int, object)
    preview3dReady = Signal(int, object)
    failed = Signal(int, str)
    progress = Signal(int, str, float)

    def __init__(self, parent=None, preview_width: int = 800):
        super().__init__(parent)
        self._engine = None
        self._engine_key = None
        self.preview_width = preview_width
        #: Called (in the worker thread) with the generation just before it
        #: is computed; tests use it to hold a request back.
        self.before_compute = None

    def submit(self, generation: int, request: PreviewRequest) -> None:
        self._put((generation, request))

    def run(self) -> None:          # noqa: D401 - QThread entry point
        while True:
            job = self._take()
            if job is None:
                return
            gen, req = job
            with switch_interval:
                self._compute(gen, req)

    def _compute(self, gen: int, req: PreviewRequest) -> None:
        try:
            if self.before_compute is not None:
                self.before_compute(gen)
            key = (id(req.radiance), req.params)
            if self._engine is None or self._engine_key != key:
                self._engine = PropagationEngine(req.radiance, dict(req.params),
                                                 self.preview_width)
                self._engine_key = key
            self.progress.emit(gen, "selection", 0.1)
            result = self._engine.preview(req.strokes)
            self._engine.describe(result, req.names)
            if req.colours and len(req.colours) >= int(result.owner.max()) + 1:
                # QImage (unlike QPixmap) may be made off the GUI thread
                result.overlay = overlay_image(result.owner, req.colours)
            self.resultReady.emit(gen, result)
            with self._cond:
                superseded = self._pending is not None
            if req.annotations is None or superseded:
                return
            self.progress.emit(gen, "3D preview", 0.6)
            result = self._engine.preview3d(req.annotations, result)
            self.preview3dReady.emit(gen, result)
        except Exception as e:  # a bug must not kill the thread or the panel
            traceback.print_exc()
            self.failed.emit(gen, f"{type(e).__name__}: {e}")


class ExportWorker(QtCore.QThread):
    """Extraction and stage writing for *Export stage*, off the UI thread.

    Runs :func:`envydepth_usd.export.export_stage`, the same call as
    ``envydepth extract`` (``engine`` as its ``--selection``). Emits
    ``progress(str, float)``, then ``done(str, str)`` (the stage path and a
    summary) or ``failed(str)`` (the message of an
    :class:`~envydepth_usd.errors.InputError`, or of a bug).
    """

    progress = Signal(str, float)
    done = Signal(str, str)
    failed = Signal(str)

    def __init__(self, annotations, probe, path, parent=None, engine=None):
        super().__init__(parent)
        self.annotations, self.probe, self.path = annotations, probe, path
        self.engine = DEFAULT_ENGINE if engine is None else engine
        self.warnings: list[str] = []

    def run(self) -> None:
        import warnings

        from ..errors import EnvyDepthWarning, InputError
        from ..export import export_stage, summary_line
        try:
            with switch_interval, WARNINGS_LOCK, warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", EnvyDepthWarning)
                result = export_stage(self.annotations, self.path, probe=self.probe,
                                      engine=self.engine,
                                      progress=lambda s, f, m="": self.progress.emit(s, f))
            self.warnings = [str(w.message) for w in caught
                             if issubclass(w.category, EnvyDepthWarning)]
            self.done.emit(str(self.path), summary_line(result.recon, result.seconds))
        except InputError as e:
            self.failed.emit(str(e))
        except Exception as e:
            traceback.print_exc()
            self.failed.emit(f"internal error: {type(e).__name__}: {e} (please report it)")


class LatestJobThread(_LatestPendingThread):
    """A thread that runs the latest submitted callable (older pending ones
    are dropped) and emits ``done(generation, result)`` or
    ``failed(generation, message)``. The panel tone maps the probe for the
    screen here (about 0.1-0.3 s at 1600x800), so an exposure change never
    blocks the UI."""

    done = Signal(int, object)
    failed = Signal(int, str)

    def submit(self, generation: int, fn) -> None:
        self._put((generation, fn))

    def run(self) -> None:
        while True:
            job = self._take()
            if job is None:
                return
            gen, fn = job
            try:
                with switch_interval:
                    result = fn()
            except Exception as e:      # reported by the panel; the thread goes on
                self.failed.emit(gen, f"{type(e).__name__}: {e}")
                continue
            self.done.emit(gen, result)
