"""The sweep's one-line progress bar."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """A one-line progress bar on a text stream: episodes done / total, rate, ETA, failures.

    On a terminal the line is redrawn in place (at most every `interval` s); otherwise a full
    line is printed at most every `log_interval` s, and always at the end.
    """

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None, interval: float = 0.2,
                 log_interval: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.start_done, self.done, self.failed = total, done, done, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if self.tty else log_interval
        self.clock = clock
        self.t0 = clock()
        self.last = -math.inf

    def line(self) -> str:
        elapsed = self.clock() - self.t0
        ran = self.done - self.start_done
        rate = ran / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else (0.0 if self.done >= self.total else math.inf)
        frac = self.done / self.total if self.total else 1.0
        width = 24
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        failed = f", {self.failed} failed" if self.failed else ""
        return (f"sweep [{bar}] {self.done}/{self.total} episodes {100 * frac:5.1f}%  "
                f"{rate:.1f} ep/s  ETA {_hms(eta)}{failed}")

    def update(self, episodes: int, failed: int = 0, force: bool = False) -> None:
        self.done += episodes
        self.failed += failed
        now = self.clock()
        if force or now - self.last >= self.interval:
            self.last = now
            self.stream.write(("\r" + self.line() + "\x1b[K") if self.tty else self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        self.update(0, force=not self.tty)
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K\n")
            self.stream.flush()
