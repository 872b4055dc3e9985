"""A progress line on stderr: trials done, rate and time left.

On a terminal the line is redrawn in place at most every ``min_interval`` seconds; elsewhere
(a log file, CI) a full line is printed every ``log_interval`` seconds and at the end, so logs
stay short.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR = 24


class Progress:
    """``update(n)`` after each finished task; ``close()`` prints the last line."""

    def __init__(self, total: int, *, skipped: int = 0, stream: TextIO | None = None, label: str = "trials",
                 min_interval: float = 0.1, log_interval: float = 10.0) -> None:
        self.total = total
        self.skipped = skipped
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = min_interval if self.tty else log_interval
        self.done = 0
        self.t0 = time.perf_counter()
        self.last = float("-inf")
        self.drawn = -1
        self.closed = False

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if now - self.last >= self.interval or self.done >= self.total:
            self.last = now
            self._draw(now, final=False)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.drawn != self.done:
            self._draw(time.perf_counter(), final=True)
        elif self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def line(self, now: float | None = None) -> str:
        elapsed = (now if now is not None else time.perf_counter()) - self.t0
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * BAR))
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = _clock(left / rate) if rate > 0 else "--:--"
        extra = f" (+{self.skipped} done before)" if self.skipped else ""
        return (f"[{'#' * filled}{'.' * (BAR - filled)}] {self.done}/{self.total} {self.label}{extra}  "
                f"{rate:.2f}/s  elapsed {_clock(elapsed)}  ETA {eta if left else '0:00'}")

    def _draw(self, now: float, final: bool) -> None:
        self.drawn = self.done
        text = self.line(now)
        if self.tty:
            self.stream.write("\r" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
