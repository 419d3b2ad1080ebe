"""Progress bars with rate and ETA (``tqdm.auto``: a text bar in a terminal, a widget in notebooks)."""

from __future__ import annotations

import sys


class Progress:
    """``with Progress(total, "label") as p: p.update(n)`` or ``p.set(done_so_far)``."""

    def __init__(self, total: int, label: str = "", stream=None, unit: str = "ep"):
        self.total = max(int(total), 1)
        self.unit = unit
        self.label = label
        self.stream = stream or sys.stderr
        self.done = 0
        self._bar = None

    def __enter__(self):
        from tqdm.auto import tqdm

        from experiments.hosts import is_main

        if not is_main():  # in a run of several processes, process 0 shows the (global) progress
            return self

        self._bar = tqdm(total=self.total, desc=self.label, file=self.stream, unit=self.unit, unit_scale=self.unit not in ("ep", "point"), dynamic_ncols=True,
                         mininterval=0.2)
        return self

    def set(self, done: int):
        """Set the count of finished items (for callers that know the total done so far)."""
        self.update(min(self.total, int(done)) - self.done)

    def update(self, n: int = 1):
        n = max(0, min(int(n), self.total - self.done))
        self.done += n
        if self._bar is not None and n:
            self._bar.update(n)

    def note(self, text: str):
        """Show ``text`` after the bar (e.g. the latest evaluation's numbers)."""
        if self._bar is not None:
            self._bar.set_postfix_str(text)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()
        return False
