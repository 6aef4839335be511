"""RelAuto's side of the hand-off: each checkpoint's record to the worker, answers polled.

The ``RelAuto`` design (function_blocks/sequencer.py) keeps relaying; every crossing from
the second on completes a RelK record (``checkpoint`` = K). A program that runs it hands
that record to the identification worker through the non-blocking hand-off and polls the
ticket in later scans; each answer is parsed once into the hand-off's typed
``IdentifyResult``. The first answer whose *tuning* is certain
(``certainty.tuning.certain``: the suggested PI keeps M_s <= ``threshold_ms`` on every
model of the uncertainty set, ``identification.tuning_certainty``) sets the block's
``certain`` input, and the block ends the experiment DONE in that scan. The model's own
ν-gap certainty is reported beside it and does not stop the experiment: a safe tuning
needs far less model than a bound within 0.10 x the chordal scale.

No confirming checkpoint: the set is calibrated per checkpoint so that the first certain
answer is already safe (measured with ``benchmarks/tuning_certainty_calibration.py``, 133
processes, sigma 0.01, seed 0: stopping at the first certain answer takes a median 0.68 of
the classic tuner's time, the suggested PI meets M_s <= 1.6 and load IAE <= 1.1 x
AMIGO-from-truth in 99.2 % of the cases and its M_s on the truth is at most 1.54; waiting
for the previous checkpoint to be certain too takes 1.00 for the same 99.2 %). ``CONFIRM``
switches the confirmation on: each job carries the last answer received
(``IdentifyResult.previous_for_next``) and the result says whether the two chosen
models lie within the sum of their ν-gap bounds (``agreement``, reported either way);
with ``CONFIRM`` a certain answer stops only when they do. Nothing here waits: a worker
that never answers only means that the block's own limits (``auto_time_limit``,
``auto_max_switches``, ``timeout``) end the experiment.

Two programs use it: the ``experiment`` program of the batch (every checkpoint submitted)
and the ``autotune_session`` (``one_in_flight``: a checkpoint reached while the worker is
still busy with the previous one is skipped and counted; the next one carries more data,
and the worker's queue never grows behind the scan).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from identification.result import IdentifyResult, ResultError

__all__ = ["CONFIRM", "MODEL_KINDS", "CheckpointWatch", "checkpoint_payload"]

CONFIRM = False  # True: a certain answer must also agree with the previous one

# The models every job asks the worker for: all of ``identification.models.KINDS`` (the
# paper's three and TOZTD), spelled out so that importing a program pulls in no numpy/scipy
# (a test checks that the two agree).
MODEL_KINDS = ("fotd", "sotd", "soztd", "toztd")


def checkpoint_payload(tuner: Any, true_model: Any,
                       previous: dict[str, Any] | None = None,
                       threshold_ms: float | None = None) -> dict[str, Any]:
    """The record so far (a complete RelK record) as an identification job; ``previous``:
    the last answer's chosen model and bound, for the worker's ``agreement``;
    ``threshold_ms``: the tuning's certainty threshold (None: the worker's default)."""
    payload: dict[str, Any] = tuner.experiment()
    payload["meta"]["duration_s"] = tuner.elapsed_s
    payload["models"] = list(MODEL_KINDS)
    if threshold_ms is not None:
        payload["threshold_ms"] = float(threshold_ms)
    if true_model is not None:
        payload["true_model"] = list(true_model)
    if previous is not None:
        payload["previous"] = previous
    return payload


def _bound(cert: Any) -> float | None:
    b = cert.get("nugap_bound") if isinstance(cert, dict) else None
    return float(b) if isinstance(b, (int, float)) and math.isfinite(b) else None


def _threshold(cert: Any) -> float | None:
    """The threshold the bound was compared with (the identification scales it with the
    plant's chordal scale: ``identification.certainty.certainty``)."""
    b = cert.get("threshold") if isinstance(cert, dict) else None
    return float(b) if isinstance(b, (int, float)) and math.isfinite(b) else None


def _tuning_field(cert: Any, key: str) -> float | None:
    tuning = cert.get("tuning") if isinstance(cert, dict) else None
    v = tuning.get(key) if isinstance(tuning, dict) else None
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


class CheckpointWatch:
    """Submit RelAuto checkpoints, poll their tickets, remember the first answer whose
    tuning is certain.

    ``submit(handoff, payload) -> ticket | None`` hands one job over (never waits);
    ``scan(handoff, tuner, now)`` is called once per scan *before* the tuner runs, so a
    certain answer stops the experiment in the scan it arrives, and once more after it
    (``submit_new``) to hand over a checkpoint the tuner completed in this scan.
    """

    def __init__(self, submit: Callable[[Any, dict[str, Any]], Any], true_model: Any = None,
                 *, one_in_flight: bool = False, threshold_ms: float | None = None) -> None:
        self._submit = submit
        self.true_model = true_model
        self.threshold_ms = threshold_ms
        self.one_in_flight = one_in_flight
        # (checkpoint, submitted at, ticket, the answer its job carried as ``previous``)
        self.tickets: list[tuple[int, float, Any, IdentifyResult | None]] = []
        self.answers: list[dict[str, Any]] = []
        self.certain_result: dict[str, Any] | None = None
        self.certain_answer: IdentifyResult | None = None  # certain_result, typed
        self.certain_entry: dict[str, Any] | None = None
        self.submitted = 0
        self.skipped: list[int] = []  # checkpoints reached while a job was in flight
        self._checkpoint = 0
        self._last: IdentifyResult | None = None

    # --- the scan -------------------------------------------------------------------
    def poll(self, tuner: Any, now: float) -> None:
        """Collect the answers that have arrived; set ``tuner.certain`` on the first one
        whose tuning is certain. ``done()`` of a ticket never blocks in real time."""
        if not self.tickets:
            return
        pending = []
        for item in self.tickets:
            checkpoint, t_sub, ticket, given = item
            if not ticket.done():
                pending.append(item)
                continue
            self._answer(tuner, checkpoint, t_sub, now, ticket, given)
        self.tickets = pending

    def _answer(self, tuner: Any, checkpoint: int, t_sub: float, now: float,
                ticket: Any, given: IdentifyResult | None) -> None:
        entry: dict[str, Any] = {"checkpoint": checkpoint, "submitted_s": t_sub,
                                 "returned_s": now, "certain": False}
        result = ticket.result() if ticket.ok else None
        try:
            answer = IdentifyResult.from_dict(result) if ticket.ok else None
        except ResultError as exc:
            answer = None
            entry["error"] = f"malformed worker result: {exc}"
        if answer is not None and isinstance(result, dict):
            cert = answer.certainty
            entry["certainty"] = cert.to_dict() if cert is not None else None
            entry["certain"] = answer.tuning_certain
            entry["result"] = result
            if entry["certain"] and CONFIRM:
                entry["certain"] = self._consistent(answer, given)
            self._last = answer
            if entry["certain"] and self.certain_result is None:
                self.certain_result = result
                self.certain_answer = answer
                self.certain_entry = entry
                tuner.certain = True
        elif "error" not in entry:
            entry["error"] = getattr(ticket, "error", None) or "malformed worker result"
        self.answers.append(entry)

    def _consistent(self, answer: IdentifyResult, given: IdentifyResult | None) -> bool:
        """The worker found this answer's chosen model within the sum of both bounds of the
        previous answer's, and that previous answer is the one received just before."""
        return (self._last is not None and given is self._last
                and answer.agreement is not None and answer.agreement.agrees)

    def submit_new(self, handoff: Any, tuner: Any, now: float) -> None:
        """Hand over the checkpoint the tuner completed in this scan, if any."""
        k = int(getattr(tuner, "checkpoint", 0) or 0)
        if k == self._checkpoint:
            return
        self._checkpoint = k
        if handoff is None or self.certain_result is not None:
            return
        if self.one_in_flight and self.tickets:
            self.skipped.append(k)
            return
        given = self._last
        previous = given.previous_for_next() if given is not None else None
        ticket = self._submit(handoff, checkpoint_payload(tuner, self.true_model, previous,
                                                          self.threshold_ms))
        if ticket is not None:
            self.submitted += 1
            self.tickets.append((k, now, ticket, given if previous is not None else None))

    # --- after the experiment --------------------------------------------------------
    def abandon(self) -> list[int]:
        """The experiment has ended: stop waiting for the answers still out (cancelled
        where the hand-off can); returns their checkpoints, for the report."""
        left = [k for k, _, _, _ in self.tickets]
        for _, _, ticket, _ in self.tickets:
            cancel = getattr(ticket, "cancel", None)
            if cancel is not None:
                try:
                    cancel()
                except Exception:  # noqa: BLE001 - a ticket that cannot cancel is left alone
                    pass
        self.tickets = []
        return left

    def summary(self) -> list[dict[str, Any]]:
        """One line per answer for result.json: checkpoint, times, the tuning's worst M_s
        and its threshold, the model's ν-gap bound and threshold, certain, error."""
        rows = []
        for e in self.answers:
            cert = e.get("certainty")
            row: dict[str, Any] = {"checkpoint": e["checkpoint"],
                                   "submitted_s": e["submitted_s"],
                                   "returned_s": e["returned_s"], "certain": e["certain"],
                                   "model": cert.get("model") if isinstance(cert, dict) else None,
                                   "worst_ms": _tuning_field(cert, "worst_ms"),
                                   "threshold_ms": _tuning_field(cert, "threshold_ms"),
                                   "nugap_bound": _bound(cert),
                                   "threshold": _threshold(cert)}
            if "error" in e:
                row["error"] = e["error"]
            rows.append(row)
        return rows
