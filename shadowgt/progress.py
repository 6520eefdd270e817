"""A one-line progress bar for long renders (the CLI and ``shadowgt.render(progress=True)``)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, total: int, stream=None, width: int = 30):
        # sys.stderr as it is now, not as it was at import (a test's captured stream, closed since).
        self.total, self.stream, self.width = total, stream if stream is not None else sys.stderr, width
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if now - self._last > 0.2 or self.done == self.total:
            self._last = now
            self.draw()

    def draw(self) -> None:
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(frac * self.width)
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else 0.0
        fail = f", {self.failed} failed" if self.failed else ""
        self.stream.write(
            f"\r[{bar:<{self.width}}] {self.done}/{self.total} frames{fail}  {rate:5.1f} frames/s  {left:5.0f} s left "
        )
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()
