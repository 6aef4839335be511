"""Per-task scan statistics with a tiny per-scan cost.

Each scan stores four integers (nanoseconds) into preallocated ``array('q')`` rings:
start latency (actual start − the grid slot the scan was released for; after a lost slot
it can exceed the interval), execution time (task clock, from the start through latching
and the programs to the watchdog check: what the watchdog judges), period (time since the
previous start) and CPU time of the whole scan including publish and housekeeping
(``perf_counter_ns``, also meaningful in simulated time where the clock stands still
during a scan).  When a ring
wraps, its block is folded into exact running min/max/sum with numpy, so min/mean/max
cover the whole run; percentiles (p50, p99) are computed at the end over the last
``capacity`` scans (the whole run when it is shorter).

Skipped slots are counted per window of :data:`OVERLOAD_WINDOW_S` (at least 10 slots) of
the task's slot grid: the report lists the episodes (consecutive windows with skipped
slots) with their times and counts, those that began within the first
:data:`STARTUP_SLOTS` slots marked as the start-up, so that a start-up burst is told apart
from a task that runs below its rate (the executor judges that on the slots after the
start-up).  The per-scan cost is one addition and one comparison.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

SERIES = ("latency", "exec", "period", "cpu")
OVERLOAD_WINDOW_S = 1.0
"""The skipped slots are counted per window of this length (at least 10 slots)."""
STARTUP_SLOTS = 50
"""The first slots of a run are its start-up (imports, first allocations, a cold cache):
skipped ones there are reported as such, not judged as an overload."""
MAX_EPISODES = 20
"""The report lists at most this many overload episodes (the rest summed up)."""


class _Series:
    __slots__ = ("buf", "count", "min", "max", "sum")

    def __init__(self, capacity: int) -> None:
        self.buf = array("q", bytes(8 * capacity))
        self.count = 0
        self.min: int | None = None
        self.max: int | None = None
        self.sum = 0

    def fold(self, n: int) -> None:
        block = np.frombuffer(self.buf, dtype=np.int64)[:n]
        if n == 0:
            return
        lo, hi = int(block.min()), int(block.max())
        self.min = lo if self.min is None else min(self.min, lo)
        self.max = hi if self.max is None else max(self.max, hi)
        self.sum += int(block.sum(dtype=np.int64))
        self.count += n

    def stats(self, filled: int, wrapped: bool) -> dict[str, float | None]:
        """min/mean/max/p50/p99 in seconds, including the unfolded part of the ring."""
        cap = len(self.buf)
        data = np.frombuffer(self.buf, dtype=np.int64)
        pending = data[:filled]
        count, lo, hi, total = self.count, self.min, self.max, self.sum
        if filled:
            plo, phi = int(pending.min()), int(pending.max())
            lo = plo if lo is None else min(lo, plo)
            hi = phi if hi is None else max(hi, phi)
            total += int(pending.sum(dtype=np.int64))
            count += filled
        if count == 0:
            return {"min": None, "mean": None, "max": None, "p50": None, "p99": None}
        recent = data if wrapped else pending
        if len(recent) == 0:
            recent = data[:cap]
        p50, p99 = np.percentile(recent, [50, 99])
        assert lo is not None and hi is not None  # count > 0: some chunk set them
        return {"min": lo * 1e-9, "mean": total / count * 1e-9, "max": hi * 1e-9,
                "p50": float(p50) * 1e-9, "p99": float(p99) * 1e-9}


class TaskDiagnostics:
    """Statistics of one task; ``record`` is called once per scan."""

    def __init__(self, name: str, interval: float, capacity: int = 1 << 16) -> None:
        self.name = name
        self.interval = interval
        self.capacity = capacity
        self.cycles = 0
        self.overruns = 0
        self.skipped_slots = 0
        self.watchdog_trips = 0
        self.exceptions = 0
        self.overloaded = False  # set by the executor: too many slots skipped
        self.state = "RUN"
        self.fault_reason: str | None = None
        self._lat = _Series(capacity)
        self._exe = _Series(capacity)
        self._per = _Series(capacity)
        self._cpu = _Series(capacity)
        self._lat_buf = self._lat.buf
        self._exe_buf = self._exe.buf
        self._per_buf = self._per.buf
        self._cpu_buf = self._cpu.buf
        self._i = 0
        self._wrapped = False
        self._win = max(10, round(OVERLOAD_WINDOW_S / interval)) if interval > 0 else 10
        self._win_end = self._win
        self._mark = min(self._win, STARTUP_SLOTS)  # the next slot at which to look
        self._win_skip0 = 0
        self._startup_skipped: int | None = None
        self.episodes: list[list[int]] = []  # [first slot, end slot, skipped slots]

    def record(self, latency_ns: int, exec_ns: int, period_ns: int, cpu_ns: int) -> None:
        i = self._i
        self._lat_buf[i] = latency_ns
        self._exe_buf[i] = exec_ns
        self._per_buf[i] = period_ns
        self._cpu_buf[i] = cpu_ns
        i += 1
        self.cycles += 1
        if self.cycles + self.skipped_slots >= self._mark:
            self._close_window()
        if i == self.capacity:
            self._lat.fold(i)
            self._exe.fold(i)
            self._per.fold(i)
            self._cpu.fold(i)
            self._wrapped = True
            i = 0
        self._i = i

    def _close_window(self) -> None:
        """The slot grid passed the end of the start-up or a window boundary: note the
        skipped slots of the start-up, of the window."""
        slot = self.cycles + self.skipped_slots
        if self._startup_skipped is None and slot >= STARTUP_SLOTS:
            self._startup_skipped = self.skipped_slots
        if slot < self._win_end:
            self._mark = self._win_end
            return
        skipped = self.skipped_slots - self._win_skip0
        end = -(-slot // self._win) * self._win
        if skipped:
            start = self._win_end - self._win
            last = self.episodes[-1] if self.episodes else None
            if last is not None and last[1] >= start:
                last[1], last[2] = end, last[2] + skipped
            else:
                self.episodes.append([start, end, skipped])
        self._win_skip0 = self.skipped_slots
        self._win_end = max(end, self._win_end + self._win)
        self._mark = (self._win_end if self._startup_skipped is not None
                      else min(self._win_end, STARTUP_SLOTS))

    def after_startup(self) -> tuple[int, int] | None:
        """(slots, skipped slots) since the start-up ended; None while it lasts."""
        if self._startup_skipped is None:
            return None
        return (self.cycles + self.skipped_slots - STARTUP_SLOTS,
                self.skipped_slots - self._startup_skipped)

    def overload_episodes(self) -> list[dict[str, Any]]:
        """The episodes with skipped slots: from/to (task time, s), how many slots, whether
        in the start-up; the last ones summed into one entry beyond MAX_EPISODES."""
        eps = [list(e) for e in self.episodes]
        pending = self.skipped_slots - self._win_skip0
        if pending:  # the window under way
            start = self._win_end - self._win
            end = self.cycles + self.skipped_slots
            if eps and eps[-1][1] >= start:
                eps[-1][1], eps[-1][2] = end, eps[-1][2] + pending
            else:
                eps.append([start, end, pending])
        out = [{"t_from": a * self.interval, "t_to": b * self.interval, "skipped": n,
                "start_up": a < STARTUP_SLOTS} for a, b, n in eps[:MAX_EPISODES]]
        if len(eps) > MAX_EPISODES:
            rest = eps[MAX_EPISODES:]
            out.append({"t_from": rest[0][0] * self.interval,
                        "t_to": rest[-1][1] * self.interval,
                        "skipped": sum(e[2] for e in rest), "start_up": False,
                        "episodes": len(rest)})
        return out

    def latencies_ns(self) -> np.ndarray:
        """The latencies still in the ring, oldest first (for benchmarks)."""
        data = np.frombuffer(self._lat_buf, dtype=np.int64)
        if not self._wrapped:
            return data[: self._i].copy()
        return np.concatenate([data[self._i:], data[: self._i]])

    def summary(self) -> dict[str, Any]:
        """All figures of this task; times in seconds."""
        # The first period is nominal (no previous start); it is included as recorded.
        return {
            "task": self.name,
            "interval_s": self.interval,
            "cycles": self.cycles,
            "overruns": self.overruns,
            "skipped_slots": self.skipped_slots,
            "slot_loss": (self.skipped_slots / (self.cycles + self.skipped_slots)
                          if self.cycles + self.skipped_slots else 0.0),
            "overload_episodes": self.overload_episodes(),
            "overloaded": self.overloaded,
            "watchdog_trips": self.watchdog_trips,
            "exceptions": self.exceptions,
            "state": self.state,
            "fault_reason": self.fault_reason,
            "latency_s": self._lat.stats(self._i, self._wrapped),
            "exec_s": self._exe.stats(self._i, self._wrapped),
            "period_s": self._per.stats(self._i, self._wrapped),
            "cpu_s": self._cpu.stats(self._i, self._wrapped),
        }


@dataclass
class RunReport:
    """Everything a run reports: tasks, drivers, clock, how it ended."""

    tasks: list[dict[str, Any]]
    drivers: dict[str, dict[str, Any]]
    clock: dict[str, Any]
    end_time_s: float
    stop_reason: str
    faulted: bool
    wall_time_s: float
    retain: dict[str, Any] | None = None   # the retain store's counters (runtime.retain)

    def to_dict(self) -> dict[str, Any]:
        out = {"tasks": self.tasks, "drivers": self.drivers, "clock": self.clock,
               "end_time_s": self.end_time_s, "stop_reason": self.stop_reason,
               "faulted": self.faulted, "wall_time_s": self.wall_time_s}
        if self.retain is not None:
            out["retain"] = self.retain
        return out

    def write_json(self, path: str) -> None:
        """Write the report as standard JSON, atomically (``identification.fileio``)."""
        from identification.fileio import write_json

        write_json(path, self.to_dict(), indent=2, default=str)

    def table(self) -> str:
        """A human-readable table (times in ms)."""

        def ms(v: float | None) -> str:
            return "-" if v is None else f"{v * 1e3:.3f}"

        lines = [f"run ended: {self.stop_reason} at t={self.end_time_s:.3f} s "
                 f"(wall {self.wall_time_s:.3f} s, clock {self.clock.get('clock')})"]
        head = (f"{'task':<12} {'cycles':>8} {'overr':>6} {'wdog':>5} {'state':<6} "
                f"{'what (ms)':<10} {'min':>9} {'mean':>9} {'p99':>9} {'max':>9}")
        lines.append(head)
        lines.append("-" * len(head))
        for t in self.tasks:
            first = True
            for key, label in (("latency_s", "latency"), ("exec_s", "exec"),
                               ("period_s", "period"), ("cpu_s", "cpu")):
                s = t[key]
                prefix = (f"{t['task']:<12} {t['cycles']:>8} {t['overruns']:>6} "
                          f"{t['watchdog_trips']:>5} {t['state']:<6} " if first
                          else " " * 42)
                lines.append(f"{prefix}{label:<10} {ms(s['min']):>9} {ms(s['mean']):>9} "
                             f"{ms(s['p99']):>9} {ms(s['max']):>9}")
                first = False
            if t["fault_reason"]:
                lines.append(f"{'':<12} fault: {t['fault_reason']}")
            line = overload_line(t)
            if line:
                lines.append(f"{'':<12} {line}")
        for name, d in self.drivers.items():
            if d:
                lines.append(f"driver {name}: " + ", ".join(f"{k}={v}" for k, v in d.items()))
        return "\n".join(lines)


def io_lost_reason(ctx: Any) -> str:
    """The first I/O loss the drivers of ``ctx``'s run reported ('' when none): what a
    program adds to the reason of a step it ends on a sensor fault.  Duck-typed: a driver
    says what it lost in its ``io_lost`` list (``plc_runtime.io.canopen``, ``.can``)."""
    executor = getattr(ctx, "executor", None)
    for task in getattr(executor, "tasks", None) or ():
        for driver in getattr(task, "drivers", None) or ():
            lost = getattr(driver, "io_lost", None)
            if isinstance(lost, list) and lost:
                return f"the I/O was lost: {getattr(driver, 'name', 'io')}: {lost[0]}"
    return ""


def overload_line(task: dict[str, Any]) -> str:
    """The end-of-run words on a task's skipped slots: how much of the run, and when
    ("overloaded 0.27 % of slots (12 of 4400), during start-up (t = 0-1 s: 12)"); empty
    when none was skipped."""
    skipped = int(task.get("skipped_slots") or 0)
    if not skipped:
        return ""
    total = skipped + int(task.get("cycles") or 0)
    episodes = task.get("overload_episodes") or []
    when = []
    for e in episodes:
        span = f"t = {e['t_from']:.4g}-{e['t_to']:.4g} s: {e['skipped']}"
        if e.get("episodes"):
            span += f" in {e['episodes']} more episodes"
        when.append(f"during start-up ({span})" if e.get("start_up") else span)
    head = ("OVERLOADED (runs below its rate after the start-up): " if task.get("overloaded")
            else "overloaded ")
    return (f"{head}{100 * skipped / total:.2g} % of slots ({skipped} of {total})"
            + (", " + ", ".join(when) if when else ""))


__all__ = ["SERIES", "OVERLOAD_WINDOW_S", "STARTUP_SLOTS", "MAX_EPISODES", "TaskDiagnostics",
           "RunReport", "overload_line", "io_lost_reason"]
