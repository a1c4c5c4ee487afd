"""A minimal progress bar on standard error (silent when disabled or not a terminal)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Count work done and redraw one status line at most ten times a second.

    Parameters
    ----------
    total : int
    label : str
    enabled : bool
        False silences it (``--quiet``, ``--json``); it is also silent when stderr is not a TTY
        unless ``force`` is set.
    """

    def __init__(self, total: int, label: str = "", enabled: bool = True, force: bool = False, stream=None):
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled and (force or getattr(self.stream, "isatty", lambda: False)())
        self.done = 0
        self._last = 0.0
        self._start = time.perf_counter()

    def update(self, n: int = 1) -> None:
        """Record ``n`` more units of work."""
        self.done += n
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.1 or self.done >= self.total):
            self._last = now
            frac = self.done / self.total
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r{self.label} [{bar:<30s}] {self.done}/{self.total} {now - self._start:.1f}s")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()

    def close(self) -> None:
        """Finish the line if anything was drawn."""
        if self.enabled and self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()
