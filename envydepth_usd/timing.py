"""Where a run's time goes: named steps, timed only when someone asks.

``envydepth extract --profile`` (and ``demo --profile``) collects a
:class:`Profile` around the whole command; the code on the way marks its
steps with :func:`step` (the light-budget reduction, the stage's authoring,
the residual and layer writes, ...). Without a collector a step costs one
context-variable look-up. Each step's seconds exclude the steps nested in it,
so the steps add up to the run. A context variable, not a global: the
panel's export thread and a CLI run in the same process do not mix.

Work handed to a second thread (the stage write's textures, beside the
lights' authoring) runs in a copy of the collector's context; its steps are
kept apart, in :attr:`Profile.beside`, because they overlap the main
thread's: the main thread's steps (with the time it waited for the second
thread as a step of its own) still add up to the run.
"""

from __future__ import annotations

import contextlib
import contextvars
import threading
import time

__all__ = ["Profile", "collect", "step"]

_current: contextvars.ContextVar = contextvars.ContextVar("envydepth_profile", default=None)


class Profile:
    """Seconds per step name (exclusive of nested steps), in first-seen order.

    Attributes
    ----------
    seconds : dict of str to float
        The steps of the thread that made the collector.
    beside : dict of str to float
        The steps other threads ran in its context, overlapping those.
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.beside: dict[str, float] = {}
        self._thread = threading.get_ident()
        self._nested: dict[int, list[float]] = {}
        self._lock = threading.Lock()

    def add(self, name: str, seconds: float, beside: bool = False) -> None:
        with self._lock:
            into = self.beside if beside else self.seconds
            into[name] = into.get(name, 0.0) + float(seconds)


@contextlib.contextmanager
def collect():
    """Collect the steps run inside the ``with`` block (in this context) into
    the :class:`Profile` it yields."""
    prof = Profile()
    token = _current.set(prof)
    try:
        yield prof
    finally:
        _current.reset(token)


@contextlib.contextmanager
def step(name: str):
    """Time the ``with`` block as step ``name`` if a :func:`collect` is active."""
    prof = _current.get()
    if prof is None:
        yield
        return
    thread = threading.get_ident()
    stack = prof._nested.setdefault(thread, [])     # one thread's nesting each
    t0 = time.perf_counter()
    stack.append(0.0)
    try:
        yield
    finally:
        nested = stack.pop()
        total = time.perf_counter() - t0
        prof.add(name, total - nested, beside=thread != prof._thread)
        if stack:
            stack[-1] += total


#: The extraction's own timings (``Reconstruction.timings``) and their labels.
EXTRACT_STEPS = {"probe": "probe read", "sun": "distant sources", "selection": "selection",
                 "primitives": "primitives + VPLs", "residual": "residual (copy)"}


def profile_table(prof: Profile, extract_timings: dict, total: float) -> str:
    """The lines ``--profile`` prints: each step's seconds and share, what
    no step claims (``other``), the total and the ratio whole / selection.

    Parameters
    ----------
    prof : Profile
        The steps collected around the command (imports, reduction,
        authoring, writes, ...).
    extract_timings : dict
        ``Reconstruction.timings`` of the run (:data:`EXTRACT_STEPS`).
    total : float
        The command's seconds.
    """
    rows = []
    if "imports" in prof.seconds:
        rows.append(("imports", prof.seconds["imports"]))
    rows += [(label, float(extract_timings[k])) for k, label in EXTRACT_STEPS.items()
             if k in extract_timings]
    rows += [(k, v) for k, v in prof.seconds.items() if k != "imports"]
    rows.append(("other", max(0.0, total - sum(v for _, v in rows))))
    width = max(len(k) for k, _ in rows)
    lines = ["profile:"]
    for k, v in rows:
        lines.append(f"  {k:<{width}}  {v:7.3f} s  {100 * v / max(total, 1e-9):5.1f} %")
    sel = float(extract_timings.get("selection", 0.0))
    ratio = f" ({total / sel:.1f}x the selection)" if sel > 0 else ""
    lines.append(f"  {'total':<{width}}  {total:7.3f} s{ratio}")
    if prof.beside:
        lines.append("  on a second thread, overlapping the steps above:")
        for k, v in prof.beside.items():
            lines.append(f"    {k:<{width - 2}}  {v:7.3f} s")
    return "\n".join(lines) + "\n"
