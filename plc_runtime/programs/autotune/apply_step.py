"""The session's IDENTIFY and CONFIRM steps: the worker's answer, the suggestion, its
application.

IDENTIFY polls the ticket of the experiment's job (:func:`identify_outcome`): the answer is
parsed once, where it arrives, into the typed ``IdentifyResult``; a missing hand-off, a
timeout, a worker error or a malformed result ends the session with the previous
parameters. CONFIRM takes the suggestion (:func:`suggestion`: finite, positive K and Ti,
Td >= 0, or none) and applies it at once or on the operator's confirmation, a rising edge
of the confirm variable (:class:`RisingEdge`) or the faceplate's accept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from identification.result import IdentifyResult
from plc_runtime.programs.autotune.handoff import ResultError, parse_answer
from plc_runtime.programs.autotune.params import SessionParams
from plc_runtime.programs.autotune.report import SessionRecord
from plc_runtime.programs.autotune.steps import EndEarly, Next, Transition


@dataclass(frozen=True)
class Identified:
    """IDENTIFY's good outcome: the worker's result, and the same typed."""

    result: dict[str, Any]
    answer: IdentifyResult


def identify_outcome(ticket: Any, waited_s: float, timeout_s: float
                     ) -> Identified | EndEarly | None:
    """What the identification's ticket says this scan (None: not done, keep waiting)."""
    if ticket is None:
        return EndEarly("no hand-off", "no hand-off configured: the experiment was not "
                                       "identified")
    if not ticket.done():
        if waited_s > timeout_s:
            return EndEarly("identification timeout",
                            f"no identification result within {timeout_s:g} s (is the worker "
                            "running?); previous parameters kept")
        return None
    if not ticket.ok:
        return EndEarly(f"worker error: {ticket.error}",
                        f"identification failed: {ticket.error}; previous parameters kept")
    try:  # the hand-off's boundary: parsed once (e.g. a spool worker's "result": null)
        result, answer = parse_answer(ticket)
    except ResultError as exc:
        return EndEarly("worker error: malformed result",
                        f"identification failed: {exc}; previous parameters kept")
    return Identified(result, answer)


def _classic_suggestion(classic: dict[str, Any], rule: str, kind: str
                        ) -> dict[str, Any] | None:
    # AMIGO's ultimate-point rule needs K_p, which a symmetric relay rarely gives: the
    # block then falls back to Ziegler-Nichols ("rule" says which was used).
    rules = classic.get(rule) or {"pi": classic.get("pi"), "pid": classic.get("pid")}
    params = rules.get(kind)
    if not isinstance(params, dict):
        return None
    out: dict[str, Any] = {"K": params.get("K"), "Ti": params.get("Ti"),
                           "Td": params.get("Td", 0.0) or 0.0}
    if "b" in params and params["b"] is not None:
        out["b"] = params["b"]
    return out


def _worker_suggestion(answer: IdentifyResult | None, kind: str) -> dict[str, Any] | None:
    suggested = answer.tuning if answer is not None else None
    t = suggested.get(kind) if suggested is not None else None
    if t is None:
        return None
    out: dict[str, Any] = {"K": t.K, "Ti": t.Ti, "Td": t.Td}
    if t.raw.get("b") is not None:
        out["b"] = t.b
    return out


def suggestion(label: str, kind: str, classic_rule: str, classic: dict[str, Any],
               answer: IdentifyResult | None) -> dict[str, float] | None:
    """The parameters to apply (K, Ti, Td and, where the rule gave one, b), or None where
    the suggestion is missing or implausible; ``classic``: the baseline's result."""
    out = (_classic_suggestion(classic, classic_rule, kind) if label == "classic"
           else _worker_suggestion(answer, kind))
    if out is None:
        return None
    ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in out.values())
    if not ok or out["K"] <= 0 or out["Ti"] <= 0 or out["Td"] < 0:
        return None
    return out


class RisingEdge:
    """A confirmation is a rising edge of the confirm variable during the step: a TRUE left
    over from an earlier confirmation must not approve new parameters."""

    def __init__(self) -> None:
        self._low: bool | None = None  # the variable seen FALSE in this step

    def reset(self) -> None:
        self._low = None

    def rising(self, level: bool) -> bool:
        if self._low is None:
            self._low = not level
        edge = level and self._low
        if not level:
            self._low = True
        return edge


def confirm_outcome(label: str, params: SessionParams, record: SessionRecord,
                    requests: Any, edge: RisingEdge, level: bool, waited_s: float
                    ) -> dict[str, float] | EndEarly | None:
    """CONFIRM this scan: the parameters to apply now, the end of the session (no
    plausible suggestion, rejected, not confirmed in time) or None (keep waiting).
    ``requests``: the operator's (accept, reject); ``level``: the confirm variable."""
    suggested = suggestion(label, params.tuning, params.classic_rule,
                           record.results.get("classic", {}), record.answer)
    if suggested is None:
        return EndEarly("no plausible suggestion", f"{label}: no plausible "
                                                   f"{params.tuning.upper()} suggestion; "
                                                   "previous parameters kept")
    if params.apply != "confirm":
        return suggested
    if requests.take("reject"):
        return EndEarly("rejected by the operator", f"{label}: suggestion rejected by the "
                                                    "operator; previous parameters kept")
    if edge.rising(level) or requests.take("accept"):
        return suggested
    if waited_s > params.confirm_timeout:
        return EndEarly("not confirmed", f"{label}: not confirmed within "
                                         f"{params.confirm_timeout} s; previous parameters "
                                         "kept")
    return None


def set_parameters(pid: Any, old: dict[str, float], params: dict[str, float]) -> None:
    """Parameter change through the PID's inputs (the block makes it bumpless); a key the
    suggestion lacks takes the old value (Td 0, b 1 without one)."""
    for key in ("K", "Ti", "Td", "b"):
        setattr(pid, key, params.get(key, old.get(key, 0.0 if key == "Td" else 1.0)))


class ApplySteps:
    """IDENTIFY and CONFIRM of one session: the identification job's ticket, the confirm
    variable's edge; the answer and the applied parameters go to the ``record``."""

    def __init__(self, params: SessionParams, record: SessionRecord) -> None:
        self.params, self.record = params, record
        self.ticket: Any = None
        self.edge = RisingEdge()

    def identify(self, waited_s: float) -> Transition:
        out = identify_outcome(self.ticket, waited_s, self.params.identify_timeout)
        if not isinstance(out, Identified):
            return out
        self.record.answer = out.answer
        self.record.results["new"] = out.result
        return Next(f"best model {out.answer.best}")

    def confirm(self, label: str, requests: Any, level: bool, waited_s: float, pid: Any,
                old: dict[str, float], recorder: Any) -> Transition:
        """CONFIRM's scan (:func:`confirm_outcome`); the suggestion applied to ``pid`` when
        it is time (and sent to the CAN log's ``recorder``)."""
        out = confirm_outcome(label, self.params, self.record, requests, self.edge, level,
                              waited_s)
        if not isinstance(out, dict):
            return out
        self.record.results.setdefault(label, {})["applied"] = out
        if label != "classic" and recorder is not None:
            recorder.tuning_result({"b": 1.0, **out})
        set_parameters(pid, old, out)
        return Next("applied " + ", ".join(f"{k}={v:.4g}" for k, v in out.items()))


__all__ = ["Identified", "identify_outcome", "suggestion", "RisingEdge", "confirm_outcome",
           "set_parameters", "ApplySteps"]
