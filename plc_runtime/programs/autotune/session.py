"""The autotune commissioning session (``autotune_session``): the product's main job.

The session walks its plan (steps.py) scan by scan. Each step is a small method here or an
object of its own (the experiment: experiment_step.py; identification and application:
apply_step.py) that returns a :data:`~plc_runtime.programs.autotune.steps.Transition`;
:meth:`AutotuneSession._go` makes it, the only place where the step changes. Each change
is one console line (``t=  1500.2 s  autotune new``) through the module's logger, marked
``progress.CONSOLE`` (``softplc run`` shows those on stdout).

Safe reactions: an experiment that aborts (bounds, timeout, sensor fault, operator)
returns the PID bumplessly to AUTO with the previous parameters and the session goes on to
report the abort; a worker error, an implausible suggestion or a malformed worker result
keeps the previous parameters; a sensor fault during a validation (or one of 10 s while
settling) ends the session. Nothing of this raises in the scan; if the task faults anyway
(watchdog, a bug), the session ends the run with the outputs safe and writes its report.
"""

from __future__ import annotations

import logging
from typing import Any

from function_blocks.pid import AUTO
from plc_runtime.core.diagnostics import io_lost_reason
from plc_runtime.core.program import Program, ScanContext
from plc_runtime.programs.autotune import apply_step
from plc_runtime.programs.autotune.experiment_step import ExperimentStep, open_recorder
from plc_runtime.programs.autotune.faceplate import SessionFaceplate
from plc_runtime.programs.autotune.handoff import experiment_job, submit
from plc_runtime.programs.autotune.params import SessionParams, pid_class, true_model_of
from plc_runtime.programs.autotune.report import SessionRecord, session_result, write_report
from plc_runtime.programs.autotune.steps import EndEarly, Next, Plan, Step, Transition
from plc_runtime.programs.autotune.validation import SettleFault, Validation
from plc_runtime.programs.progress import CONSOLE, SessionConsole
from plc_runtime.programs.relauto import CheckpointWatch

log = logging.getLogger(__name__)


def _finding(name: str) -> Any:
    return property(lambda self: getattr(self.record, name),
                    doc=f"``record.{name}`` (report.SessionRecord)")


class AutotuneSession(Program):
    """Commission a loop: validate, autotune, identify, apply, validate, compare."""

    name = "autotune_session"
    uses_handoff = True

    def __init__(self, params: SessionParams) -> None:
        self.params = params
        self.pid = pid_class(params.blocks)(**params.pid)
        self.old_params = dict(params.pid)  # the parameters in force at start (first scan)
        self.r0 = params.setpoint           # the operator may change it (faceplate SP)
        self.true_model = params.true_model  # "auto": resolved in bind_drivers
        self.plan = Plan(operator_start=params.start == "operator", classic=params.classic)
        self.t_state = 0.0
        self.record = SessionRecord()
        self.step: ExperimentStep | None = None    # the AUTOTUNE step's experiment
        self.watch: CheckpointWatch | None = None  # RelAuto: the checkpoints' answers
        self.validation: Validation | None = None
        self.apply = apply_step.ApplySteps(params, self.record)  # IDENTIFY, CONFIRM
        self.faceplate = SessionFaceplate(self)
        self.recorder: Any = None   # the CAN-frame recorder, started in open()
        self.console: SessionConsole | None = None  # console lines, status line (open())
        self._now = 0.0
        self._first = True
        self.settle_fault = SettleFault()

    # --- what others read ----------------------------------------------------------------
    @property
    def state(self) -> Step:
        return self.plan.step

    @property
    def pv(self) -> str:
        return self.params.pv

    @property
    def log_name(self) -> str | None:
        return self.params.log_name

    @property
    def tuner(self) -> Any:
        """The running experiment's block (None outside AUTOTUNE)."""
        return self.step.tuner if self.step is not None else None

    # the findings (report.SessionRecord), as session_report and the tests read them
    validations = _finding("validations")
    experiments = _finding("experiments")
    results = _finding("results")
    answer = _finding("answer")
    notes = _finding("notes")
    relauto = _finding("relauto")

    @property
    def y_now(self) -> float:
        return self.faceplate.y_now

    # --- start ---------------------------------------------------------------------------
    def open(self) -> None:
        """Start the CAN-frame recorder before the first scan; the progress line and, in
        real time, the keep-up watch."""
        p = self.params
        self.console = SessionConsole(log, p.units, p.interval, p.speedup, p.realtime)
        try:
            self.recorder = open_recorder(p, lambda: self._now)
        except Exception as exc:  # the CSV log is still written: degrade, say so
            self.recorder = None
            self.record.note(f"CAN-frame recording unavailable: {type(exc).__name__}: {exc}")
            log.warning("autotune session: %s", self.notes[-1])

    def bind_drivers(self, drivers: Any) -> None:
        """``true_model: auto``: the true model of the process that feeds ``pv``, from the
        driver that knows it (a simulated plant), else None."""
        if isinstance(self.true_model, str) and self.true_model == "auto":
            self.true_model = true_model_of(drivers, self.params.pv,
                                            self.params.true_model_where)

    # --- transitions: the only place where the step changes ------------------------------
    def _say(self, line: str) -> None:
        """One console line (the status line cleared first)."""
        if self.console is not None:
            self.console.say(line)
        else:
            log.info(line, extra=CONSOLE)

    def _go(self, ctx: ScanContext, transition: Transition) -> None:
        if isinstance(transition, Next):
            if transition.skip is not None:
                self.plan.skip(transition.skip)
            self._next(ctx, transition.note)
        elif isinstance(transition, EndEarly):
            if transition.note:
                self.record.note(transition.note)
            self._end_early(ctx, transition.reason)

    def _next(self, ctx: ScanContext, note: str = "") -> None:
        state, label = self.plan.advance()
        self.t_state = ctx.now
        self.apply.edge.reset()
        self.faceplate.requests.clear()  # an operator request belongs to its step
        self.faceplate.changed()
        line = f"t={ctx.now:8.1f} s  {state.lower()} {label}".rstrip()
        self._say(f"{line}  ({note})" if note else line)
        if state == Step.VALIDATE:
            self.validation = Validation.of(label, self.r0, self.params.validation, self.pid)
            self.record.validations[label] = self.validation

    def _end_early(self, ctx: ScanContext, note: str) -> None:
        """A failure ends the session early with the parameters that were in force; a
        sensor fault names the I/O loss behind it, if a driver reported one."""
        lost = io_lost_reason(ctx) if "sensor fault" in note else ""
        note = f"{note} ({lost})" if lost else note
        self.record.abnormal_ends.append(note)
        self.plan.end_early()
        self._next(ctx, note)

    # --- the scan ------------------------------------------------------------------------
    def run(self, ctx: ScanContext) -> None:
        p = self.params
        self._now = ctx.now
        image = ctx.image
        y = image[p.pv]
        fault = bool(image[p.sensor_fault]) if p.sensor_fault else False
        if not fault:
            self.settle_fault.clear()
        if self._first:
            self._first_scan(ctx, y)
        state, label = self.plan[0]
        validation = self.validation
        r, load, state = self._references(ctx, state, label, y, fault)
        if state == Step.AUTOTUNE:
            self._autotune_scan(ctx, y, fault, label)
        else:
            self.pid(ctx.dt, r=r, y=y, sensor_fault=fault)
        image[p.cv] = self.pid.u
        self.faceplate.view(y, r, ctx.now)
        if p.load:
            image[p.load] = load
        if state == Step.VALIDATE and self.plan.step == Step.VALIDATE and validation is not None:
            validation.record(ctx.now, ctx.dt, r, y, self.pid.u, load, fault)
        else:
            self._go(ctx, self._end_of_scan(ctx, state, label, fault))
        self._watch(ctx, y)
        if state == Step.FINISH:
            self._finish(ctx)

    def _first_scan(self, ctx: ScanContext, y: float) -> None:
        """Start bumplessly from the output's value; the parameters in force at start (a
        warm restart's retained tuning) are the "old" ones."""
        self._first = False
        self.old_params.update({k: float(getattr(self.pid, k)) for k in ("K", "Ti", "Td", "b")})
        self.pid(ctx.dt, mode_req="MANUAL", u_man=ctx.image[self.params.cv], r=self.r0, y=y)
        self.pid.mode_req = AUTO
        self._say(f"t={ctx.now:8.1f} s  settle initial (PI K={self.pid.K:g}, "
                  f"Ti={self.pid.Ti:g})")

    def _references(self, ctx: ScanContext, state: Step, label: str, y: float,
                    fault: bool) -> tuple[float, float, Step]:
        """The setpoint and load of this scan (a validation's schedule, else r0 and 0), and
        the step: a validation that ends moves on, one hit by a sensor fault ends the
        session (FINISH)."""
        validation = self.validation
        if state != Step.VALIDATE or validation is None:
            return self.r0, 0.0, state
        r, load, finished = validation.references(ctx.now)
        if finished:
            self._next(ctx, validation.note())
        elif fault:
            validation.record(ctx.now, ctx.dt, r, y, self.pid.u, load, fault=True)
            self._go(ctx, EndEarly("sensor fault during validation",
                                   f"validation {label}: sensor fault at t={ctx.now:.1f} s; "
                                   "validation not reported, session ended"))
            state = Step.FINISH
        return r, load, state

    def _end_of_scan(self, ctx: ScanContext, state: Step, label: str,
                     fault: bool) -> Transition:
        """The transition a step makes at the end of its scan."""
        p, in_step_s, requests = self.params, ctx.now - self.t_state, self.faceplate.requests
        if state == Step.SETTLE and fault:
            return self.settle_fault.check(ctx.now, label)
        if state == Step.SETTLE:
            return Next() if in_step_s >= p.settle_s else None
        if state == Step.WAIT and requests.take("start"):
            return Next("started by the operator")
        if state == Step.IDENTIFY:
            return self.apply.identify(in_step_s)
        if state == Step.CONFIRM:
            level = bool(ctx.image[p.confirm]) if p.confirm else False
            return self.apply.confirm(label, requests, level, in_step_s, self.pid,
                                      self.old_params, self.recorder)
        return None

    def _autotune_scan(self, ctx: ScanContext, y: float, fault: bool, label: str) -> None:
        """The experiment drives the PID in TUNING; at its end the PID returns bumplessly
        to AUTO with the parameters in force."""
        if self.step is None:
            self.step = ExperimentStep(self.params, label, self.true_model, self.recorder)
            self.watch = self.step.watch if self.step.auto else self.watch
        if self.step.drive(ctx, self.pid, self.r0, y, fault, self._grid_h(ctx),
                           lambda: self.faceplate.requests.take("abort")):
            return
        step, self.step = self.step, None
        self.faceplate.last_phase = step.tuner.phase  # DONE or ABORT
        transition, job = step.end(ctx, self._grid_h(ctx), self.record, self.params, self._say)
        if job is not None:
            self.apply.ticket = submit(ctx.handoff, experiment_job(
                job, self.params.tuning_threshold_ms, self.true_model))
        self._go(ctx, transition)

    def _finish(self, ctx: ScanContext) -> None:
        """The baseline was only a comparison: the proposed parameters stay in force."""
        proposed = self.results.get("new", {}).get("applied")
        if proposed:
            apply_step.set_parameters(self.pid, self.old_params, proposed)
        ctx.request_stop("autotune session finished")

    def _grid_h(self, ctx: ScanContext) -> float:
        return self.params.interval if self.params.interval else ctx.dt

    def retained_blocks(self) -> dict[str, Any]:
        """RETAIN: the PID (its tuning, mode, integrator); not while the classic baseline's
        parameters are on trial, so a restart resumes with the proposed tuning."""
        return {} if self.plan.label == "classic" else {"pid": self.pid}

    def _watch(self, ctx: ScanContext, y: float) -> None:
        """The status line and, in real time, the keep-up warning (see progress.py)."""
        if self.console is not None:
            state, label = self.plan[0]
            length = {Step.SETTLE: self.params.settle_s, Step.VALIDATE: self.params.validation_s}
            self.console.scan(ctx.now, ctx.dt, f"{state.lower()} {label}".strip(),
                              self.plan.remaining(ctx.now - self.t_state, length), y, self.pid.u)

    # --- the end ---------------------------------------------------------------------------
    def on_fault(self, ctx: ScanContext) -> None:
        """The task faulted (an exception, a watchdog trip): its programs no longer run, so
        the session cannot go on; end the run (outputs stay safe, the report is written)."""
        self.record.note(f"task fault at t={ctx.now:.1f} s: outputs driven to safe values; "
                         "session ended")
        self.record.abnormal_ends.append("task fault")
        stop = getattr(ctx, "request_stop", None)
        if stop is not None:
            stop("autotune session ended by a task fault")

    def report(self) -> dict[str, Any]:
        """result.json's content: the worker's result plus validation and baseline."""
        state, label = self.plan[0]
        return session_result(self.record, state=state, label=label, last_now=self._now,
                              keepup=self.console.keepup if self.console else None,
                              previous=self.old_params,
                              true_model=self.true_model, units=self.params.units)

    def close(self) -> None:
        """After the scan loop: the CAN log's trailer, then the report (report.py)."""
        write_report(self, self.params.out_dir, log)

    # --- the Faceplate contract (plc_runtime.io.hmi.faceplate), by the faceplate ---------
    def faceplate_bindings(self) -> dict[str, str]:
        return self.faceplate.bindings()

    def set_faceplate_limits(self, limits: dict[str, tuple[float, float]]) -> str | None:
        return self.faceplate.set_limits(limits)

    def faceplate_spec(self) -> list[Any]:
        return self.faceplate.spec()

    def faceplate_state(self) -> dict[str, Any]:
        return self.faceplate.state()

    def faceplate_info(self) -> tuple[int, dict[str, Any]]:
        return self.faceplate.info()

    def faceplate_command(self, name: str, value: Any) -> str | None:
        return self.faceplate.command(name, value)


__all__ = ["AutotuneSession"]
