"""The scan executor in simulated time: grid, overruns, watchdog, faults, multi-task order."""

import logging
import math

import pytest

from plc_runtime.core.clock import SimClock
from plc_runtime.core.executor import Executor
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import IODriver, Program
from plc_runtime.core.task import CATCH_UP, FAULT, RUN, SKIP, Task, Watchdog

MS = 1_000_000  # ns


class Recorder(Program):
    """Records (cycle, now, dt); optionally costs virtual time; writes u = cycle."""

    def __init__(self, log: list, cost_ms: dict[int, float] | None = None, out: str = "u",
                 name: str = "rec") -> None:
        self.log = log
        self.cost = cost_ms or {}
        self.out = out
        self.name = name
        self.faults = 0

    def run(self, ctx) -> None:
        self.log.append((self.name, ctx.cycle, round(ctx.now * 1e9), round(ctx.dt * 1e9)))
        ctx.image[self.out] = float(ctx.cycle)
        c = self.cost.get(ctx.cycle, self.cost.get(-1, 0.0))
        if c:
            ctx.executor.clock.advance(round(c * MS))

    def on_fault(self, ctx) -> None:
        self.faults += 1


class Boom(Program):
    def __init__(self, at: int, exc: type[BaseException] = RuntimeError) -> None:
        self.at = at
        self.exc = exc

    def run(self, ctx) -> None:
        if ctx.cycle == self.at:
            raise self.exc(f"boom at cycle {ctx.cycle}")


class SpyDriver(IODriver):
    def __init__(self, name: str = "spy") -> None:
        self.name = name
        self.calls: list[tuple] = []
        self.published: list[float] = []

    def open(self):
        self.calls.append(("open",))

    def latch_inputs(self, image, now, dt):
        self.calls.append(("latch", round(now * 1e9)))

    def publish_outputs(self, image, now):
        self.calls.append(("publish", round(now * 1e9)))
        self.published.append(image["u"])

    def housekeeping(self, image, now):
        self.calls.append(("hk",))

    def close(self):
        self.calls.append(("close",))


def image(*extra: ImageVar) -> ProcessImage:
    return ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=-1.0), *extra])


def run_one(programs, duration, interval=0.010, **task_kw):
    img = image()
    task = Task("main", interval, programs, **task_kw)
    ex = Executor(img, [task], SimClock(), duration=duration, safe_on_stop=False)
    return ex, ex.run(), img


def test_grid_cycles_now_and_dt():
    log: list = []
    ex, rep, _ = run_one([Recorder(log)], duration=0.1)
    assert [c for _, c, _, _ in log] == list(range(10))  # scans at 0..90 ms, none at 100
    assert [t for _, _, t, _ in log] == [k * 10 * MS for k in range(10)]
    assert all(dt == 10 * MS for *_, dt in log)
    t = rep.tasks[0]
    assert t["cycles"] == 10 and t["overruns"] == 0 and rep.faulted is False
    assert t["period_s"]["mean"] == pytest.approx(0.010)


def test_overrun_skip_timing_diagram():
    # scan 2 (t = 20 ms) takes 25 ms, ends at 45: slots 30 and 40 are skipped, next at 50.
    log: list = []
    _, rep, _ = run_one([Recorder(log, {2: 25.0})], duration=0.08, overrun=SKIP)
    assert [t // MS for _, _, t, _ in log] == [0, 10, 20, 50, 60, 70]
    assert [dt // MS for *_, dt in log] == [10, 10, 10, 30, 10, 10]  # the real dt
    t = rep.tasks[0]
    assert t["overruns"] == 1 and t["skipped_slots"] == 2
    assert t["exec_s"]["max"] == pytest.approx(0.025)
    assert t["latency_s"]["max"] == 0.0


def test_overrun_catch_up_timing_diagram():
    # same load, catch_up: slot 30 starts late at 45 (ends 45 > 40: 2nd overrun),
    # slot 40 starts at 45 too (dt 0), then back on the grid at 50.
    log: list = []
    _, rep, _ = run_one([Recorder(log, {2: 25.0})], duration=0.08, overrun=CATCH_UP)
    assert [t // MS for _, _, t, _ in log] == [0, 10, 20, 45, 45, 50, 60, 70]
    assert [dt // MS for *_, dt in log] == [10, 10, 10, 25, 0, 5, 10, 10]
    t = rep.tasks[0]
    assert t["overruns"] == 2 and t["skipped_slots"] == 0
    assert t["latency_s"]["max"] == pytest.approx(0.015)  # slot 30 started at 45


def test_watchdog_exec_limit_drives_safe_outputs_and_faults():
    log: list = []
    rec = Recorder(log, {3: 6.0})
    spy = SpyDriver()
    img = image()
    task = Task("main", 0.010, [rec], watchdog=Watchdog(max_exec_s=0.005), drivers=[spy])
    ex = Executor(img, [task], SimClock(), duration=0.1, safe_on_stop=False)
    rep = ex.run()
    assert [c for _, c, _, _ in log] == [0, 1, 2, 3]  # no program scan after the trip
    assert spy.published[:3] == [0.0, 1.0, 2.0]
    assert spy.published[3] == -1.0  # the tripping scan already publishes the safe value
    assert all(v == -1.0 for v in spy.published[3:10])  # I/O stays alive, outputs safe
    t = rep.tasks[0]
    assert t["watchdog_trips"] == 1 and t["state"] == FAULT and "watchdog" in t["fault_reason"]
    assert t["cycles"] == 10 and rep.faulted and rec.faults == 1
    assert task.state == FAULT


def test_watchdog_consecutive_overruns():
    log: list = []
    # every scan from cycle 1 on takes 15 ms on a 10 ms grid -> an overrun each scan
    rec = Recorder(log, {0: 0.0, -1: 15.0})
    _, rep, img = run_one([rec], duration=0.2, watchdog=Watchdog(max_consecutive_overruns=3))
    t = rep.tasks[0]
    assert t["watchdog_trips"] == 1 and "3 consecutive overruns" in t["fault_reason"]
    assert [c for _, c, _, _ in log] == [0, 1, 2, 3]  # overruns at cycles 1, 2, 3 -> trip
    assert img["u"] == -1.0


class Clearer(Program):
    """In another task: clears the fault of 'main' at t >= at."""

    def __init__(self, at: float) -> None:
        self.at = at
        self.done = False

    def run(self, ctx) -> None:
        if not self.done and ctx.now >= self.at:
            self.done = True
            ctx.executor.clear_fault("main")


def test_fault_can_be_cleared_and_programs_resume():
    log: list = []
    img = image()
    main = Task("main", 0.010, [Recorder(log, {2: 6.0})], watchdog=Watchdog(max_exec_s=0.005))
    helper = Task("helper", 0.050, [Clearer(0.05)], priority=5)
    ex = Executor(img, [main, helper], SimClock(), duration=0.1, safe_on_stop=False)
    rep = ex.run()
    cycles = [c for _, c, _, _ in log]
    # scans 0, 1, 2 (trips), faulted over 3..5, cleared by helper at t = 50 ms (it runs
    # after main's 50 ms scan: lower priority), so programs run again from t = 60 ms
    assert [t // MS for _, _, t, _ in log] == [0, 10, 20, 60, 70, 80, 90]
    assert cycles == [0, 1, 2, 6, 7, 8, 9]
    assert rep.tasks[0]["state"] == RUN and rep.tasks[0]["watchdog_trips"] == 1
    assert rep.faulted  # a fault happened, even though it was cleared


def test_exception_faults_only_that_task(caplog):
    log_a: list = []
    log_b: list = []
    img = image(ImageVar("v", "REAL", 0.0, "output", safe=5.0))
    a = Task("a", 0.010, [Recorder(log_a, name="a"), Boom(at=4)], outputs=["u"])
    b = Task("b", 0.010, [Recorder(log_b, out="v", name="b")], priority=1, outputs=["v"])
    ex = Executor(img, [a, b], SimClock(), duration=0.1, safe_on_stop=False)
    with caplog.at_level(logging.ERROR, logger="plc_runtime.core.executor"):
        rep = ex.run()
    assert len(log_a) == 5 and len(log_b) == 10  # b goes on
    assert img["u"] == -1.0 and img["v"] == 9.0  # a's output safe, b's untouched
    ta, tb = rep.tasks
    assert ta["state"] == FAULT and ta["exceptions"] == 1 and "RuntimeError" in ta["fault_reason"]
    assert tb["state"] == RUN and tb["exceptions"] == 0
    assert rep.faulted
    tracebacks = [r for r in caplog.records if r.exc_info]
    assert tracebacks and "boom at cycle 4" in str(tracebacks[0].exc_info[1])


def test_multi_task_interleaving_by_grid_time_then_priority():
    log: list = []
    img = image(ImageVar("v", "REAL", 0.0))
    fast = Task("fast", 0.010, [Recorder(log, name="fast")], priority=1)
    slow = Task("slow", 0.025, [Recorder(log, out="v", name="slow")], priority=0)
    Executor(img, [fast, slow], SimClock(), duration=0.051, safe_on_stop=False).run()
    order = [(t // MS, n) for n, _, t, _ in log]
    assert order == [(0, "slow"), (0, "fast"), (10, "fast"), (20, "fast"), (25, "slow"),
                     (30, "fast"), (40, "fast"), (50, "slow"), (50, "fast")]


def test_long_scan_of_one_task_delays_the_other():
    log: list = []
    img = image(ImageVar("v", "REAL", 0.0))
    fast = Task("fast", 0.010, [Recorder(log, name="fast")], priority=0)
    slow = Task("slow", 0.100, [Recorder(log, out="v", name="slow", cost_ms={0: 25.0})],
                priority=1)
    rep = Executor(img, [fast, slow], SimClock(), duration=0.05, safe_on_stop=False).run()
    # slow's first scan runs 0..25 ms: fast's 10 and 20 ms slots are lost, it resumes at 25
    # (start 15 ms late on slot 10 -> counted as an overrun, runs as slot 20), then 30, 40
    fast_starts = [t // MS for n, _, t, _ in log if n == "fast"]
    assert fast_starts == [0, 25, 30, 40]
    f = rep.tasks[0]
    assert f["overruns"] == 1 and f["skipped_slots"] == 1
    assert f["latency_s"]["max"] == pytest.approx(0.015)  # against its own slot, 10 ms


def test_scan_order_and_clean_stop_by_program():
    class StopAt(Program):
        def run(self, ctx):
            ctx.image["u"] = 3.0
            if ctx.cycle == 2:
                ctx.request_stop("enough")

    spy = SpyDriver()
    img = image()
    task = Task("main", 0.010, [StopAt()], drivers=[spy])
    rep = Executor(img, [task], SimClock(), duration=1.0).run()
    assert spy.calls == [("open",),
                         ("latch", 0), ("publish", 0), ("hk",),
                         ("latch", 10 * MS), ("publish", 10 * MS), ("hk",),
                         ("latch", 20 * MS), ("publish", 20 * MS), ("hk",),
                         ("publish", 20 * MS), ("close",)]
    assert spy.published == [3.0, 3.0, 3.0, -1.0]  # final publish: safe values
    assert "enough" in rep.stop_reason and not rep.faulted


def test_keyboard_interrupt_shuts_down_cleanly():
    spy = SpyDriver()
    img = image()
    task = Task("main", 0.010, [Recorder([]), Boom(at=3, exc=KeyboardInterrupt)],
                drivers=[spy])
    rep = Executor(img, [task], SimClock(), duration=1.0).run()
    assert rep.stop_reason.startswith("interrupted")
    assert spy.calls[-1] == ("close",) and spy.published[-1] == -1.0
    assert rep.tasks[0]["cycles"] == 3 and img["u"] == -1.0


def test_diagnostics_ring_wrap_keeps_exact_min_mean_max():
    costs = {k: float(k % 7) for k in range(50)}  # exec time k % 7 ms
    img = image()
    task = Task("main", 0.010, [Recorder([], costs)])
    ex = Executor(img, [task], SimClock(), duration=0.5, diagnostics_capacity=8,
                  safe_on_stop=False)
    t = ex.run().tasks[0]
    execs = [k % 7 for k in range(50)]
    assert t["cycles"] == 50
    assert t["exec_s"]["max"] == pytest.approx(0.006) and t["exec_s"]["min"] == 0.0
    assert t["exec_s"]["mean"] == pytest.approx(sum(execs) / 50 * 1e-3)
    assert math.isfinite(t["exec_s"]["p99"])


def test_two_sim_runs_are_bit_identical():
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import load_config

    def run() -> list:
        cfg = load_config("configs/runtime_demo.yaml")
        cfg.runtime.duration = 20.0
        ex = build_executor(cfg)
        ex.run()
        trace = next(p for p in ex.tasks[0].programs if p.name == "trace")
        return trace.rows

    a, b = run(), run()
    assert len(a) == 200 and a == b  # exact float equality, noise included


def test_invalid_task_arguments():
    with pytest.raises(ValueError, match="interval"):
        Task("x", 0.0)
    with pytest.raises(ValueError, match="overrun"):
        Task("x", 0.1, overrun="later")
    with pytest.raises(ValueError, match="unique"):
        Executor(image(), [Task("x", 0.1), Task("x", 0.2)])


def test_driver_open_failure_starts_nothing_and_closes_the_opened_ones():
    class Broken(SpyDriver):
        def open(self):
            raise OSError("no such bus")

    good, bad = SpyDriver("good"), Broken("bad")
    log: list = []
    task = Task("main", 0.010, [Recorder(log)], drivers=[good, bad])
    with pytest.raises(OSError, match="no such bus"):
        Executor(image(), [task], SimClock(), duration=1.0).run()
    assert good.calls == [("open",), ("close",)] and log == []


def test_programs_open_after_drivers_and_a_failing_open_closes_everything():
    events: list = []

    class Prog(Program):
        def __init__(self, name, fail=False):
            self.name, self.fail = name, fail

        def open(self):
            events.append(("open", self.name))
            if self.fail:
                raise RuntimeError("cannot start recorder")

        def run(self, ctx):
            events.append(("run", self.name))

        def close(self):
            events.append(("close", self.name))

    class Drv(SpyDriver):
        def open(self):
            events.append(("open", "driver"))

        def close(self):
            events.append(("close", "driver"))

    task = Task("main", 0.010, [Prog("a"), Prog("b")], drivers=[Drv()])
    Executor(image(), [task], SimClock(), duration=0.01).run()
    assert events == [("open", "driver"), ("open", "a"), ("open", "b"), ("run", "a"),
                      ("run", "b"), ("close", "a"), ("close", "b"), ("close", "driver")]
    events.clear()
    task = Task("main", 0.010, [Prog("a"), Prog("b", fail=True)], drivers=[Drv()])
    with pytest.raises(RuntimeError, match="recorder"):
        Executor(image(), [task], SimClock(), duration=0.01).run()
    assert events == [("open", "driver"), ("open", "a"), ("open", "b"), ("close", "a"),
                      ("close", "driver")]


def test_a_handoff_that_cannot_start_closes_what_was_opened():
    """warm_up (the worker process) failing is a start failure like a driver's: the opened
    drivers and programs are closed again, the hand-off shut down, nothing ran."""
    events: list = []

    class Prog(Program):
        name = "p"
        uses_handoff = True

        def open(self):
            events.append("open program")

        def run(self, ctx):
            events.append("run")

        def close(self):
            events.append("close program")

    class Handoff:  # the Handoff protocol, with a worker that cannot start
        def bind_clock(self, clock):
            events.append("bind clock")

        def submit(self, *args):
            raise AssertionError("nothing runs, so nothing is submitted")

        def warm_up(self):
            raise RuntimeError("worker process did not start")

        def shutdown(self):
            events.append("shutdown handoff")

    drv = SpyDriver()
    task = Task("main", 0.010, [Prog()], drivers=[drv])
    with pytest.raises(RuntimeError, match="worker process"):
        Executor(image(), [task], SimClock(), handoff=Handoff(), duration=0.05).run()
    assert events == ["open program", "bind clock", "close program", "shutdown handoff"]
    assert drv.calls == [("open",), ("close",)]


def test_an_exit_from_a_program_still_shuts_down_with_safe_outputs():
    """SystemExit is not an Exception: it ends the run, but never without the clean stop."""
    drv = SpyDriver()
    task = Task("main", 0.010, [Recorder([]), Boom(3, SystemExit)], drivers=[drv])
    img = image()
    with pytest.raises(SystemExit):
        Executor(img, [task], SimClock(), duration=1.0).run()
    assert img["u"] == -1.0 and drv.published[-1] == -1.0  # safe value published
    assert drv.calls[-1] == ("close",)


class _Sleeper(Program):
    """A program whose scan takes ``wall_s`` of wall time (a test may sleep; a block never)."""

    name = "sleeper"

    def __init__(self, wall_s: float) -> None:
        self.wall_s = wall_s

    def run(self, ctx) -> None:
        import time

        time.sleep(self.wall_s)


@pytest.mark.parametrize("wall_s, trips", [(0.002, False), (0.400, True)])
def test_watchdog_limit_is_wall_time_under_a_speedup(wall_s, trips):
    """×1000: a 2 ms scan is 2 s of task time, but the 200 ms limit guards wall time.

    The margins (100× below the limit, 2× above it) keep the verdict clear on a loaded
    machine, where a 2 ms sleep can take tens of milliseconds of wall time."""
    from plc_runtime.core.clock import RealTimeClock

    task = Task("main", 10.0, [_Sleeper(wall_s)], watchdog=Watchdog(max_exec_s=0.200))
    ex = Executor(image(), [task], RealTimeClock(speedup=1000.0, lower_slack=False),
                  max_scans=5, safe_on_stop=False)
    rep = ex.run()
    assert (rep.tasks[0]["watchdog_trips"] == 1) is trips
