"""The scan-cycle executor: runs tasks on a clock, one scan at a time.

Scheduling: one scheduler loop in one thread for all tasks, in both clocks.  The next
scan is always the task with the earliest grid release; at equal release times the
higher priority (smaller number) goes first, then the order of declaration.  In simulated
time that interleaving is exact and reproducible.  In real time the loop is a
non-preemptive fixed-priority scheduler, as in a cooperative PLC: a long scan of one task
delays the others (this shows as their start latency and, past a whole period, as
overruns).  One thread per task was rejected on purpose: with CPython's GIL another
runnable Python thread delays a waking scan by up to the switch interval (5 ms), which
would destroy the latency targets; one loop keeps them and keeps the order defined.
In real time the executor also runs ``gc.collect(); gc.freeze()`` before the first scan
(``freeze_gc``), so cyclic-GC passes during the run do not walk the startup objects.

One scan of a task (``t_k`` its grid slot, ``T`` its interval):

1. wait until ``t_k`` (real: sleep + spin; sim: jump); ``dt`` = real time since the
   previous start (the nominal ``T`` for the first scan);
2. latch inputs of the task's drivers → run its programs (skipped while FAULT; the safe
   outputs are re-applied instead) → watchdog check → publish outputs → housekeeping
   (driver housekeeping, program ``ctx.events`` logged);
3. record diagnostics; the next release follows the overrun policy (see ``task.py``).

Faults: an exception from a program or a driver, or a watchdog trip, faults only that
task: its outputs go to their safe values and are published in the same scan, the
traceback goes to the log, programs get ``on_fault``; other tasks go on.  The run report
says ``faulted`` when any fault happened (the CLI turns it into exit code 1).

Start: drivers ``open()``, then programs ``open()`` (in task and program order), then the
hand-off's worker (``warm_up``); if one fails, what was opened is closed again (the
hand-off shut down) and the exception propagates (nothing ran).

Stopping: ``duration`` (no scan is started at or after it), ``max_scans`` (total scans),
a program calling ``ctx.request_stop(reason)``, or KeyboardInterrupt.  Every stop is
clean: each task's outputs are driven safe and published, drivers and programs closed,
the hand-off shut down, and the report returned.
"""

from __future__ import annotations

import gc
import heapq
import logging
import time
from dataclasses import dataclass
from typing import Any

from plc_runtime.core.clock import RealTimeClock, SimClock
from plc_runtime.core.diagnostics import RunReport, TaskDiagnostics
from plc_runtime.core.image import ProcessImage
from plc_runtime.core.program import IODriver, ScanContext
from plc_runtime.core.task import CATCH_UP, FAULT, RUN, Task

log = logging.getLogger(__name__)


@dataclass
class RuntimeScanContext(ScanContext):
    """ScanContext plus the runtime services a program may use.

    ``request_stop(reason)`` ends the run after the current scan; ``executor`` gives
    access to the clock (e.g. ``SimClock.advance`` in tests) and to ``clear_fault``.
    """

    executor: Executor | None = None

    def request_stop(self, reason: str = "stop requested by a program") -> None:
        if self.executor is not None:
            self.executor.request_stop(f"{self.task}: {reason}")


class _TaskRun:
    """Mutable per-run bookkeeping of one task (kept off the Task for a clean restart)."""

    __slots__ = ("task", "diag", "ctx", "last_start", "consecutive", "index")

    def __init__(self, task: Task, index: int, ctx: RuntimeScanContext, capacity: int) -> None:
        self.task = task
        self.index = index
        self.ctx = ctx
        self.diag = TaskDiagnostics(task.name, task.interval, capacity)
        self.last_start: int | None = None
        self.consecutive = 0


class Executor:
    """Runs ``tasks`` over ``image`` on ``clock`` (SimClock or RealTimeClock)."""

    def __init__(self, image: ProcessImage, tasks: list[Task],
                 clock: SimClock | RealTimeClock | None = None, *, handoff: Any = None,
                 duration: float | None = None, max_scans: int | None = None,
                 diagnostics_capacity: int = 1 << 16, safe_on_stop: bool = True,
                 freeze_gc: bool = True) -> None:
        if not tasks:
            raise ValueError("Executor: at least one task is needed")
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"Executor: task names must be unique, got {names}")
        self.image = image
        self.tasks = list(tasks)
        self.clock = clock if clock is not None else SimClock()
        self.handoff = handoff
        self.duration = duration
        self.max_scans = max_scans
        self.safe_on_stop = safe_on_stop
        self.freeze_gc = freeze_gc
        self._capacity = diagnostics_capacity
        self._stop_reason: str | None = None
        self.faulted = False
        self._runs: list[_TaskRun] = []

    # --- control from programs / outside -------------------------------------------
    def request_stop(self, reason: str = "stop requested") -> None:
        """End the run after the current scan (first reason wins)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def task(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(f"no task {name!r} (tasks: {', '.join(t.name for t in self.tasks)})")

    def clear_fault(self, name: str) -> None:
        """Clear a task's FAULT state; its programs run again from the next scan."""
        task = self.task(name)
        task.clear_fault()
        for run in self._runs:
            if run.task is task:
                run.consecutive = 0
                run.diag.state = RUN
        log.warning("task %s: fault cleared", name)

    # --- the run ---------------------------------------------------------------------
    def _drivers(self) -> list[IODriver]:
        seen: list[IODriver] = []
        for t in self.tasks:
            for d in t.drivers:
                if all(d is not s for s in seen):
                    seen.append(d)
        return seen

    def run(self) -> RunReport:
        """Run until a stop condition; return the report. Never raises from a scan."""
        self._stop_reason = None
        self.faulted = False
        clock = self.clock
        self._runs = []
        for i, task in enumerate(self.tasks):
            task.clear_fault()
            ctx = RuntimeScanContext(image=self.image, dt=task.interval, now=0.0, cycle=0,
                                     task=task.name, handoff=self.handoff, executor=self)
            self._runs.append(_TaskRun(task, i, ctx, self._capacity))
        opened: list[IODriver] = []
        started: list[Any] = []
        try:
            for d in self._drivers():
                d.open()
                opened.append(d)
            for t in self.tasks:  # programs start their resources after the drivers opened
                for p in t.programs:
                    opener = getattr(p, "open", None)
                    if opener is not None:
                        opener()
                    started.append(p)
            if self.handoff is not None and hasattr(self.handoff, "bind_clock"):
                self.handoff.bind_clock(clock)
            if self.handoff is not None and hasattr(self.handoff, "warm_up") and any(
                    getattr(p, "uses_handoff", False) for t in self.tasks for p in t.programs):
                self.handoff.warm_up()  # start the worker before the first scan, not in it
        except Exception:
            for p in started:
                _guard(p.close, f"program {getattr(p, 'name', p)}: close")
            for d in opened:
                _guard(d.close, f"driver {d.name}: close")
            if self.handoff is not None and hasattr(self.handoff, "shutdown"):
                _guard(self.handoff.shutdown, "handoff: shutdown")
            raise
        wall0 = time.perf_counter()
        frozen = False
        if clock.realtime and self.freeze_gc:
            # Collect once and move everything that exists to the permanent generation, so
            # cyclic-GC passes during the run only walk what the run allocates.
            gc.collect()
            gc.freeze()
            frozen = True
        clock.start()
        try:
            self._loop()
        except KeyboardInterrupt:
            self.request_stop("interrupted (KeyboardInterrupt)")
            log.warning("interrupted: shutting down cleanly")
        finally:
            end_ns = clock.now_ns()
            clock.stop()
            if frozen:
                gc.unfreeze()
            # also when something the scan does not catch (SystemExit from a program, a bug
            # in the loop itself) ends the run: outputs safe, drivers and programs closed
            self._shutdown()
        wall = time.perf_counter() - wall0
        report = RunReport(
            tasks=[r.diag.summary() for r in self._runs],
            drivers={d.name: _guard(d.diagnostics, f"driver {d.name}") or {}
                     for d in self._drivers()},
            clock=clock.info(), end_time_s=end_ns * 1e-9,
            stop_reason=self._stop_reason or "ended", faulted=self.faulted, wall_time_s=wall)
        return report

    def _loop(self) -> None:
        duration_ns = None if self.duration is None else round(self.duration * 1e9)
        max_scans = self.max_scans
        heap = [(0, r.task.priority, r.index) for r in self._runs]
        heapq.heapify(heap)
        runs = self._runs
        scans = 0
        while self._stop_reason is None:
            release, prio, idx = heap[0]
            if duration_ns is not None and release >= duration_ns:
                self._stop_reason = f"duration {self.duration} s reached"
                break
            if max_scans is not None and scans >= max_scans:
                self._stop_reason = f"{max_scans} scans done"
                break
            nxt = self._scan(runs[idx], release)
            heapq.heapreplace(heap, (nxt, prio, idx))
            scans += 1

    def _scan(self, run: _TaskRun, scheduled: int) -> int:
        """One scan of one task released at ``scheduled``; returns the next release."""
        clock = self.clock
        task = run.task
        period = task.interval_ns
        start = clock.wait_until(scheduled)
        cpu0 = time.perf_counter_ns()
        diag = run.diag
        overran = False
        late = start - scheduled
        if late >= period and task.overrun != CATCH_UP:
            # Started a whole slot late (a longer scan of another task, a late wake-up).
            n = late // period
            scheduled += n * period
            diag.skipped_slots += n
            diag.overruns += 1
            run.consecutive += 1
            overran = True
        last = run.last_start
        dt_ns = period if last is None else start - last
        run.last_start = start
        ctx = run.ctx
        now = start / 1e9  # correctly rounded: t = 19.9, not 19.900000000000002
        dt = dt_ns / 1e9
        ctx.dt = dt
        ctx.now = now
        ctx.cycle = diag.cycles
        image = self.image
        try:
            for d in task.drivers:
                d.latch_inputs(image, now, dt)
            if task.state == RUN:
                for p in task.programs:
                    p.run(ctx)
            else:
                task.drive_safe(image)
        except Exception as exc:  # a program or driver bug faults this task only
            diag.exceptions += 1
            log.exception("task %s: exception in scan %d at t=%.6f s", task.name,
                          diag.cycles, now)
            self._fault(run, f"exception: {type(exc).__name__}: {exc}")
        end = clock.now_ns()
        exec_ns = end - start
        nxt = scheduled + period
        if end > nxt:
            if not overran:
                diag.overruns += 1
                run.consecutive += 1
                overran = True
            if task.overrun != CATCH_UP:
                k = -(-end // period)  # first grid slot at or after the end
                diag.skipped_slots += k - nxt // period
                nxt = k * period
        if not overran:
            run.consecutive = 0
        if task.state == RUN:
            wd = task.watchdog
            # The execution limit guards against a slow or hung program: wall time, also
            # when a demo speed-up makes task time run faster (task ns = wall ns × speedup).
            exec_wall_ns = exec_ns / getattr(clock, "speedup", 1.0)
            if wd.max_exec_s is not None and exec_wall_ns > wd.max_exec_s * 1e9:
                diag.watchdog_trips += 1
                self._fault(run, f"watchdog: execution {exec_wall_ns * 1e-9:.6f} s > "
                                 f"max_exec_s {wd.max_exec_s} s")
            elif (wd.max_consecutive_overruns is not None
                  and run.consecutive >= wd.max_consecutive_overruns):
                diag.watchdog_trips += 1
                self._fault(run, f"watchdog: {run.consecutive} consecutive overruns")
        try:
            for d in task.drivers:
                d.publish_outputs(image, now)
            for d in task.drivers:
                d.housekeeping(image, now)
        except Exception as exc:
            diag.exceptions += 1
            log.exception("task %s: driver exception in publish/housekeeping", task.name)
            self._fault(run, f"driver exception: {type(exc).__name__}: {exc}")
        if ctx.events:
            for msg in ctx.events:
                log.info("task %s t=%.6f: %s", task.name, now, msg)
            ctx.events.clear()
        # latency against the slot the scan was released for (before any skip): a late
        # start is never hidden by the skip
        diag.record(late, exec_ns, dt_ns, time.perf_counter_ns() - cpu0)
        return nxt

    def _fault(self, run: _TaskRun, reason: str) -> None:
        task = run.task
        first = task.state != FAULT
        task.fault(self.image, reason, run.ctx.now)
        run.diag.state = FAULT
        run.diag.fault_reason = reason
        self.faulted = True
        if first:
            log.error("task %s: FAULT at t=%.6f s: %s; outputs driven safe", task.name,
                      run.ctx.now, reason)
            for p in task.programs:
                _guard(lambda p=p: p.on_fault(run.ctx), f"program {p.name}: on_fault")

    def _shutdown(self) -> None:
        image = self.image
        for run in self._runs:
            task = run.task
            if self.safe_on_stop:
                task.drive_safe(image)
            for d in task.drivers:
                _guard(lambda d=d, now=run.ctx.now: d.publish_outputs(image, now),
                       f"driver {d.name}: final publish")
        for run in self._runs:
            for p in run.task.programs:
                _guard(p.close, f"program {p.name}: close")
        for d in self._drivers():
            _guard(d.close, f"driver {d.name}: close")
        if self.handoff is not None and hasattr(self.handoff, "shutdown"):
            _guard(self.handoff.shutdown, "handoff: shutdown")


def _guard(fn: Any, what: str) -> Any:
    """Call ``fn``; log (never raise) an exception - used on the shutdown path."""
    try:
        return fn()
    except Exception:
        log.exception("%s failed", what)
        return None
