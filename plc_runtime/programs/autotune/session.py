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

from function_blocks.pid import AUTO, TUNING
from plc_runtime.core.diagnostics import io_lost_reason
from plc_runtime.core.program import Program, ScanContext
from plc_runtime.programs.autotune import apply_step
from plc_runtime.programs.autotune.experiment_step import ExperimentStep, open_recorder
from plc_runtime.programs.autotune.faceplate import SessionFaceplate
from plc_runtime.programs.autotune.handoff import experiment_job, submit
from plc_runtime.programs.autotune.params import SessionParams, pid_class, true_model_of
from plc_runtime.programs.autotune.report import SessionRecord, session_result
from plc_runtime.programs.autotune.steps import EndEarly, Next, Plan, Step, Transition
from plc_runtime.programs.autotune.validation import Validation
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
    SETTLE_FAULT_S = 10.0
    """A sensor fault that lasts this long in a settle step ends the session: what follows
    (validation, experiment) would run on held values."""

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
        self.ticket: Any = None                    # the identification job's
        self.edge = apply_step.RisingEdge()        # the confirm variable's
        self.faceplate = SessionFaceplate(self)
        self.recorder: Any = None   # the CAN-frame recorder, started in open()
        self.console: SessionConsole | None = None  # console lines, status line (open())
        self._now = 0.0
        self._first = True
        self._fault_since: float | None = None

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
        self.edge.reset()
        self.faceplate.requests.clear()  # an operator request belongs to its step
        self.faceplate.changed()
        line = f"t={ctx.now:8.1f} s  {state.lower()} {label}".rstrip()
        self._say(f"{line}  ({note})" if note else line)
        if state == Step.VALIDATE:
            v = self.params.validation
            self.validation = Validation(label, self.r0, v["step"], v["load"], v["window"])
            self.validation.params = {k: float(getattr(self.pid, k)) for k in ("K", "Ti", "Td")}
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
            self._fault_since = None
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
        if state == Step.SETTLE:
            return self._settle_step(ctx, label, fault)
        if state == Step.WAIT and self.faceplate.requests.take("start"):
            return Next("started by the operator")
        if state == Step.IDENTIFY:
            return self._identify_step(ctx)
        if state == Step.CONFIRM:
            return self._confirm_step(ctx, label)
        return None

    def _settle_step(self, ctx: ScanContext, label: str, fault: bool) -> Transition:
        if not fault:
            return Next() if ctx.now - self.t_state >= self.params.settle_s else None
        if self._fault_since is None:
            self._fault_since = ctx.now
        if ctx.now - self._fault_since >= self.SETTLE_FAULT_S:
            return EndEarly("sensor fault", f"sensor fault since t={self._fault_since:.1f} s "
                                            f"while settling ({label}); session ended with "
                                            "the parameters in force")
        return None

    def _autotune_scan(self, ctx: ScanContext, y: float, fault: bool, label: str) -> None:
        """The experiment drives the PID in TUNING; at its end the PID returns bumplessly
        to AUTO with the parameters in force."""
        if self.step is None:
            self.step = ExperimentStep(self.params, label, self.true_model, self.recorder)
            self.watch = self.step.watch if self.step.auto else self.watch
        running = self.step.scan(ctx, y, fault, self.pid.u,
                                 lambda: self.faceplate.requests.take("abort"), self._grid_h(ctx))
        if running:
            self.pid(ctx.dt, mode_req=TUNING, u_track=self.step.tuner.u, r=self.r0, y=y,
                     sensor_fault=fault)
            return
        self.pid(ctx.dt, mode_req=AUTO, r=self.r0, y=y, sensor_fault=fault)
        step, self.step = self.step, None
        self.faceplate.last_phase = step.tuner.phase  # DONE or ABORT
        transition, job = step.end(ctx, self._grid_h(ctx), self.record, self.params, self._say)
        if job is not None:
            self.ticket = submit(ctx.handoff, experiment_job(
                job, self.params.tuning_threshold_ms, self.true_model))
        self._go(ctx, transition)

    def _identify_step(self, ctx: ScanContext) -> Transition:
        out = apply_step.identify_outcome(self.ticket, ctx.now - self.t_state,
                                          self.params.identify_timeout)
        if not isinstance(out, apply_step.Identified):
            return out
        self.record.answer = out.answer
        self.record.results["new"] = out.result
        return Next(f"best model {out.answer.best}")

    def _confirm_step(self, ctx: ScanContext, label: str) -> Transition:
        p = self.params
        level = bool(ctx.image[p.confirm]) if p.confirm else False
        out = apply_step.confirm_outcome(label, p, self.record, self.faceplate.requests,
                                         self.edge, level, ctx.now - self.t_state)
        if not isinstance(out, dict):
            return out
        self.record.results.setdefault(label, {})["applied"] = out
        if label != "classic" and self.recorder is not None:
            self.recorder.tuning_result({"b": 1.0, **out})
        self._set_params(out)
        return Next(apply_step.applied_text(out))

    def _finish(self, ctx: ScanContext) -> None:
        """The baseline was only a comparison: the proposed parameters stay in force."""
        proposed = self.results.get("new", {}).get("applied")
        if proposed:
            self._set_params(proposed)
        ctx.request_stop("autotune session finished")

    def _set_params(self, params: dict[str, float]) -> None:
        """Parameter change through the PID's inputs: the block makes it bumpless."""
        for key in ("K", "Ti", "Td", "b"):
            setattr(self.pid, key, params.get(key, self.old_params.get(key, 0.0 if key == "Td"
                                                                          else 1.0)))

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
        if self.recorder is not None:
            try:
                self.recorder.stop()  # writes the log's trailer
            except Exception:
                log.exception("autotune session: closing the CAN-frame log failed")
        if self.params.out_dir is None:
            from plc_runtime.programs.session_report import summary_text

            log.info("%s", summary_text(self.report()), extra=CONSOLE)
            return
        try:
            from plc_runtime.programs.session_report import write_session_report

            write_session_report(self, self.params.out_dir)
        except Exception:  # a report problem must not hide the run's outcome
            log.exception("autotune session: writing the report failed")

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
