"""A progress bar on stderr that appears only once work has taken longer than a second."""
from __future__ import annotations

import sys
import time


class Progress:
    """Call it with (done, total); it draws after `delay` seconds and only on a terminal."""

    def __init__(self, label: str, delay: float = 1.0, stream=None, force: bool = False):
        self.label = label
        self.delay = delay
        self.stream = stream or sys.stderr
        self.enabled = force or self.stream.isatty()
        self.start = time.monotonic()
        self.shown = False
        self._last = 0.0

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.start < self.delay or (now - self._last < 0.1 and done < total):
            return
        self._last = now
        frac = done / total if total else 1.0
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        eta = (now - self.start) * (1 - frac) / frac if frac > 0 else 0.0
        self.stream.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}% {done}/{total} eta {eta:4.1f}s")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
