"""The session's side of the hand-off to the identification worker.

A job is the experiment record plus what the worker is asked for (every model kind, the
tuning's certainty threshold, the true process for the ν-gap when it is known); it is
handed over without waiting (:func:`submit`) and its ticket polled in later scans.  The
answer is parsed once, where it arrives, into the typed
:class:`~identification.result.IdentifyResult` (:func:`parse_answer`).
"""

from __future__ import annotations

from typing import Any

from identification.fileio import json_safe
from identification.result import IdentifyResult, ResultError
from plc_runtime.programs.relauto import MODEL_KINDS


def identify_job(payload: dict[str, Any]) -> dict[str, Any]:
    """The worker-side job (runs in the hand-off's process): identification of one
    experiment."""
    from identification.worker import run_job

    return run_job(payload)


def submit(handoff: Any, payload: dict[str, Any]) -> Any:
    """Hand a job over without waiting: a job function for an executor-based hand-off, the
    payload alone for the spool directory (its worker identifies); None: no hand-off."""
    from plc_runtime.core.handoff import SpoolHandoff

    if handoff is None:
        return None
    if isinstance(handoff, SpoolHandoff):  # NaN -> null by the writer, off the scan
        return handoff.submit(payload, prepare=json_safe)
    return handoff.submit(identify_job, payload)


def experiment_job(experiment: dict[str, Any], threshold_ms: float,
                   true_model: Any) -> dict[str, Any]:
    """The identification job of a whole experiment record."""
    payload = dict(experiment)
    payload["models"] = list(MODEL_KINDS)
    payload["threshold_ms"] = threshold_ms
    if true_model is not None:
        payload["true_model"] = list(true_model)
    return payload


def parse_answer(ticket: Any) -> tuple[dict[str, Any], IdentifyResult]:
    """(the worker's result, the same typed) of a ticket that is done and ok; ResultError
    for a result of the wrong shape (e.g. a spool worker's ``"result": null``)."""
    result = ticket.result()
    return result, IdentifyResult.from_dict(result)


__all__ = ["identify_job", "submit", "experiment_job", "parse_answer", "ResultError"]
