"""What a task runs: programs (networks of function-block instances) and I/O drivers.

A program reads and writes the process image through the ScanContext it gets each
scan; it never sleeps, reads a clock or does I/O itself.  A driver binds image
variables to the outside world (a simulated plant, CAN, ...).

``Program`` and ``IODriver`` are abstract base classes: a program must implement ``run``,
a driver ``latch_inputs`` and ``publish_outputs``; the other hooks have do-nothing
defaults.  ``Handoff`` (in ``plc_runtime.core.handoff``) and ``Clock`` (in
``plc_runtime.core.clock``) are the protocols of the executor's other collaborators.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from plc_runtime.core.image import ProcessImage

__all__ = ["IODriver", "Program", "ScanContext"]


@dataclass
class ScanContext:
    """Everything a program may use in one scan.

    ``dt``: seconds since the previous scan of this task (the real one after an
    overrun); ``now``: task time in seconds since start (virtual in simulated
    time); ``cycle``: scan counter; ``handoff``: the non-blocking job hand-off
    (a ``plc_runtime.core.handoff.Handoff``, or None); ``events``: messages a program
    wants logged in housekeeping.
    """

    image: ProcessImage
    dt: float
    now: float
    cycle: int
    task: str
    handoff: Any = None
    events: list[str] = field(default_factory=list)

    def request_stop(self, reason: str = "stop requested by a program") -> None:
        """Ask for the end of the run after this scan; the executor's context
        (``RuntimeScanContext``) does it, outside an executor it does nothing."""


class Program(ABC):
    """A program: implement ``run``. ``name`` identifies it in diagnostics.

    ``uses_handoff = True`` asks the executor to start the hand-off's worker before the
    first scan (never inside one).  ``bind_drivers`` is called once the configuration's
    drivers are built (they are built after the programs), for what a program needs to
    know of its I/O (e.g. the simulated plant's true model: ``IODriver.process_model``).
    """

    name: str = "program"
    uses_handoff: bool = False

    def bind_drivers(self, drivers: Sequence[IODriver]) -> None:  # noqa: B027 - optional hook
        """Learn what the drivers expose, at build time (may raise ConfigError)."""

    @abstractmethod
    def run(self, ctx: ScanContext) -> None:
        """One scan: read inputs from ``ctx.image``, compute, write outputs to it."""

    def open(self) -> None:  # noqa: B027 - an optional hook, empty on purpose
        """Start resources before the first scan (after the drivers opened): a program
        must not start a thread or process inside a scan."""

    def on_fault(self, ctx: ScanContext) -> None:  # noqa: B027 - optional hook
        """Called when the task faults (watchdog or exception); default does nothing."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources at the end of a run."""


class IODriver(ABC):
    """An I/O driver bound to image variables: implement ``latch_inputs`` and
    ``publish_outputs``.

    Order in each scan: ``latch_inputs`` (before the programs), ``publish_outputs``
    (after them), ``housekeeping`` (after publishing, off the critical part).
    A driver never raises into the scan for bad data from the outside: it counts the
    problem in ``diagnostics()`` and applies its documented policy (hold last value
    and flag a sensor fault).
    """

    name: str = "io"

    def open(self) -> None:  # noqa: B027 - optional hook
        """Connect / start; called once before the first scan."""

    @abstractmethod
    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        """Copy the newest input values into the image."""

    @abstractmethod
    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        """Send the image's output values."""

    def housekeeping(self, image: ProcessImage, now: float) -> None:  # noqa: B027
        """Non-critical per-scan work (logging, reconnects)."""

    def run_ended(self, reason: str, now: float) -> None:  # noqa: B027 - optional hook
        """The run is over (how, and the task time ``now``): called once after the last
        scan's safe outputs were published, before ``close``."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Disconnect / stop; called once after the last scan."""

    def diagnostics(self) -> dict[str, Any]:
        """Counters for the run report (frames, errors, stale inputs...)."""
        return {}

    def process_model(self, var: str) -> list[Any] | None:
        """The model [num, den, delay] of the process whose output this driver writes into
        image variable ``var``, where the driver knows it (a simulated plant: its true
        model, linearised at the operating point); None otherwise."""
        return None
