"""The autotune commissioning session: the product's main job, as one program type.

Registered type ``autotune_session`` (parameters; ``var`` = a declared image variable)::

    pv: var            measured process value (REAL)
    cv: var            controller output to the plant (REAL)
    load: var          optional: load disturbance input of the plant (for validation)
    sensor_fault: var  optional BOOL: the I/O layer's sensor-fault flag
    confirm: var       optional BOOL: operator confirmation when apply is 'confirm'
    setpoint: number   the operating point r0
    pid: {K, Ti, Td: 0, b: 1, u_min, u_max}        the current ("old") parameters
    autotune: {design: Rel2Ch2, relay_amplitude: 1, gamma: 2, noise_samples: 100,
               hysteresis_factor: 3, y_min, y_max, timeout, direction: direct,
               noise_min: 30, ramp_time, ramp_hit_samples, x: 0.01, min_hysteresis: 0,
               auto_max_switches: 6, auto_time_limit}      (auto_*: RelAuto only)
    apply: auto | confirm       apply the suggested tuning at once, or on operator
                                confirmation (a rising edge of the confirm var, or the
                                faceplate's accept, while the suggestion waits) within
                                confirm_timeout s
    start: auto | operator      start the experiment by itself, or wait (PID in AUTO) for
                                the operator's start on the faceplate (docs/HMI.md)
    tuning: pi | pid            which suggestion to apply (the paper applies AMIGO PI)
    tuning_threshold_ms: 2.0    the tuning is certain when the suggested PI's worst M_s
                                over the model's uncertainty set is at most this
                                (result.json certainty.tuning; RelAuto stops on it)
    classic: true               also run the classic relay autotuner as the baseline
    classic_rule: amigo | zn    its tuning rule from the ultimate point (amigo needs K_p;
                                without it the block's Ziegler-Nichols result is used)
    validation: {step: Δr, load: value, window: s, settle: s}
    units: {pv: m, cv: V, load: m3/s}   units of the variables for the report (default "1")
    true_model: [num, den, delay] | auto    the true process for the ν-gap (auto: from the
                                            sim_plant driver's plant, linearised)
    identify_timeout: 600       s of task time to wait for the worker's result; then the
                                previous parameters stay (the worker may be down)
    blocks: python | st         the PID and Autotuner blocks: Python (function_blocks) or
                                the compiled Structured Text sources (docs/ST.md); same
                                behaviour, scan by scan
    log: experiment.blf         the experiment recorded as CAN frames (configs/softplc.dbc)
                                with python-can's logger for the extension, in a child
                                process (off the scan); in runtime.out; null: none;
                                {file: experiment.blf, bus: true} also publishes the
                                frames on the can_io driver's bus (or bus: {mapping});
                                in simulated time the frames carry simulated timestamps

The session, each step a state of the program (times are task time)::

    SETTLE → VALIDATE old → SETTLE → AUTOTUNE (sequencer drives the PID in TUNING)
    → IDENTIFY (PID back in AUTO with the old parameters; the experiment goes to the
      worker process through the non-blocking hand-off) → APPLY (bumpless parameter
      change) → SETTLE → VALIDATE new → SETTLE → CLASSIC (baseline relay autotuner) → APPLY
    → SETTLE → VALIDATE classic → FINISH (the proposed parameters are put back in force;
      stop request; the report is written at close)

RelAuto (``design: RelAuto``): during AUTOTUNE, every checkpoint of the block (a
complete RelK record) goes to the worker through the hand-off (relauto.py); the scan only
polls the ticket, and a checkpoint reached while the previous one is still with the worker
is skipped (counted). The first answer whose ``certainty.tuning.certain`` is TRUE (the
suggested PI's worst M_s over the model's uncertainty set <= ``tuning_threshold_ms``)
stops the experiment in the scan it arrives, and that answer *is* the
identification: IDENTIFY is skipped, its tuning is applied (CONFIRM) as for any design.
Without a certain answer the block's ``auto_time_limit`` / ``auto_max_switches`` (or
``timeout``: abort) ends the experiment; answers still out are abandoned and the whole
record goes to the worker as for the fixed designs (IDENTIFY, ``identify_timeout``). A
worker that never answers therefore costs the time limit, never a scan; result.json's
``relauto`` says how it stopped, at which checkpoint, with which bound, and lists every
answer. In simulated time an answer arrives ``runtime.handoff_latency`` s of virtual time
after its checkpoint (reproducible); in real time when the worker is done.

Validation: a setpoint step of ``step`` for ``window`` s (IAE setpoint), back to the
setpoint for ``window`` s (the recovery, not scored), then a load step of ``load`` for
``window`` s (IAE load; no load test when ``load`` is 0). IAE = ∫|r − y| dt. A sensor
fault during a validation (or one of 10 s while settling) ends the session: no IAE is
reported on held values (``status: faulted``), and a run that ends before the session
does is marked ``incomplete`` with a note.

Safe reactions: an experiment that aborts (bounds, timeout, sensor fault, operator)
returns the PID bumplessly to AUTO with the previous parameters and the session goes
on to report the abort; a worker error or an implausible suggestion (non-finite or
non-positive K, Ti) or a malformed worker result keeps the previous parameters. Nothing
of this raises in the scan; if the task faults anyway (watchdog, a bug), the session ends
the run with the outputs safe and writes its report.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

from function_blocks.classic_relay import ClassicRelayAutotuner
from function_blocks.pid import AUTO, PID, TUNING
from function_blocks.relay_experiment import RelayExperiment
from function_blocks.sequencer import NOISE_MIN_DEFAULT, RAMP_HIT_DEFAULT, Autotuner, Design
from identification.result import IdentifyResult, ResultError
from plc_runtime.config.schema import (
    REQUIRED,
    Key,
    Section,
    check_keys,
    declare,
    fail,
    get_bool,
    get_dict,
    get_float,
    get_str,
    get_var,
    key_path,
)
from plc_runtime.core.diagnostics import io_lost_reason
from plc_runtime.core.program import Program, ScanContext
from plc_runtime.programs.relauto import MODEL_KINDS, CheckpointWatch
from plc_runtime.programs.session_faceplate import WAIT, SessionFaceplate
from plc_runtime.programs.session_report import json_safe

log = logging.getLogger(__name__)

SETTLE, VALIDATE, AUTOTUNE, IDENTIFY, CONFIRM, FINISH = (
    "SETTLE", "VALIDATE", "AUTOTUNE", "IDENTIFY", "CONFIRM", "FINISH")


def identify_job(payload: dict[str, Any]) -> dict[str, Any]:
    """The worker-side job (runs in the hand-off's process): identification of one experiment."""
    from identification.worker import run_job

    return run_job(payload)


class Validation:
    """One validation window: a setpoint test, then (when ``load`` is not 0) a load test.

    Three parts of ``window`` s each: the setpoint step ``r0 + step`` (IAE setpoint), the
    return to ``r0`` (not scored: the loop recovers from the step), the load step ``load``
    at ``r0`` (IAE load). The two tests are apart in time, so neither IAE holds the other's
    response; with ``load == 0`` there is no load test and no load result.

    A validation is reported only on good data: a sensor fault during it marks it
    ``faulted`` and one that did not run to its end ``incomplete``; either way its IAE is
    None (null in result.json), never a number computed from held or missing values.
    """

    def __init__(self, label: str, r0: float, step: float, load: float, window: float) -> None:
        self.label, self.r0, self.step, self.load, self.window = label, r0, step, load, window
        self.t0: float | None = None
        self.iae_step = 0.0
        self.iae_load = 0.0
        self.trace: dict[str, list[float]] = {"t": [], "r": [], "y": [], "u": [], "load": []}
        self.params: dict[str, float] = {}
        self.finished = False
        self.fault_scans = 0
        self.fault_at: float | None = None

    @property
    def duration(self) -> float:
        """Task time the validation takes: setpoint test, return, and the load test."""
        return (3 if self.load else 1) * self.window

    def references(self, now: float) -> tuple[float, float, bool]:
        """(setpoint, load, finished) for this scan."""
        if self.t0 is None:
            self.t0 = now
        tau = now - self.t0
        if tau < self.window:
            return self.r0 + self.step, 0.0, False
        if self.load and tau < 2 * self.window:
            return self.r0, 0.0, False  # return to r0: the step's recovery, not scored
        if self.load and tau < 3 * self.window:
            return self.r0, self.load, False
        self.finished = True
        return self.r0, 0.0, True

    def record(self, now: float, dt: float, r: float, y: float, u: float, load: float,
               fault: bool = False) -> None:
        if fault or not math.isfinite(y):
            self.fault_scans += 1
            if self.fault_at is None:
                self.fault_at = now
        assert self.t0 is not None  # references() of this scan started the window
        err = abs(r - y) * dt if math.isfinite(y) else 0.0
        tau = now - self.t0
        if tau < self.window:
            self.iae_step += err
        elif tau >= 2 * self.window:
            self.iae_load += err
        for key, value in (("t", now), ("r", r), ("y", y), ("u", u), ("load", load)):
            self.trace[key].append(value)

    @property
    def status(self) -> str:
        if self.fault_scans:
            return "faulted"
        return "complete" if self.finished else "incomplete"

    def summary(self, true_model: Any = None) -> dict[str, Any]:
        """IAE of each test, setpoint overshoot (fraction of the step), the predicted maximum
        sensitivity M_s of the parameters on the true process when it is known; status."""
        status = self.status
        ok = status == "complete"
        out: dict[str, Any] = {
            "status": status,
            "iae_setpoint": self.iae_step if ok else None,
            "iae_load": (self.iae_load if self.load else None) if ok else None,
            "iae_total": (self.iae_step + self.iae_load) if ok else None,
            "window_s": self.window, "load": self.load, "parameters": self.params}
        if status == "faulted":
            out["reason"] = (f"sensor fault in {self.fault_scans} scan(s) from t="
                             f"{self.fault_at:.1f} s: the data are held values, not reported")
        elif status == "incomplete":
            done = (self.trace["t"][-1] - self.t0
                    if self.trace["t"] and self.t0 is not None else 0.0)
            out["reason"] = (f"ended after {done:.1f} of {self.duration:g} s: "
                             "not reported")
        t, y = self.trace["t"], self.trace["y"]
        if ok and self.step and t and self.t0 is not None:
            half = [yy for tt, yy in zip(t, y, strict=True) if tt - self.t0 < self.window]
            peak = max(half) if self.step > 0 else min(half)
            out["overshoot"] = max(0.0, (peak - self.r0 - self.step) / self.step)
        if true_model is not None and self.params:
            from identification.models import Model
            from identification.tuning import sensitivity_peak

            num, den, delay = true_model
            m = Model(tuple(num), tuple(den), float(delay))
            p = self.params
            out["ms_true_model"] = float(sensitivity_peak(m, p["K"], p["Ti"], p.get("Td", 0.0)))
        return out


class AutotuneSession(SessionFaceplate, Program):
    """Commission a loop: validate, autotune, identify, apply, validate, compare (see module)."""

    name = "autotune_session"
    uses_handoff = True

    def __init__(self, *, pv: str, cv: str, load: str | None, sensor_fault: str | None,
                 confirm: str | None, setpoint: float, pid: dict[str, float],
                 autotune: dict[str, Any], apply: str, confirm_timeout: float, tuning: str,
                 classic: bool, classic_rule: str, validation: dict[str, float],
                 true_model: Any, out_dir: Path | None, log_name: str | None = None,
                 identify_timeout: float = 600.0, interval: float | None = None,
                 tuning_threshold_ms: float = 2.0,
                 log_bus: bool | dict[str, Any] = False, sim_time: bool = False,
                 start: str = "auto",
                 blocks: str = "python") -> None:
        self.log_bus, self.sim_time = log_bus, sim_time   # CAN log: bus publishing, stamps
        self._now = 0.0
        self.pv, self.cv, self.load_var = pv, cv, load
        self.fault_var, self.confirm_var = sensor_fault, confirm
        self.r0 = setpoint
        self.old_params = dict(pid)
        # blocks: "python" (function_blocks) or "st" (the compiled ST sources)
        self.blocks = blocks
        self.pid = _pid_class(blocks)(**pid)
        self.at_params = autotune
        self.apply_mode, self.confirm_timeout, self.tuning = apply, confirm_timeout, tuning
        self.classic_enabled, self.classic_rule = classic, classic_rule
        self.val = validation
        # "auto": the driver of ``pv`` tells it (bind_drivers; None where none knows it)
        self.true_model = true_model
        self.true_model_where = "true_model"  # the configuration key, for its error
        self.out_dir = out_dir
        self.state = SETTLE
        self.t_state = 0.0
        self.start_mode = start
        self.plan = self._plan()
        self.tuner: RelayExperiment | None = None
        self.ticket: Any = None
        self.validation: Validation | None = None
        self.validations: dict[str, Validation] = {}
        self.experiments: dict[str, dict[str, Any]] = {}
        self.results: dict[str, Any] = {}
        self.answer: IdentifyResult | None = None  # the worker's result, typed (results["new"])
        self.notes: list[str] = []
        self._first = True
        self._fault_since: float | None = None
        self._last_now = 0.0
        self._stopped = False
        self.units: dict[str, str] = {}
        self.abnormal_ends: list[str] = []  # why the session ended early (result "end")
        self.progress: Any = None   # the status line (progress.Progress), set in open()
        self.keepup: Any = None     # real time only: skipped-slot watch (progress.KeepUp)
        self.realtime = False
        self.speedup = 1.0
        self.log_name = log_name
        self.identify_timeout = identify_timeout
        self.tuning_threshold_ms = tuning_threshold_ms
        self.interval = interval  # the task's nominal period: the CAN log's time grid
        self._confirm_low: bool | None = None
        self.recorder: Any = None
        self.tap: Any = None
        self.design_auto = Design.parse(str(autotune.get("design", "Rel2Ch2"))).auto
        self.watch: CheckpointWatch | None = None   # RelAuto: the checkpoints' answers
        self.relauto: dict[str, Any] | None = None  # RelAuto: how it stopped (result.json)
        self._init_faceplate()

    def open(self) -> None:
        """Start the CAN-frame recorder (a child process) before the first scan; the
        progress line and, in real time, the keep-up watch."""
        from plc_runtime.programs.progress import KeepUp, Progress

        self.progress = Progress(units=self.units)
        if self.realtime:
            self.keepup = KeepUp(self.interval, self.speedup)
        if self.out_dir is None or not self.log_name:
            return
        from plc_runtime.io.can.recorder import session_recorder

        wall0 = time.time()
        # simulated time: the frames carry the scan's simulated time (from the wall clock
        # at open), so a log of a 120 s experiment spans 120 s and replays at its pace
        clock = (lambda: wall0 + self._now) if self.sim_time else time.time
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.recorder = session_recorder(self.out_dir / self.log_name, bus=self.log_bus,
                                             clock=clock).start()
        except Exception as exc:  # the CSV log is still written: degrade, say so
            self.recorder = None
            self.notes.append(f"CAN-frame recording unavailable: {type(exc).__name__}: {exc}")
            log.warning("autotune session: %s", self.notes[-1])

    # --- the plan: a list of steps the state machine walks through ------------------
    def bind_drivers(self, drivers: Any) -> None:
        """``true_model: auto``: the true model of the process that feeds ``pv``, from the
        driver that knows it (a simulated plant), else None."""
        if not (isinstance(self.true_model, str) and self.true_model == "auto"):
            return
        self.true_model = None
        for driver in drivers:
            try:
                model = driver.process_model(self.pv)
            except Exception as exc:
                raise fail(self.true_model_where,
                           f"cannot derive the true model from the plant: {exc}") from None
            if model is not None:
                self.true_model = model
                return

    def _plan(self) -> list[tuple[str, str]]:
        plan = [(SETTLE, "initial"), (VALIDATE, "old"), (SETTLE, "old"), (AUTOTUNE, "new"),
                (IDENTIFY, "new"), (CONFIRM, "new"), (SETTLE, "new"), (VALIDATE, "new")]
        if self.start_mode == "operator":  # the operator starts the experiment
            plan.insert(3, (WAIT, "new"))
        if self.classic_enabled:
            plan += [(SETTLE, "new"), (AUTOTUNE, "classic"), (CONFIRM, "classic"),
                     (SETTLE, "classic"), (VALIDATE, "classic")]
        return plan + [(FINISH, "")]

    def _next(self, ctx: ScanContext, note: str = "") -> None:
        self.plan.pop(0)
        self.state, label = self.plan[0]
        self.t_state = ctx.now
        self._confirm_low = None  # confirm variable seen FALSE in this step
        self._requests.clear()  # an operator request belongs to the step it was made in
        self._fp_changed()
        msg = f"t={ctx.now:8.1f} s  {self.state.lower()} {label}".rstrip()
        if note:
            msg += f"  ({note})"
        if self.progress is not None:
            self.progress.clear()
        print(msg, flush=True)
        if self.state == VALIDATE:
            self.validation = Validation(label, self.r0, self.val["step"], self.val["load"],
                                         self.val["window"])
            self.validation.params = {k: float(getattr(self.pid, k)) for k in ("K", "Ti", "Td")}
            self.validations[label] = self.validation

    # --- the scan ----------------------------------------------------------------------
    def run(self, ctx: ScanContext) -> None:
        self._now = ctx.now
        image = ctx.image
        y = image[self.pv]
        fault = bool(image[self.fault_var]) if self.fault_var else False
        self._last_now = ctx.now
        if not fault:
            self._fault_since = None
        if self._first:
            self._first_scan(ctx, y)
        state, label = self.plan[0]
        validation = self.validation
        r, load, state = self._references(ctx, state, label, y, fault)
        if state == AUTOTUNE:
            self._autotune_scan(ctx, y, fault, label)
        else:
            self.pid(ctx.dt, r=r, y=y, sensor_fault=fault)
        image[self.cv] = self.pid.u
        self.y_now, self.r_now, self.t_now = y, r, ctx.now  # the faceplate's view
        if self.load_var:
            image[self.load_var] = load
        if state == VALIDATE and self.plan[0][0] == VALIDATE and validation is not None:
            validation.record(ctx.now, ctx.dt, r, y, self.pid.u, load, fault)
        else:
            self._advance(ctx, state, label, fault)
        self._watch(ctx, y)
        if state == FINISH:
            self._finish(ctx)

    def _first_scan(self, ctx: ScanContext, y: float) -> None:
        """Start bumplessly from the output's value; the parameters in force at start (a
        warm restart's retained tuning) are the "old" ones."""
        self._first = False
        self.old_params.update({k: float(getattr(self.pid, k)) for k in ("K", "Ti", "Td", "b")})
        self.pid(ctx.dt, mode_req="MANUAL", u_man=ctx.image[self.cv], r=self.r0, y=y)
        self.pid.mode_req = AUTO
        print(f"t={ctx.now:8.1f} s  settle initial (PI K={self.pid.K:g}, Ti={self.pid.Ti:g})",
              flush=True)

    def _references(self, ctx: ScanContext, state: str, label: str, y: float,
                    fault: bool) -> tuple[float, float, str]:
        """The setpoint and load of this scan (a validation's schedule, else r0 and 0), and
        the step: a validation that ends moves on, one hit by a sensor fault ends the
        session (FINISH)."""
        r, load = self.r0, 0.0
        validation = self.validation
        if state != VALIDATE:
            return r, load, state
        assert validation is not None  # _next() made it on entering VALIDATE
        r, load, finished = validation.references(ctx.now)
        if finished:
            self._next(ctx, self._validation_note(validation))
        elif fault:
            validation.record(ctx.now, ctx.dt, r, y, self.pid.u, load, fault=True)
            self.notes.append(f"validation {label}: sensor fault at t={ctx.now:.1f} s; "
                              "validation not reported, session ended")
            self._skip_to_report(ctx, "sensor fault during validation")
            state = FINISH
        return r, load, state

    def _advance(self, ctx: ScanContext, state: str, label: str, fault: bool) -> None:
        """The transitions a step makes at the end of its scan."""
        if state == SETTLE and fault:
            self._settle_fault(ctx, label)
        elif state == SETTLE and ctx.now - self.t_state >= self.val["settle"]:
            self._next(ctx)
        elif state == WAIT and self._take("start"):
            self._next(ctx, "started by the operator")
        elif state == IDENTIFY:
            self._identify_scan(ctx)
        elif state == CONFIRM:
            self._confirm_scan(ctx, label)

    def _finish(self, ctx: ScanContext) -> None:
        """The baseline was only a comparison: the proposed parameters stay in force."""
        proposed = self.results.get("new", {}).get("applied")
        if proposed:
            self._set_params(proposed)
        self._stopped = True
        ctx.request_stop("autotune session finished")

    def retained_blocks(self) -> dict[str, Any]:
        """RETAIN: the PID (its tuning, mode, integrator); not while the classic baseline's
        parameters are on trial, so a restart resumes with the proposed tuning."""
        return {} if self.plan[0][1] == "classic" else {"pid": self.pid}

    def _watch(self, ctx: ScanContext, y: float) -> None:
        """The progress line and, in real time, the keep-up warning (see progress.py)."""
        if self.keepup is not None:
            warning = self.keepup.scan(ctx.dt)
            if warning:
                if self.progress is not None:
                    self.progress.clear()
                log.warning("autotune session: %s", warning)
        if self.progress is not None:
            state, label = self.plan[0]
            self.progress.update(ctx.now, f"{state.lower()} {label}".strip(),
                                 self._remaining(ctx.now), y, self.pid.u)

    def _remaining(self, now: float) -> float:
        """Task time the known steps still take (an experiment's length is not known in
        advance: counted as 0, so the figure is a lower bound)."""
        total = 0.0
        for k, (state, _) in enumerate(self.plan):
            if state == SETTLE:
                d = self.val["settle"]
            elif state == VALIDATE:
                d = (3 if self.val["load"] else 1) * self.val["window"]
            else:
                d = 0.0
            total += max(0.0, d - (now - self.t_state)) if k == 0 else d
        return total

    def _validation_note(self, v: Validation) -> str:
        s = v.summary()
        text = f"IAE setpoint {s['iae_setpoint']:.4g}"
        if s["iae_load"] is not None:
            text += f", IAE load {s['iae_load']:.4g}"
        return text

    SETTLE_FAULT_S = 10.0
    """A sensor fault that lasts this long in a settle step ends the session: what follows
    (validation, experiment) would run on held values."""

    def _settle_fault(self, ctx: ScanContext, label: str) -> None:
        if self._fault_since is None:
            self._fault_since = ctx.now
        if ctx.now - self._fault_since >= self.SETTLE_FAULT_S:
            self.notes.append(f"sensor fault since t={self._fault_since:.1f} s while settling "
                              f"({label}); session ended with the parameters in force")
            self._skip_to_report(ctx, "sensor fault")

    def _autotune_scan(self, ctx: ScanContext, y: float, fault: bool, label: str) -> None:
        auto = label == "new" and self.design_auto
        self._tuner_scan(ctx, y, fault, label, auto)
        at = self.tuner
        assert at is not None
        if auto and at.active and self.watch is not None:
            self.watch.submit_new(ctx.handoff, at, ctx.now)
        if self.tap is not None:  # enqueue only: the recorder's process encodes and writes
            yf = at.buf_yf[-1] if at.buf_yf else math.nan
            self.tap.update(self._slot(ctx), at.phase, y, at.u, yf)
        if at.active:
            self.pid(ctx.dt, mode_req=TUNING, u_track=at.u, r=self.r0, y=y, sensor_fault=fault)
            return
        # done or aborted: back to AUTO with the parameters in force, bumplessly
        self.pid(ctx.dt, mode_req=AUTO, r=self.r0, y=y, sensor_fault=fault)
        self._experiment_ended(ctx, at, label, auto)

    def _tuner_scan(self, ctx: ScanContext, y: float, fault: bool, label: str,
                    auto: bool) -> None:
        """Start the experiment's block (and RelAuto's checkpoint watch, the recorder's tap)
        in the step's first scan; later, poll the worker's answers and run the block."""
        if self.tuner is None:
            self.tuner = self._make_tuner(label)
            if auto:  # RelAuto: checkpoints to the worker, answers polled (relauto.py)
                self.watch = CheckpointWatch(self._submit, self.true_model, one_in_flight=True,
                                             threshold_ms=self.tuning_threshold_ms)
            self.tuner(ctx.dt, start=True, y=y, u0=self.pid.u, sensor_fault=fault)
            if self.recorder is not None and label == "new":
                from plc_runtime.io.can.recorder import ExperimentTap

                self.tap = ExperimentTap(self.recorder, h=self._grid_h(ctx),
                                         design=getattr(self.tuner, "design", ""))
            return
        if auto and self.watch is not None:  # before the block: a certain answer stops it
            self.watch.poll(self.tuner, ctx.now)  # in this scan
        self.tuner(ctx.dt, start=False, y=y, sensor_fault=fault, abort=self._take("abort"))

    def _experiment_ended(self, ctx: ScanContext, at: Any, label: str, auto: bool) -> None:
        """The experiment is done or aborted: its record kept and logged; an abort ends the
        session, the classic's point is kept, a certain RelAuto answer is taken, else the
        record goes to the worker."""
        self.experiments[label] = at.experiment()
        self.experiments[label]["meta"]["duration_s"] = at.elapsed_s
        if self.tap is not None:
            self.tap.finish(self._slot(ctx), self.experiments[label]["meta"],
                            aborted=at.aborted)
            self.tap = None
        self.tuner = None
        self.last_phase = at.phase  # DONE or ABORT, for the faceplate
        if auto:
            self._relauto_end(ctx, at)
        if at.aborted:
            self.notes.append(f"{label} experiment aborted: {at.abort_reason}; "
                              "previous parameters kept")
            self._skip_to_report(ctx, f"aborted: {at.abort_reason}")
            return
        if label == "classic":
            assert isinstance(at, ClassicRelayAutotuner)
            self.results["classic"] = self._classic_result(at)
            self._next(ctx, f"Ku={at.Ku:.4g} Tu={at.Tu:.4g} s after {at.switches} switches "
                            f"in {at.elapsed_s:.1f} s")
            return
        if auto and self.watch is not None and self.watch.certain_result is not None:
            self._take_certain_result(ctx, at)
            return
        payload = dict(self.experiments[label])
        payload["models"] = list(MODEL_KINDS)
        payload["threshold_ms"] = self.tuning_threshold_ms
        if self.true_model is not None:
            payload["true_model"] = list(self.true_model)
        self.ticket = self._submit(ctx.handoff, payload)
        self._next(ctx, f"{at.switches} switches in {at.elapsed_s:.1f} s; "
                        "experiment handed to the worker")

    def _relauto_end(self, ctx: ScanContext, at: Any) -> None:
        """RelAuto's experiment has ended: how, after which checkpoints, which answers
        (result.json ``relauto``); answers still out are no longer waited for."""
        assert self.watch is not None
        watch = self.watch
        left = watch.abandon()
        meta = self.experiments["new"]["meta"]
        info: dict[str, Any] = {
            "stop": meta.get("auto_stop") or ("aborted: " + str(at.abort_reason)
                                              if at.aborted else ""),
            "checkpoints": meta.get("checkpoint"),
            "time_limit_s": self.at_params.get("auto_time_limit"),
            "max_switches": self.at_params.get("auto_max_switches", 6),
            "submitted": watch.submitted, "answers": watch.summary(),
            "skipped_busy": list(watch.skipped), "unanswered": left,
            "certain": watch.certain_result is not None}
        entry, answer = watch.certain_entry, watch.certain_answer
        if entry is not None and answer is not None and answer.certainty is not None:
            cert = answer.certainty
            k = entry["checkpoint"]
            if meta.get("checkpoint") != k:  # the answer came back checkpoints later (real
                info["stop"] = (f"certain at checkpoint {k} (the answer arrived at "  # time)
                                f"checkpoint {meta.get('checkpoint')})")
            tuning = cert.tuning
            info.update(certain_checkpoint=k,
                        worst_ms=tuning.worst_ms if tuning is not None else None,
                        threshold_ms=tuning.threshold_ms if tuning is not None else None,
                        nugap_bound=cert.nugap_bound,
                        threshold=cert.threshold, model=cert.model,
                        answered_s=entry["returned_s"],
                        identified_record_s=answer.experiment.get("duration"))
        self.relauto = info
        if entry is None and not at.aborted:
            worst = [a["worst_ms"] for a in info["answers"] if a.get("worst_ms") is not None]
            last = f"; last worst M_s {worst[-1]:.3g}" if worst else ""
            self.notes.append(f"RelAuto: no checkpoint's tuning reported certain "
                              f"({len(info['answers'])} answer(s){last}); stopped on "
                              f"{info['stop']}; the whole record goes to the worker")

    def _take_certain_result(self, ctx: ScanContext, at: Any) -> None:
        """RelAuto stopped on certainty: the worker's answer for that checkpoint is the
        identification (no second job); go straight to applying its tuning."""
        assert self.watch is not None and self.watch.certain_result is not None
        result = self.watch.certain_result
        self.answer = self.watch.certain_answer
        self.results["new"] = result
        info = self.relauto or {}
        if self.plan[1][0] == IDENTIFY:
            self.plan.pop(1)
        worst = info.get("worst_ms")
        text = f"{worst:.3g}" if isinstance(worst, (int, float)) else "?"
        self._next(ctx, f"{at.switches} switches in {at.elapsed_s:.1f} s; tuning certain at "
                        f"checkpoint {info.get('certain_checkpoint')} (worst M_s {text} over "
                        f"the model set), best model {self.answer.best if self.answer else None}")

    def _grid_h(self, ctx: ScanContext) -> float:
        return self.interval if self.interval else ctx.dt

    def _slot(self, ctx: ScanContext) -> int:
        """The scan's slot on the task grid (not the scan count: a real-time run that skips
        slots must keep the CAN log's t = counter·h on the sequencer's time axis)."""
        return round(ctx.now / self._grid_h(ctx))

    @staticmethod
    def _submit(handoff: Any, payload: dict[str, Any]) -> Any:
        """Hand the experiment over without waiting: a job function for an executor-based
        hand-off, the payload alone for the spool directory (its worker identifies)."""
        from plc_runtime.core.handoff import SpoolHandoff

        if handoff is None:
            return None
        if isinstance(handoff, SpoolHandoff):  # NaN -> null by the writer, off the scan
            return handoff.submit(payload, prepare=json_safe)
        return handoff.submit(identify_job, payload)

    def _make_tuner(self, label: str) -> RelayExperiment:
        p = {k: v for k, v in self.at_params.items() if v is not None}  # None: block default
        if label == "classic":  # the baseline as it is: our design's keys are not its own
            for key in OUR_EXPERIMENT_ONLY:
                p.pop(key, None)
            return ClassicRelayAutotuner(**p)
        if not self.design_auto:
            p.pop("auto_max_switches", None)
        return _autotuner_class(self.blocks)(**p)

    def _classic_result(self, at: ClassicRelayAutotuner) -> dict[str, Any]:
        res = dict(at.result()) if hasattr(at, "result") else {}
        res.update({"Ku": at.Ku, "Tu": at.Tu, "switches": at.switches,
                    "duration_s": at.elapsed_s, "stationary": bool(at.stationary),
                    "rule_requested": self.classic_rule})
        if not res.get(self.classic_rule):
            res["rule"] = res.get("rule") or "none"
        if self.classic_rule == "amigo" and not res.get("amigo"):
            # say so instead of silently becoming Ziegler-Nichols (console + result.json)
            why = res.get("rule_note") or "no static gain K_p from the experiment"
            used = res.get("rule") or "none"
            res["rule_note"] = (f"classic_rule 'amigo' could not be applied ({why}); "
                                f"the classic tuning uses {used}")
            self.notes.append(res["rule_note"])
            print(f"classic tuner: {res['rule_note']}", flush=True)
        return res

    def _identify_scan(self, ctx: ScanContext) -> None:
        if self.ticket is None:
            self.notes.append("no hand-off configured: the experiment was not identified")
            self._skip_to_report(ctx, "no hand-off")
            return
        if not self.ticket.done():
            if ctx.now - self.t_state > self.identify_timeout:
                self.notes.append(f"no identification result within {self.identify_timeout:g}"
                                  " s (is the worker running?); previous parameters kept")
                self._skip_to_report(ctx, "identification timeout")
            return
        if not self.ticket.ok:
            self.notes.append(f"identification failed: {self.ticket.error}; "
                              "previous parameters kept")
            self._skip_to_report(ctx, f"worker error: {self.ticket.error}")
            return
        result = self.ticket.result()
        try:  # the hand-off's boundary: parsed once (e.g. a spool worker's "result": null)
            self.answer = IdentifyResult.from_dict(result)
        except ResultError as exc:
            self.notes.append(f"identification failed: {exc}; previous parameters kept")
            self._skip_to_report(ctx, "worker error: malformed result")
            return
        self.results["new"] = result
        self._next(ctx, f"best model {self.answer.best}")

    def _suggestion(self, label: str) -> dict[str, float] | None:
        """The parameters to apply (K, Ti, Td and, where the rule gave one, b), or None
        where the suggestion is missing or implausible."""
        if label == "classic":
            # AMIGO's ultimate-point rule needs K_p, which a symmetric relay rarely gives:
            # the block then falls back to Ziegler-Nichols ("rule" says which was used).
            res = self.results.get("classic", {})
            rules = res.get(self.classic_rule) or {"pi": res.get("pi"), "pid": res.get("pid")}
            params = rules.get(self.tuning)
            if not isinstance(params, dict):
                return None
            out: dict[str, Any] = {"K": params.get("K"), "Ti": params.get("Ti"),
                                   "Td": params.get("Td", 0.0) or 0.0}
            if "b" in params and params["b"] is not None:
                out["b"] = params["b"]
        else:
            suggested = self.answer.tuning if self.answer is not None else None
            t = suggested.get(self.tuning) if suggested is not None else None
            if t is None:
                return None
            out = {"K": t.K, "Ti": t.Ti, "Td": t.Td}
            if t.raw.get("b") is not None:
                out["b"] = t.b
        ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in out.values())
        if not ok or out["K"] <= 0 or out["Ti"] <= 0 or out["Td"] < 0:
            return None
        return out

    def _confirm_scan(self, ctx: ScanContext, label: str) -> None:
        params = self._suggestion(label)
        if params is None:
            self.notes.append(f"{label}: no plausible {self.tuning.upper()} suggestion; "
                              "previous parameters kept")
            self._skip_to_report(ctx, "no plausible suggestion")
            return
        if self.apply_mode == "confirm":
            if self._take("reject"):
                self.notes.append(f"{label}: suggestion rejected by the operator; previous "
                                  "parameters kept")
                self._skip_to_report(ctx, "rejected by the operator")
                return
            # A confirmation is a rising edge of the confirm variable during this step: a
            # TRUE left over from an earlier confirmation must not approve new parameters.
            level = bool(ctx.image[self.confirm_var]) if self.confirm_var else False
            if self._confirm_low is None:
                self._confirm_low = not level
            confirmed = (level and self._confirm_low) or self._take("accept")
            if not level:
                self._confirm_low = True
            if not confirmed:
                if ctx.now - self.t_state > self.confirm_timeout:
                    self.notes.append(f"{label}: not confirmed within {self.confirm_timeout} s;"
                                      " previous parameters kept")
                    self._skip_to_report(ctx, "not confirmed")
                return
        if label == "classic":
            self.results.setdefault("classic", {})["applied"] = params
        else:
            self.results.setdefault("new", {})["applied"] = params
            if self.recorder is not None:
                self.recorder.tuning_result({"b": 1.0, **params})
        self._set_params(params)
        self._next(ctx, "applied " + ", ".join(f"{k}={v:.4g}" for k, v in params.items()))

    def _set_params(self, params: dict[str, float]) -> None:
        """Parameter change through the PID's inputs: the block makes it bumpless."""
        for key in ("K", "Ti", "Td", "b"):
            setattr(self.pid, key, params.get(key, self.old_params.get(key, 0.0 if key == "Td"
                                                                          else 1.0)))

    def _skip_to_report(self, ctx: ScanContext, note: str) -> None:
        """A failure ends the session early with the parameters that were in force; a
        sensor fault names the I/O loss behind it, if a driver reported one."""
        lost = io_lost_reason(ctx) if "sensor fault" in note else ""
        note = f"{note} ({lost})" if lost else note
        self.abnormal_ends.append(note)
        self.plan = [self.plan[0], (FINISH, "")]
        self._next(ctx, note)

    def on_fault(self, ctx: ScanContext) -> None:
        """The task faulted (an exception, a watchdog trip): its programs no longer run, so
        the session cannot go on; end the run (outputs stay safe, the report is written)."""
        self.notes.append(f"task fault at t={ctx.now:.1f} s: outputs driven to safe values; "
                          "session ended")
        self.abnormal_ends.append("task fault")
        stop = getattr(ctx, "request_stop", None)
        if stop is not None:
            stop("autotune session ended by a task fault")

    # --- the report (after the scan loop has stopped) --------------------------------
    def report(self) -> dict[str, Any]:
        """result.json's content: the worker's result plus validation and baseline."""
        result = self._worker_result()
        result["validation"] = {k: v.summary(self.true_model)
                                for k, v in self.validations.items()}
        result["previous_parameters"] = self.old_params
        if "classic" in self.results:
            result["classic"] = self.results["classic"]
        exp = self.experiments.get("new")
        if exp:
            meta = exp["meta"]
            result.setdefault("experiment", {})
            result["experiment"].update({"design": meta.get("design"),
                                         "switches": len(meta.get("switch_times", [])),
                                         "duration_s": meta.get("duration_s")})
        if self.relauto is not None:
            result["relauto"] = dict(self.relauto)
        state, label = self.plan[0]
        self._end_notes(state, label)
        result["notes"] = self.notes
        abnormal = self.abnormal_ends
        result["incomplete"] = state != FINISH or bool(abnormal)
        result["end"] = ("finished" if state == FINISH and not abnormal
                         else abnormal[0] if abnormal else "interrupted")
        result["units"] = dict(self.units)
        return result

    def _worker_result(self) -> dict[str, Any]:
        """The worker's answer for the proposed tuning, its malformed parts left out (and
        said so in the notes)."""
        result: dict[str, Any] = dict(self.results.get("new", {}))
        expected = {"models": dict, "best": str, "tuning": dict, "experiment": dict}
        for key, kind in expected.items():  # a malformed worker result is not reported
            if key in result and not isinstance(result[key], kind):
                bad = result.pop(key)
                note = (f"worker result: '{key}' is a {type(bad).__name__}, not a "
                        f"{kind.__name__}; left out of the report")
                if note not in self.notes:
                    self.notes.append(note)
        if "best" in result and "models" not in result:
            result.pop("best")
        if "tuning" in result and "models" not in result:
            result.pop("tuning")
        return result

    def _end_notes(self, state: str, label: str) -> None:
        """Notes on how the run ended: interrupted before the session did, or slower than
        real time asked."""
        if state != FINISH and not any(n.startswith("session interrupted") for n in self.notes):
            # the run ended before the session did (duration, Ctrl-C, a task fault)
            self.notes.append(f"session interrupted in {state.lower()} {label} at "
                              f"t={self._last_now:.1f} s: the report is incomplete".replace(
                                  "  ", " "))
        if self.keepup is not None and self.keepup.skipped and not any(
                n.startswith("real time") for n in self.notes):
            self.notes.append(self.keepup.message())

    def close(self) -> None:
        if self.recorder is not None:
            try:
                self.recorder.stop()  # writes the log's trailer
            except Exception:
                log.exception("autotune session: closing the CAN-frame log failed")
        if self.out_dir is None:
            self._print_summary(self.report())
            return
        try:
            from plc_runtime.programs.session_report import write_session_report

            write_session_report(self, self.out_dir)
        except Exception:  # a report problem must not hide the run's outcome
            log.exception("autotune session: writing the report failed")

    def _print_summary(self, result: dict[str, Any]) -> None:
        from plc_runtime.programs.session_report import summary_text

        print(summary_text(result))


PID_PARAMS = declare("program autotune_session.pid", Section("pid", (
    Key("K", "number", REQUIRED, "proportional gain (the current, \"old\" parameters)",
        min=0.0, max=1e12),
    Key("Ti", "number", REQUIRED, "integral time", units="s", gt=0.0, max=1e12),
    Key("Td", "number", 0.0, "derivative time", units="s", min=0.0, max=1e12),
    Key("b", "number", 1.0, "set-point weight of the P part", min=0.0, max=1e3),
    Key("u_min", "number", -math.inf, "output lower limit (omitted: none)", min=-1e300),
    Key("u_max", "number", math.inf, "output upper limit, > u_min (omitted: none)",
        max=1e300),
), doc="The PID's parameters before tuning."))

AUTOTUNE_PARAMS = declare("program autotune_session.autotune", Section("autotune", (
    Key("design", "string", "Rel2Ch2", "experiment: Rel<switches>Ch<chirp periods>"),
    Key("relay_amplitude", "number", 1.0, "relay step Δu", units="cv units", gt=0.0,
        max=1e12),
    Key("gamma", "number", 2.0, "asymmetry: the low level is u0 - γ·Δu", gt=0.0, max=1e6),
    Key("noise_samples", "integer", 100, "samples of the noise phase", min=3, max=10**7),
    Key("hysteresis_factor", "number", 3.0, "relay hysteresis ε = k·σ_noise", min=0.0,
        max=1e6),
    Key("y_min", "number", -math.inf, "abort the experiment below (omitted: none)",
        units="pv units", min=-1e300),
    Key("y_max", "number", math.inf, "abort the experiment above, > y_min (omitted: none)",
        units="pv units", max=1e300),
    Key("timeout", "number", math.inf, "abort an experiment longer than this (omitted: "
        "none)", units="s", gt=0.0, max=1e9),
    Key("direction", "string", "direct", "direct: u up makes y go up",
        choices=("direct", "reverse")),
    Key("noise_min", "integer", NOISE_MIN_DEFAULT, "statistical stop of the noise phase "
        "from this many samples on (>= 3, <= noise_samples; omitted: the block's default, "
        "at most noise_samples); 0: the fixed length noise_samples", min=0, max=10**7),
    Key("ramp_time", "number", None, "exponential start A0 → Δu (omitted: the noise "
        "phase's duration; 0: none)", units="s", min=0.0, max=1e9),
    Key("ramp_hit_samples", "integer", RAMP_HIT_DEFAULT, "the exponential start's hit (the "
        "freeze of Δu_eff): m consecutive samples of the raw deviation beyond ε hold the "
        "ramp, m back inside release it; 0: the hit is the switch on the low-passed signal",
        min=0, max=1000),
    Key("x", "number", 0.01, "low-pass filter parameter σ_des²/σ_η²", gt=0.0, max=1.0),
    Key("min_hysteresis", "number", 0.0, "floor of the relay hysteresis ε",
        units="pv units", min=0.0, max=1e12),
    Key("first_level", "string", "auto", "the relay's first level (the ramp's): high "
        "u0 + Δu, low u0 - γ·Δu; auto: high, but low when the chirp starts at an even "
        "switch N (the level before the chirp is then the high one)",
        choices=("auto", "high", "low")),
    Key("chirp_at", "string", "crossing", "the chirp starts at crossing N+1 (after the "
        "last level's response) or at switch N (in place of that level: shorter, a worse "
        "model)", choices=("crossing", "switch")),
    Key("auto_max_switches", "integer", 6, "RelAuto: end at crossing max + 1 when no "
        "checkpoint was certain", min=1, max=1000),
    Key("auto_time_limit", "number", None, "RelAuto: end at the first crossing after this "
        "experiment time when no checkpoint was certain (omitted: none)", units="s",
        gt=0.0, max=1e9),
), doc="The next-generation relay experiment. design RelAuto keeps relaying and hands "
       "the record so far to the identification worker at every checkpoint (without "
       "waiting); it stops when the worker reports the tuning certain (the suggested PI's "
       "worst M_s over the model's uncertainty set <= the session's tuning_threshold_ms), "
       "at auto_time_limit or at auto_max_switches."))

OUR_EXPERIMENT_ONLY = ("design", "gamma", "noise_min", "ramp_time", "ramp_hit_samples", "x",
                       "auto_max_switches", "auto_time_limit", "first_level", "chirp_at")
"""Keys of the ``autotune`` section the classic baseline does not take (it keeps its own
noise phase, filter and relay: the existing tuner as it is)."""

RELAUTO_ONLY = ("auto_max_switches", "auto_time_limit")

VALIDATION_PARAMS = declare("program autotune_session.validation", Section("validation", (
    Key("step", "number", 0.0, "set-point step at the window start", units="pv units",
        min=-1e12, max=1e12),
    Key("load", "number", 0.0, "load step in the second half", units="load units",
        min=-1e12, max=1e12),
    Key("window", "number", 100.0, "length of each half", units="s", min=0.0, max=1e7),
    Key("settle", "number", 50.0, "settling time before each validation", units="s",
        min=0.0, max=1e7),
), doc="Validation of each parameter set: IAE of a set-point step and a load step."))


def _check_session_sections(params: dict[str, Any], where: str, setpoint: float
                            ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """The pid/autotune/validation sections, checked against their declarations plus
    the relations between keys (limits ordered, set point inside the bounds), so that a
    configuration the blocks would reject 1,200 s into the run is refused at start."""
    pw, aw = key_path(where, "pid"), key_path(where, "autotune")
    if "pid" not in params:
        raise fail(pw, "missing required key")
    pid = PID_PARAMS.check(params["pid"], pw)
    if not pid["u_min"] < pid["u_max"]:
        raise fail(key_path(pw, "u_max"), f"must be > u_min ({pid['u_min']:g}), got "
                                          f"{pid['u_max']:g}")
    at = AUTOTUNE_PARAMS.check(params.get("autotune", {}), aw)
    try:
        design = Design.parse(at["design"])
    except ValueError as exc:
        raise fail(key_path(aw, "design"), str(exc)) from None
    given = params.get("autotune") or {}
    for key in RELAUTO_ONLY:
        if key in given and not design.auto:
            raise fail(key_path(aw, key), f"applies to design RelAuto only (design is "
                                          f"{design})")
    if "noise_min" not in given:  # the block's default, never longer than the phase itself
        at["noise_min"] = min(at["noise_min"], at["noise_samples"])
    if at["noise_min"] and not 3 <= at["noise_min"] <= at["noise_samples"]:
        raise fail(key_path(aw, "noise_min"), f"must be 0 (fixed length) or between 3 and "
                                              f"noise_samples ({at['noise_samples']}), got "
                                              f"{at['noise_min']}")
    tl = at["auto_time_limit"]
    if tl is not None and tl >= at["timeout"]:
        raise fail(key_path(aw, "auto_time_limit"), f"must be < timeout ({at['timeout']:g} "
                                                    f"s: the experiment would abort first),"
                                                    f" got {tl:g}")
    if not at["y_min"] < at["y_max"]:
        raise fail(key_path(aw, "y_max"), f"must be > y_min ({at['y_min']:g}), got "
                                          f"{at['y_max']:g}")
    if not at["y_min"] < setpoint < at["y_max"]:
        raise fail(key_path(where, "setpoint"), f"must lie inside autotune's (y_min, y_max) "
                                                f"= ({at['y_min']:g}, {at['y_max']:g}), got "
                                                f"{setpoint:g}")
    at["u_min"], at["u_max"] = pid["u_min"], pid["u_max"]
    validation = VALIDATION_PARAMS.check(params.get("validation", {}),
                                         key_path(where, "validation"))
    return pid, at, validation


def make_autotune_session(params: dict[str, Any], where: str, build: Any) -> AutotuneSession:
    allowed = {"pv", "cv", "load", "sensor_fault", "confirm", "setpoint", "pid", "autotune",
               "apply", "confirm_timeout", "tuning", "classic", "classic_rule", "validation",
               "true_model", "log", "identify_timeout", "units", "start", "blocks",
               "tuning_threshold_ms"}
    check_keys(params, allowed, where, required={"pv", "cv", "setpoint", "pid"})
    names = build.image.names()
    pv = get_var(params, "pv", where, names)
    cv = get_var(params, "cv", where, names)
    load = get_var(params, "load", where, names, None)
    fault = get_var(params, "sensor_fault", where, names, None)
    confirm = get_var(params, "confirm", where, names, None)
    setpoint = get_float(params, "setpoint", where)

    pid, autotune, validation = _check_session_sections(params, where, setpoint)

    true_model = params.get("true_model", "auto")
    tw = key_path(where, "true_model")
    if true_model != "auto" and true_model is not None:
        ok = (isinstance(true_model, list) and len(true_model) == 3
              and all(isinstance(c, list) for c in true_model[:2])
              and isinstance(true_model[2], (int, float)))
        if not ok:
            raise fail(tw, "must be [num, den, delay] (two lists and a number), 'auto' or null")

    apply = get_str(params, "apply", where, "auto", choices=("auto", "confirm"))
    if apply == "confirm" and confirm is None:
        raise fail(key_path(where, "apply"), "'confirm' needs a 'confirm' BOOL variable "
                                             "(the operator's confirmation)")
    uw = key_path(where, "units")
    u_in = get_dict(params, "units", where, {})
    check_keys(u_in, {"pv", "cv", "load"}, uw)
    units = {role: get_str(u_in, key, uw, "1") for role, key in (("y", "pv"), ("u", "cv"),
                                                                  ("load", "load"))}
    out = getattr(build.runtime, "out", None)
    from plc_runtime.io.can.recorder import parse_log_option

    log_name, log_bus = parse_log_option(params.get("log", "experiment.blf"),
                                         key_path(where, "log"))
    if log_bus is True and not any(d.type == "can_io" for d in
                                   getattr(build.config, "io", None) or []):
        raise fail(key_path(where, "log.bus"), "true needs a can_io driver in the "
                                               "configuration (or give a bus mapping)")
    session = AutotuneSession(
        pv=pv, cv=cv, load=load, sensor_fault=fault, confirm=confirm, setpoint=setpoint,
        pid=pid, autotune=autotune, apply=apply,
        confirm_timeout=get_float(params, "confirm_timeout", where, 600.0, min=0.0),
        tuning=get_str(params, "tuning", where, "pi", choices=("pi", "pid")),
        classic=get_bool(params, "classic", where, True),
        classic_rule=get_str(params, "classic_rule", where, "amigo", choices=("amigo", "zn")),
        validation=validation, true_model=true_model,
        out_dir=Path(out) if out else None,
        log_name=log_name, log_bus=log_bus,
        sim_time=getattr(build.runtime, "clock", "sim") == "sim",
        identify_timeout=get_float(params, "identify_timeout", where, 600.0, gt=0.0),
        tuning_threshold_ms=get_float(params, "tuning_threshold_ms", where, 2.0, gt=1.0,
                                      max=100.0),
        interval=build.interval,
        start=get_str(params, "start", where, "auto", choices=("auto", "operator")),
        blocks=get_str(params, "blocks", where, "python", choices=("python", "st")))
    session.true_model_where = tw
    session.units = {"t": "s", **units}
    session.realtime = getattr(build.runtime, "clock", "sim") == "realtime"
    session.speedup = float(getattr(build.runtime, "speedup", 1.0) or 1.0)
    return session


def _pid_class(blocks: str) -> Any:
    """The PID block: Python, or compiled from function_blocks/st/sources/pid.st."""
    if blocks == "st":
        from function_blocks.st.blocks import st_block

        return st_block("PID")
    return PID


def _autotuner_class(blocks: str) -> Any:
    """The experiment sequencer: Python, or compiled from autotuner.st (same interface)."""
    if blocks == "st":
        from function_blocks.st.blocks import st_autotuner_class

        return st_autotuner_class()
    return Autotuner




class ExperimentRun(Program):
    """Run one autotuner experiment from the first scan, then stop the run (the batch's job).

    Registered type ``experiment``: ``{pv: var, cv: var, u0: number, classic: bool,
    true_model: [num, den, delay], autotune: {...as autotune_session...}}``. The tuner
    drives ``cv`` directly (open loop from the operating point u0); at DONE or ABORT the
    output returns to u0 and the run stops. ``experiment`` and ``tuner`` hold the outcome
    after the run.

    RelAuto (``design: RelAuto``): at every checkpoint of the block (a complete RelK record)
    the log so far goes to the identification worker through the non-blocking hand-off;
    the scan only polls the tickets. The first result whose ``certainty.certain`` is TRUE
    sets the block's ``certain`` input (it stops in that scan) and becomes
    ``certain_result``; a result without the key counts as not certain, so the block's
    time limit or ``auto_max_switches`` ends the experiment. ``auto_results`` lists every
    checkpoint's outcome (the model's ν-gap bound, certain or not, or the worker's error).
    """

    name = "experiment"

    def __init__(self, pv: str, cv: str, u0: float, tuner: RelayExperiment,
                 true_model: Any = None) -> None:
        self.pv, self.cv, self.u0 = pv, cv, u0
        self.tuner: Any = tuner  # an Autotuner (RelAuto: checkpoint, certain) or the classic
        self.true_model = true_model
        self.experiment: dict[str, Any] | None = None
        self.watch = CheckpointWatch(AutotuneSession._submit, true_model)

    @property
    def auto_results(self) -> list[dict[str, Any]]:
        """Every checkpoint's answer (certainty, certain, result or error)."""
        return self.watch.answers

    @property
    def certain_result(self) -> dict[str, Any] | None:
        """The first result the worker reported certain (None: none was)."""
        return self.watch.certain_result

    def run(self, ctx: ScanContext) -> None:
        at = self.tuner
        self.watch.poll(at, ctx.now)
        at(ctx.dt, start=True, y=ctx.image[self.pv], u0=self.u0)
        if at.active:
            ctx.image[self.cv] = at.u
            if getattr(at, "auto", False):
                self.watch.submit_new(ctx.handoff, at, ctx.now)
            return
        ctx.image[self.cv] = self.u0
        if self.experiment is None and (at.done or at.aborted):
            self.experiment = at.experiment()
            self.experiment["meta"]["duration_s"] = at.elapsed_s
            ctx.request_stop("experiment ended")


def make_experiment(params: dict[str, Any], where: str, build: Any) -> ExperimentRun:
    check_keys(params, {"pv", "cv", "u0", "classic", "autotune", "true_model"}, where,
               required={"pv", "cv"})
    names = build.image.names()
    aw = key_path(where, "autotune")
    at_in = dict(get_dict(params, "autotune", where, {}))
    classic = get_bool(params, "classic", where, False)
    try:
        if classic:
            at_in.pop("design", None)
            at_in.pop("gamma", None)
            tuner: RelayExperiment = ClassicRelayAutotuner(**at_in)
        else:
            Design.parse(at_in.get("design", "Rel2Ch2"))
            tuner = Autotuner(**at_in)
    except (TypeError, ValueError) as exc:
        raise fail(aw, str(exc)) from None
    return ExperimentRun(get_var(params, "pv", where, names), get_var(params, "cv", where, names),
                         get_float(params, "u0", where, 0.0), tuner,
                         true_model=params.get("true_model"))


__all__ = ["SETTLE", "VALIDATE", "AUTOTUNE", "IDENTIFY", "CONFIRM", "FINISH",
           "identify_job", "Validation", "AutotuneSession", "PID_PARAMS",
           "AUTOTUNE_PARAMS", "VALIDATION_PARAMS", "make_autotune_session",
           "ExperimentRun", "make_experiment"]
