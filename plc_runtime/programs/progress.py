"""The session's progress line and its real-time keep-up watch.

:class:`Progress` shows, about once a second of wall time, the step the session is in,
the elapsed and the predicted remaining time, and the current PV/CV with units. On a
terminal it is one status line rewritten in place (``\\r``); otherwise (a log file, a
pipe, CI) a plain line at most every :data:`PLAIN_EVERY_S` seconds of wall time, so logs
stay short. The line is written in the scan but costs one clock read per scan and a write
per second at most; it is a status display, not a log: the session's console lines go
through ``logging`` (:data:`CONSOLE`) and clear it first.

:class:`KeepUp` counts the task slots a real-time run skipped (the scan's ``dt`` longer
than the nominal interval) and warns once when the run cannot keep up, saying which
speed-up this machine sustained; the count goes to the session's notes.
"""

from __future__ import annotations

import logging
import sys
import time
from typing import TextIO

from plc_runtime.core.console import CONSOLE, is_console  # re-exported for the programs

PLAIN_EVERY_S = 30.0
"""Wall seconds between plain progress lines when the output is not a terminal."""
TTY_EVERY_S = 1.0
"""Wall seconds between updates of the terminal's status line."""


def _fmt_s(s: float) -> str:
    s = max(0.0, s)
    if s < 100:
        return f"{s:.0f} s"
    m, sec = divmod(int(s), 60)
    return f"{m} min {sec:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


class Progress:
    """The status line: step, elapsed/remaining (task and wall time), PV and CV."""

    def __init__(self, stream: TextIO | None = None, units: dict[str, str] | None = None,
                 clock=time.monotonic) -> None:
        self.stream = stream or sys.stdout
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.units = units or {}
        self.clock = clock
        self.wall0: float | None = None
        self.task0 = 0.0
        self.last = -1e9
        self.width = 0

    def _u(self, key: str) -> str:
        u = self.units.get(key, "1")
        return "" if u in ("", "1") else f" {u}"

    def update(self, now: float, step: str, remaining_task_s: float | None, pv: float,
               cv: float) -> str | None:
        """Show the line if it is time to; returns the text shown (None: nothing)."""
        wall = self.clock()
        if self.wall0 is None:
            self.wall0, self.task0 = wall, now
        every = TTY_EVERY_S if self.tty else PLAIN_EVERY_S
        if wall - self.last < every:
            return None
        self.last = wall
        elapsed = wall - self.wall0
        rate = (now - self.task0) / elapsed if elapsed > 0.5 else None  # task s per wall s
        rem = "?"
        if remaining_task_s is not None:
            rem = f"≥ {_fmt_s(remaining_task_s)} task time"
            if rate:
                rem += f" (~{_fmt_s(remaining_task_s / rate)} wall)"
        text = (f"[{step}] t = {now:.1f} s, elapsed {_fmt_s(elapsed)}, remaining {rem}, "
                f"PV = {pv:.4g}{self._u('y')}, CV = {cv:.4g}{self._u('u')}")
        if self.tty:
            pad = max(0, self.width - len(text))
            self.stream.write("\r" + text + " " * pad)
            self.width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        return text

    def clear(self) -> None:
        """End the terminal's status line before a normal line is printed."""
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
            self.width = 0


class KeepUp:
    """Skipped task slots of a real-time run (see module doc)."""

    WARN_FRACTION = 0.01
    """Warn once more than this fraction of the slots (and at least 5) were skipped."""

    def __init__(self, interval: float | None, speedup: float = 1.0) -> None:
        self.interval = interval
        self.speedup = speedup
        self.slots = 0
        self.skipped = 0
        self.warned = False

    def scan(self, dt: float) -> str | None:
        """Count one scan of ``dt`` task seconds; the warning text the first time."""
        if not self.interval or dt <= 0:
            return None
        n = max(1, round(dt / self.interval))
        self.slots += n
        self.skipped += n - 1
        if (not self.warned and self.skipped >= 5
                and self.skipped > self.WARN_FRACTION * self.slots):
            self.warned = True
            return self.message()
        return None

    @property
    def sustained_speedup(self) -> float:
        return self.speedup * (self.slots - self.skipped) / self.slots if self.slots else 0.0

    def message(self) -> str:
        return (f"real time cannot keep up: {self.skipped} of {self.slots} task slots skipped "
                f"({100 * self.skipped / self.slots:.1f} %); this machine sustained about "
                f"×{self.sustained_speedup:.3g} of the ×{self.speedup:g} asked: use a lower "
                "--speedup (the experiment misses samples)")


class SessionConsole:
    """What a session shows while it runs: console lines through ``log`` (marked
    :data:`CONSOLE`; the status line cleared first), the status line, and in real time
    the keep-up warning (``interval``: the task's period; None: no keep-up watch)."""

    def __init__(self, log: logging.Logger, units: dict[str, str],
                 interval: float | None = None, speedup: float = 1.0,
                 realtime: bool = False) -> None:
        self.log = log
        self.progress = Progress(units=units)
        self.keepup = KeepUp(interval, speedup) if realtime else None

    def say(self, line: str) -> None:
        self.progress.clear()
        self.log.info(line, extra=CONSOLE)

    def scan(self, now: float, dt: float, step: str, remaining_task_s: float | None,
             pv: float, cv: float) -> None:
        """Once per scan: the keep-up watch (real time), then the status line."""
        if self.keepup is not None:
            warning = self.keepup.scan(dt)
            if warning:
                self.progress.clear()
                self.log.warning("autotune session: %s", warning)
        self.progress.update(now, step, remaining_task_s, pv, cv)


__all__ = ["CONSOLE", "SessionConsole", "is_console", "PLAIN_EVERY_S", "TTY_EVERY_S", "Progress",
           "KeepUp"]
