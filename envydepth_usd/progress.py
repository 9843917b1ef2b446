"""Progress on stderr for the CLI: one updating line on a terminal, a few
plain lines otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time

__all__ = ["StderrProgress"]


class StderrProgress:
    """Callable ``progress(stage, fraction, message="")``."""

    def __init__(self, stream=None, quiet: bool = False):
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = {}
        self._t0 = time.perf_counter()

    def __call__(self, stage: str, fraction: float, message: str = ""):
        if self.quiet:
            return
        pct = int(round(100 * min(max(fraction, 0.0), 1.0)))
        if self.tty:
            bar = "#" * (pct // 5) + "-" * (20 - pct // 5)
            self.stream.write(f"\r{stage:<11} [{bar}] {pct:3d}% {message[:40]:<40}")
            if pct >= 100:
                self.stream.write("\n")
            self.stream.flush()
            return
        # Plain streams: the start and end of each stage, and every 25%.
        step = pct // 25
        if self._last.get(stage) == step:
            return
        self._last[stage] = step
        el = time.perf_counter() - self._t0
        self.stream.write(f"[{el:6.1f}s] {stage}: {pct}% {message}".rstrip() + "\n")
        self.stream.flush()
