"""Overload is loud (issue 16 item 11): a task that skips more than 5 % of its slots is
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
