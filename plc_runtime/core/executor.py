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

Watchdog: each scan's context carries ``deadline`` (``time.perf_counter()`` seconds at
which the task's ``max_exec_s`` runs out; +inf without a limit). A program that can stop
itself mid-scan (compiled ST checks it at every loop back-edge) raises ``WatchdogStop``
when it passes the deadline: the task faults at once with a reason naming the program and
"watchdog". A program that cannot (plain Python) is judged after its scan returns: the
execution time against ``max_exec_s``; a Python loop that never returns is not stopped
by the executor (docs/ARCHITECTURE.md, Watchdog).

Faults: an exception from a program or a driver, or a watchdog trip, faults only that
task: its outputs go to their safe values and are published in the same scan, the
traceback goes to the log, programs get ``on_fault``; other tasks go on.  The run report
says ``faulted`` when any fault happened (the CLI turns it into exit code 1).

Start: drivers ``open()``, then programs ``open()`` (in task and program order), then the
hand-off's worker (``warm_up``); if one fails, what was opened is closed again (the
hand-off shut down) and the exception propagates (nothing ran).  Start-up and shutdown
are one ``contextlib.ExitStack``: each start step pushes its stop, so a failed start and
the end of a run unwind the same way.

RETAIN (``retain``, a :class:`plc_runtime.core.retain.Retainer`): after the drivers opened
and before the programs open, the checked store is applied (warm restart) and its line
announced; after every scan ``after_scan`` (a clock read; at most every
``retain_interval`` s a snapshot handed to the store's writer thread); at stop, after the
outputs went safe, the final store.

Stopping: ``duration`` (no scan is started at or after it), ``max_scans`` (total scans),
a program calling ``ctx.request_stop(reason)``, or KeyboardInterrupt.  Every stop is
clean: each task's outputs are driven safe and published, drivers and programs closed,
the hand-off shut down, and the report returned.
"""

from __future__ import annotations

import gc
import heapq
import logging
import math
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from typing import Any

from plc_runtime.core.clock import Clock, SimClock
from plc_runtime.core.diagnostics import RunReport, TaskDiagnostics
from plc_runtime.core.handoff import Handoff
from plc_runtime.core.image import ProcessImage
from plc_runtime.core.program import IODriver, Program, ScanContext
from plc_runtime.core.retain import Retainer
from plc_runtime.core.task import CATCH_UP, FAULT, RUN, Task

log = logging.getLogger(__name__)

__all__ = ["Executor", "RuntimeScanContext", "WatchdogStop"]

OVERLOAD_POLICIES = ("warn", "fault", "ignore")
OVERLOAD_FRACTION = 0.05
"""A task that skipped more than this fraction of its slots is overloaded."""
OVERLOAD_MIN_SLOTS = 50
"""Slots that must have elapsed before the fraction is judged (a start-up hiccup is not
an overload)."""


class WatchdogStop(Exception):
    """Raised by a program that stopped itself at the scan's ``deadline`` (a runaway
    loop); ``program`` names it, the message says where it was stopped."""

    def __init__(self, program: str, where: str) -> None:
        self.program = program
        super().__init__(where)


@dataclass
class RuntimeScanContext(ScanContext):
    """ScanContext plus the runtime services a program may use.

    ``request_stop(reason)`` ends the run after the current scan; ``executor`` gives
    access to the clock (e.g. ``SimClock.advance`` in tests) and to ``clear_fault``;
    ``deadline`` is the ``time.perf_counter()`` time at which this scan's execution limit
    (the task's ``max_exec_s``, wall time) runs out, +inf without one.
    """

    executor: Executor | None = None
    deadline: float = math.inf

    def request_stop(self, reason: str = "stop requested by a program") -> None:
        if self.executor is not None:
            self.executor.request_stop(f"{self.task}: {reason}")


class _TaskRun:
    """Mutable per-run bookkeeping of one task (kept off the Task for a clean restart)."""

    __slots__ = ("task", "diag", "ctx", "last_start", "consecutive", "index")

    def slot_loss(self) -> float:
        """Fraction of the task's grid slots skipped so far (0 when none elapsed)."""
        slots = self.diag.cycles + self.diag.skipped_slots
        return self.diag.skipped_slots / slots if slots else 0.0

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
                 clock: Clock | None = None, *, handoff: Handoff | None = None,
                 duration: float | None = None, max_scans: int | None = None,
                 diagnostics_capacity: int = 1 << 16, safe_on_stop: bool = True,
                 freeze_gc: bool = True, overload: str = "warn",
                 retain: Retainer | None = None) -> None:
        if not tasks:
            raise ValueError("Executor: at least one task is needed")
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"Executor: task names must be unique, got {names}")
        self.image = image
        self.tasks = list(tasks)
        self.clock: Clock = clock if clock is not None else SimClock()
        self.handoff = handoff
        self.duration = duration
        self.max_scans = max_scans
        self.safe_on_stop = safe_on_stop
        self.freeze_gc = freeze_gc
        if overload not in OVERLOAD_POLICIES:
            raise ValueError(f"Executor: overload must be one of {OVERLOAD_POLICIES}")
        self.overload = overload
        self.retain = retain
        self.announce: Callable[[str], None] = log.info   # the warm/cold restart line
        self._capacity = diagnostics_capacity
        self._stop_reason: str | None = None
        self.faulted = False
        self.scanning = False  # True from the first scan's start to the end of the run
        self._runs: list[_TaskRun] = []
        self._end_ns = 0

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
        """Run until a stop condition; return the report. Never raises from a scan.

        Start-up and shutdown are one ``ExitStack``: what was started is stopped again in
        the reverse order (hand-off last), after a failed start as after the run."""
        self._new_run()
        with ExitStack() as stack:
            self._start(stack)  # a failure here unwinds what was opened and propagates
            wall0 = time.perf_counter()
            # at the end, before anything is closed: every task's outputs safe, published
            stack.callback(self._publish_safe)
            if self.clock.realtime and self.freeze_gc:
                # Collect once and move everything that exists to the permanent generation,
                # so cyclic-GC passes during the run only walk what the run allocates.
                gc.collect()
                gc.freeze()
                stack.callback(gc.unfreeze)
            self.clock.start()
            self.scanning = True
            stack.callback(self._stop_clock)
            log.info("run started: %d task(s), %s clock", len(self.tasks),
                     "real-time" if self.clock.realtime else "simulated")
            try:
                self._loop()
            except KeyboardInterrupt:
                self.request_stop("interrupted (KeyboardInterrupt)")
                log.warning("interrupted: shutting down cleanly")
            # leaving the block (also on SystemExit from a program or a bug in the loop)
            # stops the clock, drives outputs safe, closes programs, drivers, the hand-off
        return self._report(time.perf_counter() - wall0)

    def _new_run(self) -> None:
        """Fresh per-run state: no stop reason, no fault, one bookkeeping record per task."""
        self._stop_reason = None
        self.faulted = False
        self.scanning = False
        self._runs = []
        for i, task in enumerate(self.tasks):
            task.clear_fault()
            ctx = RuntimeScanContext(image=self.image, dt=task.interval, now=0.0, cycle=0,
                                     task=task.name, handoff=self.handoff, executor=self)
            self._runs.append(_TaskRun(task, i, ctx, self._capacity))

    def _start(self, stack: ExitStack) -> None:
        """Open drivers, then programs (task and program order), then the hand-off's
        worker; push each group's stop onto ``stack`` before the first of it starts."""
        handoff = self.handoff
        if handoff is not None:
            stack.callback(_guard, handoff.shutdown, "handoff: shutdown")
        opened: list[IODriver] = []
        stack.callback(_close_all, opened, "driver")
        for d in self._drivers():
            d.open()
            opened.append(d)
        if self.retain is not None:  # checked when built: applying cannot fail half-way
            self.announce(self.retain.apply())
            self.retain.start()
            stack.callback(_guard, self.retain.close, "retain: final store")
        started: list[Program] = []
        stack.callback(_close_all, started, "program")
        for t in self.tasks:  # programs start their resources after the drivers opened
            for p in t.programs:
                opener = getattr(p, "open", None)  # a duck-typed program may have none
                if opener is not None:
                    opener()
                started.append(p)
        if handoff is not None:
            handoff.bind_clock(self.clock)
            if any(getattr(p, "uses_handoff", False) for t in self.tasks for p in t.programs):
                handoff.warm_up()  # start the worker before the first scan, not in it

    def _stop_clock(self) -> None:
        self._end_ns = self.clock.now_ns()
        self.clock.stop()

    def _report(self, wall_s: float) -> RunReport:
        return RunReport(
            tasks=[r.diag.summary() for r in self._runs],
            drivers={d.name: _guard(d.diagnostics, f"driver {d.name}") or {}
                     for d in self._drivers()},
            clock=self.clock.info(), end_time_s=self._end_ns * 1e-9,
            stop_reason=self._stop_reason or "ended", faulted=self.faulted, wall_time_s=wall_s,
            retain=self.retain.diagnostics() if self.retain is not None else None)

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
        start = self.clock.wait_until(scheduled)
        cpu0 = time.perf_counter_ns()
        late = start - scheduled
        scheduled, overran = self._skip_missed_slots(run, scheduled, late)
        last = run.last_start
        dt_ns = run.task.interval_ns if last is None else start - last
        run.last_start = start
        ctx = run.ctx
        now = start / 1e9  # correctly rounded: t = 19.9, not 19.900000000000002
        ctx.dt = dt_ns / 1e9
        ctx.now = now
        ctx.cycle = run.diag.cycles
        limit = run.task.watchdog.max_exec_s
        ctx.deadline = math.inf if limit is None else time.perf_counter() + limit
        self._latch_and_run(run)
        end = self.clock.now_ns()
        exec_ns = end - start
        nxt = self._next_release(run, scheduled, end, overran)
        if run.diag.skipped_slots and not run.diag.overloaded:
            self._check_overload(run)
        if run.task.state == RUN:
            self._watchdog(run, exec_ns)
        self._publish_and_housekeep(run)
        # latency against the slot the scan was released for (before any skip): a late
        # start is never hidden by the skip
        run.diag.record(late, exec_ns, dt_ns, time.perf_counter_ns() - cpu0)
        if self.retain is not None:
            self.retain.after_scan()
        return nxt

    def _skip_missed_slots(self, run: _TaskRun, scheduled: int, late: int) -> tuple[int, bool]:
        """A start a whole slot late (a longer scan of another task, a late wake-up) counts
        as an overrun; under ``skip`` the missed slots are dropped.  Returns the slot this
        scan stands for and whether it overran."""
        period = run.task.interval_ns
        if late < period or run.task.overrun == CATCH_UP:
            return scheduled, False
        n = late // period
        run.diag.skipped_slots += n
        run.diag.overruns += 1
        run.consecutive += 1
        return scheduled + n * period, True

    def _latch_and_run(self, run: _TaskRun) -> None:
        """Latch the task's inputs and run its programs (or, while FAULT, re-apply the safe
        outputs); an exception faults this task only."""
        task, ctx, image = run.task, run.ctx, self.image
        try:
            for d in task.drivers:
                d.latch_inputs(image, ctx.now, ctx.dt)
            if task.state == RUN:
                for p in task.programs:
                    p.run(ctx)
            else:
                task.drive_safe(image)
        except WatchdogStop as stop:  # a runaway program stopped itself at the deadline
            run.diag.watchdog_trips += 1
            self._fault(run, f"watchdog: program {stop.program} stopped: ran past max_exec_s "
                             f"{task.watchdog.max_exec_s} s ({stop})")
        except Exception as exc:  # a program or driver bug faults this task only
            run.diag.exceptions += 1
            log.exception("task %s: exception in scan %d at t=%.6f s", task.name,
                          run.diag.cycles, ctx.now)
            self._fault(run, f"exception: {type(exc).__name__}: {exc}")

    def _next_release(self, run: _TaskRun, scheduled: int, end: int, overran: bool) -> int:
        """The next grid slot after a scan that ended at ``end`` (the overrun policy), and
        the overrun bookkeeping the watchdog reads."""
        task, diag = run.task, run.diag
        period = task.interval_ns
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
        return nxt

    def _watchdog(self, run: _TaskRun, exec_ns: int) -> None:
        """Fault the task when its scan ran too long or overran too often in a row."""
        wd = run.task.watchdog
        # The execution limit guards against a slow or hung program: wall time, also
        # when a demo speed-up makes task time run faster (task ns = wall ns × speedup).
        exec_wall_ns = exec_ns / self.clock.speedup
        if wd.max_exec_s is not None and exec_wall_ns > wd.max_exec_s * 1e9:
            run.diag.watchdog_trips += 1
            names = ", ".join(p.name for p in run.task.programs)
            self._fault(run, f"watchdog: execution {exec_wall_ns * 1e-9:.6f} s > "
                             f"max_exec_s {wd.max_exec_s} s (programs: {names})")
        elif (wd.max_consecutive_overruns is not None
              and run.consecutive >= wd.max_consecutive_overruns):
            run.diag.watchdog_trips += 1
            self._fault(run, f"watchdog: {run.consecutive} consecutive overruns")

    def _check_overload(self, run: _TaskRun) -> None:
        """Overload is loud: once more than OVERLOAD_FRACTION of a task's slots after its
        start-up (diagnostics.STARTUP_SLOTS; at least OVERLOAD_MIN_SLOTS of them) were
        skipped, the task runs below its rate: a warning, the diagnostics flag
        ``overloaded``, and under ``overload: fault`` a task fault (outputs safe, exit 1).
        ``ignore`` leaves only the counters.  Skipped slots in the start-up are reported
        (the diagnostics' episodes), not judged."""
        diag = run.diag
        after = diag.after_startup()
        if (self.overload == "ignore" or after is None or after[0] < OVERLOAD_MIN_SLOTS
                or after[1] / after[0] <= OVERLOAD_FRACTION):
            return
        diag.overloaded = True
        reason = (f"overload: {after[1]} of the {after[0]} slots since the start-up "
                  f"skipped ({after[1] / after[0]:.0%}, t = {run.ctx.now:.6g} s); the task "
                  "runs below its rate")
        log.warning("task %s: %s", run.task.name, reason)
        if self.overload == "fault":
            self._fault(run, reason)

    def _publish_and_housekeep(self, run: _TaskRun) -> None:
        """Publish the outputs, run the drivers' housekeeping, log the programs' events."""
        task, ctx, image = run.task, run.ctx, self.image
        now = ctx.now
        try:
            for d in task.drivers:
                d.publish_outputs(image, now)
            for d in task.drivers:
                d.housekeeping(image, now)
        except Exception as exc:
            run.diag.exceptions += 1
            log.exception("task %s: driver exception in publish/housekeeping", task.name)
            self._fault(run, f"driver exception: {type(exc).__name__}: {exc}")
        if ctx.events:
            for msg in ctx.events:
                log.info("task %s t=%.6f: %s", task.name, now, msg)
            ctx.events.clear()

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
                _guard(partial(p.on_fault, run.ctx), f"program {p.name}: on_fault")

    def _publish_safe(self) -> None:
        """End of a run: each task's outputs to their safe values (``safe_on_stop``) and
        published by its drivers, whatever ended the run."""
        image = self.image
        for run in self._runs:
            task = run.task
            if self.safe_on_stop:
                task.drive_safe(image)
            for d in task.drivers:
                _guard(partial(d.publish_outputs, image, run.ctx.now),
                       f"driver {d.name}: final publish")
        reason = self._stop_reason or "ended"
        faults = [f"task {r.task.name} in FAULT: {r.diag.fault_reason}" for r in self._runs
                  if r.diag.state == FAULT]
        text = "; ".join([reason, *faults])
        now = max((r.ctx.now for r in self._runs), default=0.0)
        for d in self._drivers():
            hook = getattr(d, "run_ended", None)  # a duck-typed driver may have none
            if hook is not None:
                _guard(partial(hook, text, now), f"driver {d.name}: run_ended")


def _close_all(items: list[Program] | list[IODriver], kind: str) -> None:
    """Close what was opened, in opening order; log (never raise) a failure."""
    for item in items:
        _guard(item.close, f"{kind} {item.name}: close")


def _guard(fn: Callable[[], Any], what: str) -> Any:
    """Call ``fn``; log (never raise) an exception - used on the shutdown path."""
    try:
        return fn()
    except Exception:
        log.exception("%s failed", what)
        return None
