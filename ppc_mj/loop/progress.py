"""The progress line of a long run."""

from __future__ import annotations

import math
import sys
import time


class Progress:
    """A progress line on stderr at most every ``every`` seconds of wall time."""

    def __init__(self, duration: float, quiet: bool, every: float = 2.0) -> None:
        self.duration, self.quiet, self.every = duration, quiet, every
        self.start = self.last = time.perf_counter()

    def __call__(self, t: float, final: bool = False) -> None:
        now = time.perf_counter()
        if self.quiet or (not final and now - self.last < self.every):
            return
        self.last = now
        wall = now - self.start
        rtf = t / wall if wall > 0 else math.inf
        eta = max(self.duration - t, 0.0) / rtf if rtf > 0 else math.inf
        end = "\n" if final or not sys.stderr.isatty() else "\r"
        sys.stderr.write(f"  t = {t:8.2f} / {self.duration:g} s ({100 * t / self.duration:5.1f} %), "
                         f"{rtf:6.3f}x real time, ETA {eta:6.0f} s{end}")
        sys.stderr.flush()
