"""Clocks for the scan executor: real time on an integer-nanosecond grid, and simulated time.

Both clocks speak *task time*: integer nanoseconds since the run started (``start()``
returns 0 and sets the origin).  The executor keeps the grid ``t_k = k*T`` in integers
and asks the clock to ``wait_until(t_k)``; the clock returns the actual time.  Integer
deadlines derived from the origin (never ``previous + T`` of measured times) are what
makes the schedule drift-free.

``RealTimeClock`` sleeps with ``time.sleep`` until ``spin_ns`` before the deadline and
busy-waits the rest on ``time.monotonic_ns``.  It lowers the kernel timer slack to 1 ns
with ``prctl(PR_SET_TIMERSLACK)`` (Linux) and reports in ``timer_slack_ns`` /
``timer_slack_lowered`` whether that worked; elsewhere it degrades to sleep+spin.  A
``speedup`` > 1 runs task time faster than wall time (demos): task ns = wall ns * speedup.
Optionally (``rt_priority=N``, off by default) the scan thread is put in ``SCHED_FIFO``
at priority N for the run (with ``SCHED_RESET_ON_FORK``, so no child inherits it) and put
back at ``stop()``; without the privilege it logs and carries on (``rt_priority_set``).

``SimClock`` is virtual: ``wait_until`` jumps to the deadline without sleeping, so a run
is as fast as the CPU and bit-for-bit reproducible.  ``advance(ns)`` lets a test or a
simulated load make a scan "take" virtual time (to exercise overruns and the watchdog).

``Clock`` is the protocol both satisfy (and what the executor needs of a clock).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

log = logging.getLogger(__name__)

__all__ = ["Clock", "RealTimeClock", "SimClock", "lower_timer_slack"]


@runtime_checkable
class Clock(Protocol):
    """What the executor needs of a clock: task time in integer nanoseconds.

    ``realtime``: True when task time follows the wall clock (a hand-off then measures
    real latency); ``speedup``: task ns per wall ns (1.0 for real time, also for the
    simulated clock, whose execution times are wall times).
    """

    realtime: bool
    speedup: float

    def start(self) -> int:
        """Set the origin; return task time 0."""
        ...

    def now_ns(self) -> int:
        """Task time now."""
        ...

    def wait_until(self, deadline_ns: int) -> int:
        """Wait (or jump) until ``deadline_ns``; return the task time reached."""
        ...

    def stop(self) -> None:
        """End of the run."""
        ...

    def info(self) -> dict[str, object]:
        """What the run report says about the clock."""
        ...

PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30


def lower_timer_slack(slack_ns: int = 1) -> tuple[bool, int | None]:
    """Try to set this thread's timer slack to ``slack_ns``; return (ok, slack now).

    Linux only (prctl through ctypes); anywhere else, or if the call fails, returns
    (False, None) and the caller carries on with the default slack.
    """
    if not sys.platform.startswith("linux"):
        return False, None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        prctl = libc.prctl
        prctl.restype = ctypes.c_int
        prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                          ctypes.c_ulong]
        if prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) != 0:
            return False, None
        now = prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
        return now == slack_ns, (now if now >= 0 else None)
    except (OSError, AttributeError) as exc:  # no libc / no prctl
        log.info("timer slack not lowered: %s", exc)
        return False, None


class SimClock:
    """Virtual task time: no sleeping, deterministic."""

    realtime = False
    speedup = 1.0  # the watchdog's execution limit reads wall time as task time

    def __init__(self) -> None:
        self._now = 0

    def start(self) -> int:
        """Set the origin; task time starts at 0."""
        self._now = 0
        return 0

    def now_ns(self) -> int:
        return self._now

    def wait_until(self, deadline_ns: int) -> int:
        """Jump to the deadline (or stay, if already past it); return the time."""
        if deadline_ns > self._now:
            self._now = deadline_ns
        return self._now

    def advance(self, ns: int) -> None:
        """Let virtual time pass inside a scan (a simulated execution cost)."""
        if ns < 0:
            raise ValueError("SimClock.advance: negative duration")
        self._now += int(ns)

    def stop(self) -> None:
        """End of the run (nothing to undo)."""

    def info(self) -> dict[str, object]:
        return {"clock": "sim"}


class RealTimeClock:
    """Monotonic task time with absolute-deadline sleep-then-spin waiting.

    ``source`` and ``sleep`` are injectable so the grid logic can be tested with a
    fake time source; by default ``time.monotonic_ns`` and ``time.sleep``.
    """

    realtime = True

    def __init__(self, speedup: float = 1.0, spin_ns: int = 200_000,
                 source: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep,
                 lower_slack: bool = True, rt_priority: int | None = None) -> None:
        if not speedup > 0:
            raise ValueError(f"RealTimeClock: speedup must be > 0, got {speedup}")
        self.speedup = float(speedup)
        self.spin_ns = int(spin_ns)
        self._source = source
        self._sleep = sleep
        self._origin = source()
        self._lower_slack = lower_slack
        self.timer_slack_lowered = False
        self.timer_slack_ns: int | None = None
        self.rt_priority = rt_priority
        self.rt_priority_set = False
        self._saved_sched: tuple[int, int] | None = None

    def start(self) -> int:
        """Lower the timer slack (once, best effort) and set the origin to now."""
        if self._lower_slack and not self.timer_slack_lowered:
            self.timer_slack_lowered, self.timer_slack_ns = lower_timer_slack(1)
        if self.rt_priority is not None and self._saved_sched is None:
            self._set_fifo(self.rt_priority)
        self._origin = self._source()
        return 0

    def _set_fifo(self, priority: int) -> None:
        try:
            saved = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except (AttributeError, OSError) as exc:
            log.warning("real-time priority %s not set (%s): running at normal priority",
                        priority, exc)
            return
        self._saved_sched = saved
        self.rt_priority_set = True

    def stop(self) -> None:
        """End of the run: give back a real-time priority taken at ``start``."""
        if self._saved_sched is not None:
            policy, prio = self._saved_sched
            try:
                os.sched_setscheduler(0, policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0),
                                      os.sched_param(prio))
            except OSError as exc:  # pragma: no cover - lowering is always allowed
                log.warning("could not restore the scheduling policy: %s", exc)
            self._saved_sched = None  # rt_priority_set stays: it was set for the run

    def now_ns(self) -> int:
        elapsed = self._source() - self._origin
        if self.speedup == 1.0:
            return elapsed
        return int(elapsed * self.speedup)

    def _wall_deadline(self, deadline_ns: int) -> int:
        if self.speedup == 1.0:
            return self._origin + deadline_ns
        return self._origin + int(deadline_ns / self.speedup)

    def wait_until(self, deadline_ns: int) -> int:
        """Sleep until ``spin_ns`` before the deadline, then spin to it; return task time."""
        wall = self._wall_deadline(deadline_ns)
        source = self._source
        remaining = wall - source()
        if remaining > self.spin_ns:
            self._sleep((remaining - self.spin_ns) * 1e-9)
        while source() < wall:
            pass
        return self.now_ns()

    def info(self) -> dict[str, object]:
        return {"clock": "realtime", "speedup": self.speedup, "spin_ns": self.spin_ns,
                "timer_slack_lowered": self.timer_slack_lowered,
                "timer_slack_ns": self.timer_slack_ns, "rt_priority": self.rt_priority,
                "rt_priority_set": self.rt_priority_set}
