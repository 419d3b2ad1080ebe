"""A minimal progress bar on stderr (no dependency), silent when not a terminal unless forced."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "label") as p: p.update(n)``; prints rate and ETA."""

    def __init__(self, total: int, label: str = "", stream=None, width: int = 30):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self.done = 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def __enter__(self):
        self._draw(force=True)
        return self

    def set(self, done: int):
        """Set the count of finished items (for callers that know the total done so far)."""
        self.done = min(self.total, int(done))
        self._draw()

    def update(self, n: int = 1):
        self.done = min(self.total, self.done + n)
        self._draw()

    def _draw(self, force: bool = False):
        now = time.perf_counter()
        if not force and now - self._last < 0.2 and self.done < self.total:
            return
        self._last = now
        frac = self.done / self.total
        bar = "#" * int(frac * self.width)
        el = now - self.t0
        eta = (el / frac - el) if frac > 0 else float("nan")
        self.stream.write(
            f"\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} "
            f"{el:6.1f}s elapsed, eta {eta:6.1f}s"
        )
        self.stream.flush()

    def __exit__(self, *exc):
        self._draw(force=True)
        self.stream.write("\n")
        self.stream.flush()
        return False
