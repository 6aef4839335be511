"""The session's AUTOTUNE step: one relay experiment, its checkpoints, its CAN log.

:class:`ExperimentStep` runs the experiment's block scan by scan (the session drives the
PID in TUNING from its output meanwhile); for RelAuto it hands every checkpoint to the
worker and polls the answers (``relauto.CheckpointWatch``); with a CAN-frame recorder it
feeds the log's tap. When the block is DONE or ABORT the step's :meth:`finish` gives the
experiment record and :meth:`~ExperimentStep.end` the transition that follows;
:func:`relauto_summary` says how RelAuto stopped (result.json ``relauto``) and
:func:`classic_result` what the classic baseline found.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from function_blocks.classic_relay import ClassicRelayAutotuner
from function_blocks.pid import AUTO, TUNING
from function_blocks.relay_experiment import RelayExperiment
from plc_runtime.core.program import ScanContext
from plc_runtime.programs.autotune.handoff import submit
from plc_runtime.programs.autotune.params import (
    OUR_EXPERIMENT_ONLY,
    SessionParams,
    autotuner_class,
)
from plc_runtime.programs.autotune.report import SessionRecord
from plc_runtime.programs.autotune.steps import EndEarly, Next, Step, Transition
from plc_runtime.programs.relauto import CheckpointWatch


def make_tuner(params: SessionParams, label: str) -> RelayExperiment:
    """The block of the ``label`` experiment: ours (``new``) or the classic baseline."""
    p = {k: v for k, v in params.autotune.items() if v is not None}  # None: block default
    if label == "classic":  # the baseline as it is: our design's keys are not its own
        for key in OUR_EXPERIMENT_ONLY:
            p.pop(key, None)
        return ClassicRelayAutotuner(**p)
    if not params.design_auto:
        p.pop("auto_max_switches", None)
    return autotuner_class(params.blocks)(**p)


class ExperimentStep:
    """One experiment of the session (see module doc); ``tuner`` is its block."""

    def __init__(self, params: SessionParams, label: str, true_model: Any,
                 recorder: Any = None) -> None:
        self.label = label
        self.auto = label == "new" and params.design_auto
        self.tuner: Any = make_tuner(params, label)
        self.watch: CheckpointWatch | None = None  # RelAuto: the checkpoints' answers
        if self.auto:
            self.watch = CheckpointWatch(submit, true_model, one_in_flight=True,
                                         threshold_ms=params.tuning_threshold_ms)
        self.recorder = recorder if label == "new" else None
        self.tap: Any = None
        self.started = False

    def scan(self, ctx: ScanContext, y: float, fault: bool, u0: float,
             abort: Callable[[], bool], h: float) -> bool:
        """Run the block one scan (the first starts it from the output ``u0``); True while
        the experiment runs. ``abort()``: the operator's abort request, taken from the
        second scan on; ``h``: the task grid of the CAN log."""
        at = self.tuner
        if not self.started:
            self.started = True
            at(ctx.dt, start=True, y=y, u0=u0, sensor_fault=fault)
            if self.recorder is not None:
                from plc_runtime.io.can.recorder import ExperimentTap

                self.tap = ExperimentTap(self.recorder, h=h, design=getattr(at, "design", ""))
        else:
            if self.watch is not None:  # before the block: a certain answer stops it
                self.watch.poll(at, ctx.now)  # in this scan
            at(ctx.dt, start=False, y=y, sensor_fault=fault, abort=abort())
        if self.watch is not None and at.active:
            self.watch.submit_new(ctx.handoff, at, ctx.now)
        if self.tap is not None:  # enqueue only: the recorder's process encodes and writes
            yf = at.buf_yf[-1] if at.buf_yf else math.nan
            self.tap.update(_slot(ctx, h), at.phase, y, at.u, yf)
        return bool(at.active)

    def drive(self, ctx: ScanContext, pid: Any, r0: float, y: float, fault: bool, h: float,
              abort: Callable[[], bool]) -> bool:
        """One scan of the experiment and the PID: in TUNING, tracking the block's output,
        while it runs (True); back to AUTO with the parameters in force, bumplessly, in the
        scan it ends (False)."""
        if self.scan(ctx, y, fault, pid.u, abort, h):
            pid(ctx.dt, mode_req=TUNING, u_track=self.tuner.u, r=r0, y=y, sensor_fault=fault)
            return True
        pid(ctx.dt, mode_req=AUTO, r=r0, y=y, sensor_fault=fault)
        return False

    def finish(self, ctx: ScanContext, h: float) -> dict[str, Any]:
        """The experiment record of a block that is DONE or ABORT (its log's end written)."""
        at = self.tuner
        record: dict[str, Any] = at.experiment()
        record["meta"]["duration_s"] = at.elapsed_s
        if self.tap is not None:
            self.tap.finish(_slot(ctx, h), record["meta"], aborted=at.aborted)
            self.tap = None
        return record


    def end(self, ctx: ScanContext, h: float, record: SessionRecord, params: SessionParams,
            say: Callable[[str], None]) -> tuple[Transition, dict[str, Any] | None]:
        """The experiment is done or aborted: its record kept; an abort ends the session,
        the classic's point is kept, a certain RelAuto answer is taken (IDENTIFY skipped),
        else (transition, the identification job to hand over)."""
        at, label = self.tuner, self.label
        record.experiments[label] = self.finish(ctx, h)
        if self.watch is not None:
            record.relauto, note = relauto_summary(self.watch, at,
                                                   record.experiments["new"]["meta"],
                                                   params.autotune)
            if note:
                record.note(note)
        if at.aborted:
            return EndEarly(f"aborted: {at.abort_reason}", f"{label} experiment aborted: "
                                                           f"{at.abort_reason}; previous "
                                                           "parameters kept"), None
        if label == "classic":
            rule = params.classic_rule
            record.results["classic"] = res = classic_result(at, rule)
            if rule == "amigo" and not res.get("amigo"):  # said, not silently Ziegler-Nichols
                record.note(res["rule_note"])
                say(f"classic tuner: {res['rule_note']}")
            return Next(f"Ku={at.Ku:.4g} Tu={at.Tu:.4g} s after {at.switches} switches in "
                        f"{at.elapsed_s:.1f} s"), None
        if self.watch is not None and self.watch.certain_result is not None:
            return self._take_certain(record), None
        return (Next(f"{at.switches} switches in {at.elapsed_s:.1f} s; experiment handed to "
                     "the worker"), record.experiments[label])

    def _take_certain(self, record: SessionRecord) -> Transition:
        """RelAuto stopped on certainty: the worker's answer for that checkpoint is the
        identification (no second job); straight on to applying its tuning."""
        assert self.watch is not None
        at = self.tuner
        record.results["new"] = self.watch.certain_result
        record.answer = self.watch.certain_answer
        info = record.relauto or {}
        worst = info.get("worst_ms")
        text = f"{worst:.3g}" if isinstance(worst, (int, float)) else "?"
        best = record.answer.best if record.answer else None
        return Next(f"{at.switches} switches in {at.elapsed_s:.1f} s; tuning certain at "
                    f"checkpoint {info.get('certain_checkpoint')} (worst M_s {text} over "
                    f"the model set), best model {best}", skip=Step.IDENTIFY)


def open_recorder(params: SessionParams, now: Callable[[], float]) -> Any:
    """The CAN-frame recorder of the session's experiment, started (a child process or a
    thread); None without a log. In simulated time the frames carry the scan's simulated
    time ``now()`` from the wall clock at open, so a log of a 120 s experiment spans 120 s
    and replays at its pace. Raises when it cannot start."""
    if params.out_dir is None or not params.log_name:
        return None
    import time

    from plc_runtime.io.can.recorder import session_recorder

    wall0 = time.time()
    clock = (lambda: wall0 + now()) if params.sim_time else time.time
    params.out_dir.mkdir(parents=True, exist_ok=True)
    return session_recorder(params.out_dir / params.log_name, bus=params.log_bus,
                            clock=clock).start()


def _slot(ctx: ScanContext, h: float) -> int:
    """The scan's slot on the task grid (not the scan count: a real-time run that skips
    slots must keep the CAN log's t = counter·h on the sequencer's time axis)."""
    return round(ctx.now / h)


def relauto_summary(watch: CheckpointWatch, at: Any, meta: dict[str, Any],
                    autotune: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """RelAuto's experiment has ended: (result.json ``relauto``: how it stopped, after which
    checkpoints, which answers; a note when no answer was certain). Answers still out are
    no longer waited for."""
    left = watch.abandon()
    info: dict[str, Any] = {
        "stop": meta.get("auto_stop") or ("aborted: " + str(at.abort_reason)
                                          if at.aborted else ""),
        "checkpoints": meta.get("checkpoint"),
        "time_limit_s": autotune.get("auto_time_limit"),
        "max_switches": autotune.get("auto_max_switches", 6),
        "submitted": watch.submitted, "answers": watch.summary(),
        "skipped_busy": list(watch.skipped), "unanswered": left,
        "certain": watch.certain_result is not None}
    entry, answer = watch.certain_entry, watch.certain_answer
    if entry is not None and answer is not None and answer.certainty is not None:
        cert = answer.certainty
        k = entry["checkpoint"]
        if meta.get("checkpoint") != k:  # the answer came back checkpoints later (real time)
            info["stop"] = (f"certain at checkpoint {k} (the answer arrived at "
                            f"checkpoint {meta.get('checkpoint')})")
        tuning = cert.tuning
        info.update(certain_checkpoint=k,
                    worst_ms=tuning.worst_ms if tuning is not None else None,
                    threshold_ms=tuning.threshold_ms if tuning is not None else None,
                    nugap_bound=cert.nugap_bound,
                    threshold=cert.threshold, model=cert.model,
                    answered_s=entry["returned_s"],
                    identified_record_s=answer.experiment.get("duration"))
    note = None
    if entry is None and not at.aborted:
        worst = [a["worst_ms"] for a in info["answers"] if a.get("worst_ms") is not None]
        last = f"; last worst M_s {worst[-1]:.3g}" if worst else ""
        note = (f"RelAuto: no checkpoint's tuning reported certain "
                f"({len(info['answers'])} answer(s){last}); stopped on "
                f"{info['stop']}; the whole record goes to the worker")
    return info, note


def classic_result(at: ClassicRelayAutotuner, rule: str) -> dict[str, Any]:
    """The classic baseline's ultimate point and tunings; ``rule_note`` when the requested
    rule could not be applied (amigo without a static gain K_p)."""
    res = dict(at.result()) if hasattr(at, "result") else {}
    res.update({"Ku": at.Ku, "Tu": at.Tu, "switches": at.switches,
                "duration_s": at.elapsed_s, "stationary": bool(at.stationary),
                "rule_requested": rule})
    if not res.get(rule):
        res["rule"] = res.get("rule") or "none"
    if rule == "amigo" and not res.get("amigo"):
        # say so instead of silently becoming Ziegler-Nichols (console + result.json)
        why = res.get("rule_note") or "no static gain K_p from the experiment"
        used = res.get("rule") or "none"
        res["rule_note"] = (f"classic_rule 'amigo' could not be applied ({why}); "
                            f"the classic tuning uses {used}")
    return res


__all__ = ["make_tuner", "ExperimentStep", "open_recorder", "relauto_summary",
           "classic_result"]
