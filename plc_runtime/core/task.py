"""A task: a named, periodic scan of programs with its own I/O, watchdog and fault state.

Priorities follow the IEC convention: a *smaller* number is a *higher* priority (0 is
the most urgent); it breaks ties between tasks released at the same instant.

Overrun policies (what happens when a scan ends after its next slot ``t_k + T``):

- ``skip`` (default): the missed slots are dropped; the next scan starts at the first
  grid slot at or after the end of the late scan.  The grid never shifts.
- ``catch_up``: every slot is run, late ones back to back, until the task is on time.

Either way the overrun is counted and the next scan's ``dt`` is the real time since the
previous scan start.  The watchdog trips when one scan's execution time exceeds
``max_exec_s`` (wall seconds, also under a demo speed-up) or ``max_consecutive_overruns``
scans in a row overran; it drives the
task's outputs to their safe values and puts the task in ``FAULT``.  A faulted task keeps
its I/O alive (inputs latched, safe outputs published every period) but runs no programs
until ``clear_fault()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from plc_runtime.core.image import ProcessImage
from plc_runtime.core.program import IODriver, Program

RUN = "RUN"
FAULT = "FAULT"
SKIP = "skip"
CATCH_UP = "catch_up"
OVERRUN_POLICIES = (SKIP, CATCH_UP)


@dataclass
class Watchdog:
    """Limits that fault the task; None disables a limit."""

    max_exec_s: float | None = None
    max_consecutive_overruns: int | None = None


@dataclass
class Task:
    """One periodic task.

    ``outputs``: the image outputs this task owns, driven to their safe values on a
    fault; None means every output of the image (the usual single-task case).
    ``drivers``: the I/O drivers this task latches and publishes each scan.
    """

    name: str
    interval: float
    programs: list[Program] = field(default_factory=list)
    priority: int = 0
    watchdog: Watchdog = field(default_factory=Watchdog)
    overrun: str = SKIP
    drivers: list[IODriver] = field(default_factory=list)
    outputs: list[str] | None = None

    def __post_init__(self) -> None:
        if not self.interval > 0:
            raise ValueError(f"task {self.name!r}: interval must be > 0, got {self.interval}")
        if self.overrun not in OVERRUN_POLICIES:
            raise ValueError(f"task {self.name!r}: overrun must be one of "
                             f"{', '.join(OVERRUN_POLICIES)}, not {self.overrun!r}")
        self.interval_ns = round(self.interval * 1e9)
        if self.interval_ns <= 0:
            raise ValueError(f"task {self.name!r}: interval below 1 ns")
        self.state = RUN
        self.fault_reason: str | None = None
        self.fault_time: float | None = None
        self.faults = 0

    def fault(self, image: ProcessImage, reason: str, now: float) -> None:
        """Enter FAULT: outputs to safe values (the caller publishes them)."""
        self.drive_safe(image)
        if self.state != FAULT:
            self.faults += 1
        self.state = FAULT
        self.fault_reason = reason
        self.fault_time = now

    def drive_safe(self, image: ProcessImage) -> None:
        """Set this task's outputs that declare a safe value to it."""
        if self.outputs is None:
            image.drive_safe()
            return
        for name in self.outputs:
            decl = image.declaration(name)
            if decl.safe is not None:
                image[name] = decl.safe

    def clear_fault(self) -> None:
        """Leave FAULT; programs run again from the next scan (their state is kept)."""
        self.state = RUN
        self.fault_reason = None

    @property
    def faulted(self) -> bool:
        return self.state == FAULT


__all__ = ["RUN", "FAULT", "SKIP", "CATCH_UP", "OVERRUN_POLICIES", "Watchdog", "Task"]
