"""Overload is loud: a task that skips more than 5 % of its slots is
flagged ``overloaded`` with a warning; ``runtime.overload: fault`` faults it (exit 1)."""

from __future__ import annotations

import logging
import time

import pytest

from plc_runtime.core.clock import RealTimeClock, SimClock
from plc_runtime.core.executor import Executor
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import Program, ScanContext
from plc_runtime.core.task import Task


class Busy(Program):
    """Burns ``seconds`` of wall time per scan (a program too heavy for its task)."""

    name = "busy"

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def run(self, ctx: ScanContext) -> None:
        end = time.perf_counter() + self.seconds
        while time.perf_counter() < end:
            pass


def _executor(clock, overload: str, busy: float) -> Executor:
    image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=0.0)])
    task = Task(name="loop", interval=0.005, programs=[Busy(busy)], outputs=["u"])
    return Executor(image, [task], clock, max_scans=80, overload=overload, freeze_gc=False)


@pytest.mark.parametrize("overload, faulted", [("warn", False), ("fault", True)])
def test_a_task_at_half_rate_is_flagged(overload, faulted, caplog):
    caplog.set_level(logging.WARNING)
    report = _executor(RealTimeClock(), overload, busy=0.008).run()
    t = report.tasks[0]
    assert t["skipped_slots"] > 0.3 * t["cycles"]
    assert t["overloaded"] is True
    assert "OVERLOADED" in report.table()
    assert any("overload:" in r.getMessage() for r in caplog.records)
    assert report.faulted is faulted


def test_ignore_keeps_only_the_counters(caplog):
    caplog.set_level(logging.WARNING)
    report = _executor(RealTimeClock(), "ignore", busy=0.008).run()
    assert report.tasks[0]["skipped_slots"] > 0
    assert report.tasks[0]["overloaded"] is False and not report.faulted
    assert not any("overload:" in r.getMessage() for r in caplog.records)


def test_no_overload_in_simulated_time():
    report = _executor(SimClock(), "fault", busy=0.0).run()
    assert report.tasks[0]["overloaded"] is False and not report.faulted


def test_overload_and_rt_priority_are_configuration_keys(tmp_path):
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import ConfigError, load_config

    p = tmp_path / "c.yaml"
    p.write_text("runtime: {overload: fault, rt_priority: 10}\n"
                 "tasks: [{name: t, interval: 0.1}]\n")
    cfg = load_config(p)
    assert cfg.runtime.overload == "fault" and cfg.runtime.rt_priority == 10
    assert build_executor(cfg).overload == "fault"
    p.write_text("runtime: {overload: loud}\ntasks: [{name: t, interval: 0.1}]\n")
    with pytest.raises(ConfigError, match="runtime.overload: must be one of warn, fault"):
        load_config(p)


class SlowAtStart(Program):
    """Costs ``seconds`` of simulated time in each of the first ``scans`` scans (a start-up
    burst, exactly reproducible), nothing afterwards."""

    name = "slow_at_start"

    def __init__(self, seconds: float, scans: int) -> None:
        self.seconds, self.scans, self.n = seconds, scans, 0

    def run(self, ctx: ScanContext) -> None:
        self.n += 1
        if self.n <= self.scans:
            ctx.executor.clock.advance(round(self.seconds * 1e9))


def test_a_start_up_burst_is_reported_with_its_time_not_latched(caplog):
    caplog.set_level(logging.WARNING)
    image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=0.0)])
    task = Task(name="loop", interval=0.01, programs=[SlowAtStart(0.045, 3)], outputs=["u"])
    report = Executor(image, [task], SimClock(), max_scans=4400, overload="fault").run()
    t = report.tasks[0]
    assert t["skipped_slots"] == 12  # three scans of 45 ms on a 10 ms grid: 4 slots each
    assert t["overloaded"] is False and not report.faulted
    (first,) = t["overload_episodes"]
    assert first == {"t_from": 0.0, "t_to": 1.0, "skipped": 12,  # 1 s windows
                     "start_up": True}
    line = next(ln for ln in report.table().splitlines() if "of slots" in ln)
    assert line.strip() == ("overloaded 0.27 % of slots (12 of 4412), during start-up "
                            "(t = 0-1 s: 12)")
    assert not any("overload:" in r.getMessage() for r in caplog.records)


def test_the_same_burst_after_the_start_up_is_an_overload():
    class SlowLater(SlowAtStart):
        def run(self, ctx: ScanContext) -> None:
            self.n += 1
            if 100 < self.n <= 100 + self.scans:
                ctx.executor.clock.advance(round(self.seconds * 1e9))

    image = ProcessImage([ImageVar("u", "REAL", 0.0, "output", safe=0.0)])
    task = Task(name="loop", interval=0.01, programs=[SlowLater(0.045, 3)], outputs=["u"])
    report = Executor(image, [task], SimClock(), max_scans=140, overload="warn").run()
    t = report.tasks[0]
    assert t["overloaded"] is True  # 12 of the first 62 slots after the start-up
    (ep,) = t["overload_episodes"]
    assert ep["start_up"] is False and ep["skipped"] == 12 and 1.0 <= ep["t_from"] < 1.1
    assert "OVERLOADED (runs below its rate after the start-up)" in report.table()


def test_overload_episodes_have_their_times_and_counts():
    from plc_runtime.core.diagnostics import STARTUP_SLOTS, TaskDiagnostics, overload_line

    d = TaskDiagnostics("control", 0.1)  # 1 s windows of 10 slots
    for k in range(3000):
        if k in (3, 1000, 1001, 2500):
            d.skipped_slots += 2
        d.record(1, 1, 1, 1)
    eps = d.summary()["overload_episodes"]
    assert [(e["start_up"], e["skipped"]) for e in eps] == [(True, 2), (False, 4), (False, 2)]
    assert 100.0 <= eps[1]["t_from"] < eps[1]["t_to"] <= 102.0
    assert d.after_startup() == (3008 - STARTUP_SLOTS, 6)
    assert overload_line(d.summary()).startswith("overloaded 0.27 % of slots (8 of 3008), "
                                                 "during start-up (t = 0-1 s: 2), t = 100-")
    assert overload_line(TaskDiagnostics("idle", 0.1).summary()) == ""
