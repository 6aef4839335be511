"""The session's parameters: one frozen record of its checked configuration.

:func:`~plc_runtime.programs.autotune.config.make_autotune_session` builds it from the
``autotune_session`` entry (every key declared in ``config.py``); the session and its
steps only read it. What an operator may change during the run (the set point) and what
the drivers resolve at start (``true_model: auto``) live in the session, not here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from function_blocks.sequencer import Design

OUR_EXPERIMENT_ONLY = ("design", "gamma", "noise_min", "ramp_time", "ramp_hit_samples", "x",
                       "auto_max_switches", "auto_time_limit", "first_level", "chirp_at")
"""Keys of the ``autotune`` section the classic baseline does not take (it keeps its own
noise phase, filter and relay: the existing tuner as it is)."""

RELAUTO_ONLY = ("auto_max_switches", "auto_time_limit")
"""Keys of the ``autotune`` section only RelAuto takes."""


@dataclass(frozen=True)
class SessionParams:
    """The checked ``autotune_session`` parameters (docs/CONFIGURATION.md)."""

    pv: str
    cv: str
    setpoint: float
    pid: dict[str, float]                 # the current ("old") parameters, u_min/u_max
    autotune: dict[str, Any]              # the experiment's block inputs (None: default)
    validation: dict[str, float]          # step, load, window, settle
    load: str | None = None               # the plant's load input (validation's load step)
    sensor_fault: str | None = None       # the I/O layer's sensor-fault flag
    confirm: str | None = None            # the operator's confirmation (apply: confirm)
    apply: str = "auto"
    confirm_timeout: float = 600.0
    start: str = "auto"
    tuning: str = "pi"
    tuning_threshold_ms: float = 2.0
    classic: bool = True
    classic_rule: str = "amigo"
    true_model: Any = "auto"              # [num, den, delay], "auto" or None
    true_model_where: str = "true_model"  # its configuration key, for an error
    identify_timeout: float = 600.0
    blocks: str = "python"                # python | st
    units: dict[str, str] = field(default_factory=lambda: {"t": "s"})
    out_dir: Path | None = None           # runtime.out: the report's directory
    log_name: str | None = None           # the CAN-frame log's file name (None: none)
    log_bus: bool | dict[str, Any] = False
    interval: float | None = None         # the task's period: the CAN log's time grid
    sim_time: bool = True                 # simulated time (the log's frames stamped so)
    realtime: bool = False                # real time: the keep-up watch runs
    speedup: float = 1.0

    @cached_property
    def design_auto(self) -> bool:
        """The experiment is RelAuto (checkpoints to the worker while it runs)."""
        return Design.parse(str(self.autotune.get("design", "Rel2Ch2"))).auto

    @property
    def settle_s(self) -> float:
        return float(self.validation["settle"])

    @property
    def validation_s(self) -> float:
        """Task time one validation takes: set-point test, return, load test."""
        v = self.validation
        return float((3 if v["load"] else 1) * v["window"])


def true_model_of(drivers: Any, pv: str, where: str) -> Any:
    """The true model of the process that feeds ``pv`` from the first driver that knows it
    (a simulated plant), else None; ConfigError at ``where`` when a driver fails to say."""
    from plc_runtime.config.schema import fail

    for driver in drivers:
        try:
            model = driver.process_model(pv)
        except Exception as exc:
            raise fail(where, f"cannot derive the true model from the plant: {exc}") from None
        if model is not None:
            return model
    return None


def pid_class(blocks: str) -> Any:
    """The PID block: Python, or compiled from function_blocks/st/sources/pid.st."""
    if blocks == "st":
        from function_blocks.st.blocks import st_block

        return st_block("PID")
    from function_blocks.pid import PID

    return PID


def autotuner_class(blocks: str) -> Any:
    """The experiment sequencer: Python, or compiled from autotuner.st (same interface)."""
    if blocks == "st":
        from function_blocks.st.blocks import st_autotuner_class

        return st_autotuner_class()
    from function_blocks.sequencer import Autotuner

    return Autotuner


__all__ = ["OUR_EXPERIMENT_ONLY", "RELAUTO_ONLY", "SessionParams", "pid_class", "autotuner_class",
           "true_model_of"]
