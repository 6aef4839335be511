"""What the session has found, and result.json's content built from it.

:class:`SessionRecord` collects the session's findings as the steps make them (the
validations, the experiment records, the worker's answer, the classic baseline, notes,
why it ended early); :func:`session_result` turns them into the mapping that
``session_report.write_session_report`` writes as result.json, after the scan loop.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from identification.result import IdentifyResult
from plc_runtime.programs.autotune.steps import Step
from plc_runtime.programs.autotune.validation import Validation
from plc_runtime.programs.progress import CONSOLE

# The parts of the worker's result the report reads, by the kind the contract gives them.
_PARTS = {"models": "dict", "best": "str", "tuning": "dict", "experiment": "dict"}


@dataclass
class SessionRecord:
    """The session's findings. ``results["new"]``: the worker's result for the proposed
    tuning (plus ``applied``), ``results["classic"]``: the baseline's; ``answer``:
    ``results["new"]`` typed, parsed once where it arrived."""

    validations: dict[str, Validation] = field(default_factory=dict)
    experiments: dict[str, dict[str, Any]] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)
    answer: IdentifyResult | None = None
    relauto: dict[str, Any] | None = None   # RelAuto: how it stopped (result.json)
    notes: list[str] = field(default_factory=list)
    abnormal_ends: list[str] = field(default_factory=list)  # result.json "end"

    def note(self, text: str) -> None:
        self.notes.append(text)


def worker_part(record: SessionRecord) -> dict[str, Any]:
    """The worker's answer for the proposed tuning as result.json reports it. The answer
    was parsed at the hand-off, so each part is of its kind or null: a null part is left
    out (said so in the notes), and without models neither best nor tuning is reported."""
    result: dict[str, Any] = dict(record.results.get("new", {}))
    for key, kind in _PARTS.items():
        if key in result and result[key] is None:
            result.pop(key)
            note = (f"worker result: '{key}' is a NoneType, not a {kind}; left out of the "
                    "report")
            if note not in record.notes:
                record.note(note)
    if "best" in result and "models" not in result:
        result.pop("best")
    if "tuning" in result and "models" not in result:
        result.pop("tuning")
    return result


def end_notes(record: SessionRecord, state: Step, label: str, last_now: float,
              keepup: Any) -> None:
    """Notes on how the run ended: interrupted before the session did, or slower than real
    time asked."""
    notes = record.notes
    if state != Step.FINISH and not any(n.startswith("session interrupted") for n in notes):
        # the run ended before the session did (duration, Ctrl-C, a task fault)
        record.note(f"session interrupted in {state.lower()} {label} at t={last_now:.1f} s: "
                    "the report is incomplete".replace("  ", " "))
    if keepup is not None and keepup.skipped and not any(
            n.startswith("real time") for n in notes):
        record.note(keepup.message())


def session_result(record: SessionRecord, *, state: Step, label: str, last_now: float,
                   keepup: Any, previous: dict[str, float], true_model: Any,
                   units: dict[str, str]) -> dict[str, Any]:
    """result.json's content: the worker's result plus validation, baseline, notes and how
    the session ended (``state``, ``label``: the step it was in at the end, at task time
    ``last_now``; ``keepup``: the real-time watch or None)."""
    result = worker_part(record)
    result["validation"] = {k: v.summary(true_model) for k, v in record.validations.items()}
    result["previous_parameters"] = previous
    if "classic" in record.results:
        result["classic"] = record.results["classic"]
    exp = record.experiments.get("new")
    if exp:
        meta = exp["meta"]
        result.setdefault("experiment", {})
        result["experiment"].update({"design": meta.get("design"),
                                     "switches": len(meta.get("switch_times", [])),
                                     "duration_s": meta.get("duration_s")})
    if record.relauto is not None:
        result["relauto"] = dict(record.relauto)
    end_notes(record, state, label, last_now, keepup)
    result["notes"] = record.notes
    abnormal = record.abnormal_ends
    result["incomplete"] = state != Step.FINISH or bool(abnormal)
    result["end"] = ("finished" if state == Step.FINISH and not abnormal
                     else abnormal[0] if abnormal else "interrupted")
    result["units"] = dict(units)
    return result


def write_report(session: Any, out_dir: Path | None, log: logging.Logger) -> None:
    """The session's end, after the scan loop: the CAN-frame log closed (its trailer), then
    the report: its files in ``out_dir`` (``session_report.write_session_report``), or
    without one the summary as console lines. A failure is logged, never raised: it must
    not hide the run's outcome."""
    if session.recorder is not None:
        try:
            session.recorder.stop()  # writes the log's trailer
        except Exception:
            log.exception("autotune session: closing the CAN-frame log failed")
    if out_dir is None:
        from plc_runtime.programs.session_report import summary_text

        log.info("%s", summary_text(session.report()), extra=CONSOLE)
        return
    try:
        from plc_runtime.programs.session_report import write_session_report

        write_session_report(session, out_dir)
    except Exception:
        log.exception("autotune session: writing the report failed")


__all__ = ["SessionRecord", "worker_part", "end_notes", "session_result", "write_report"]
