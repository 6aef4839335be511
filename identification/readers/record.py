"""Is the record what it claims to be?  Its status, and held (frozen) samples.

:func:`check_record` runs at the reader boundary (``read_log``), after the gap rule, before
any identification.  It returns :class:`RecordFlag` s; ``read_log`` refuses a flagged
record with :class:`FlaggedRecord` (a :class:`LogError`: exit 2, the reasons, no result
written) unless the caller accepts the flags.

**Status** (what the log says about how the experiment ended):

- ``record_aborted``: the experiment aborted (CAN log: its END event carries the abort
  mark and the ``abort_reason`` text; CSV: the meta sidecar says ``"aborted": true`` and
  ``abort_reason``).  Its samples end where the abort caught the fault: they describe a
  broken loop, not the process.
- ``record_incomplete``: the experiment did not end (CAN log without its END event, read
  with ``allow_incomplete``; CSV whose meta says neither ``done`` nor ``aborted``).

A log without such meta (a historian export) has no status and is judged on its samples.

**Held samples** (``held_samples``): a live measurement moves: noise, quantisation and the
process make consecutive samples differ, except when the sensor, the module or the bus
stops and the last value is held (a module killed mid-experiment leaves a tail of
identical samples).  A run of identical samples is refused when the record's own repeat
statistics make it improbable:

- every pair of consecutive samples outside the longest judged run is one trial; a
  *start* is a pair of equal samples after an unequal one, a *continuation* an equal pair
  after an equal one.  Their rates, with Laplace's rule of succession (one pseudo-event
  of each outcome, so a rate never seen is neither 0 nor 1): p = (starts + 1) / (pairs
  after an unequal pair + 2), c = (continuations + 1) / (pairs after an equal pair + 2).
  This is a first-order Markov model of "the sample repeats": quantisation makes repeats
  frequent and c tells how long they last (a slow, coarsely quantised signal dwells on a
  level, and c is high); float noise makes them absent (c = 1/2 from the pseudo-counts);
- the chance that a run of L or more identical samples starts at one of the n pairs of a
  live record is at most n · p · c^(L-2); the run is refused when that is below
  :data:`HELD_FALSE_ALARM` (1e-4: one false alarm in ten thousand records by the model's
  own account), when L >= :data:`MIN_HELD_RUN`, and when it is at least
  :data:`DWELL_FACTOR` (2) times the longest other run of the record.  The last rule
  covers what one pooled c cannot: a slow, coarsely quantised signal dwells longer on the
  levels at its turning points than elsewhere, so live runs come in a range of lengths and
  the record's own longest ones show how long a live dwell gets.  In a float record with
  noise (no repeats) of 500 to 2,000 samples L* is 15 to 16: a value held over a few scans
  (a CAN input bridged until its timeout) passes, a 65-sample frozen tail does not; in a
  record quantised to its noise level (q = σ) L* is about 12, at q = 2 σ about 36; where
  quantisation dwarfs the noise (q = 5 σ) L* is twice the longest live dwell (about 190
  on the AMIGO batch), and a shorter frozen tail is not told from a dwell: the noise does
  not allow it.
- a run that starts before u first changes is not judged: a plant at rest is exactly
  constant without measurement noise (a noise-free simulation), or stays on one level of
  a quantisation coarser than its noise, until the excitation reaches it, and nothing in
  the record says how long that takes.

``benchmarks/record_check.py`` measures the false-alarm rate on the AMIGO batch records
(noisy, noise-free and quantised) and the detection of frozen tails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import LogError
from ..experiment import Experiment

HELD_FALSE_ALARM = 1e-4
"""The model probability below which a run of identical samples is called held."""
MIN_HELD_RUN = 5
"""Shortest run ever called held (samples): shorter holds are ordinary bus jitter."""
DWELL_FACTOR = 2
"""A held run is at least this many times the record's longest other run."""

STATUS_CODES = ("record_aborted", "record_incomplete")
HELD_CODE = "held_samples"


@dataclass(frozen=True)
class RecordFlag:
    """One reason a record must not be identified as if it were sound."""

    code: str
    message: str

    def as_dict(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}


@dataclass(frozen=True)
class HeldRun:
    """The longest judged run of identical samples and the statistics that judge it."""

    start: int          # index of its first sample
    length: int         # samples in the run
    t_start: float      # time of its first sample, s
    value: float
    tail: bool          # the run reaches the last sample
    threshold: int      # the shortest run the record's statistics call held
    probability: float  # n · p · c^(L-2): the model chance of such a run in a live record
    p_start: float
    p_continue: float

    @property
    def held(self) -> bool:
        return self.length >= self.threshold

    def as_dict(self) -> dict[str, Any]:
        return {"start_sample": self.start, "samples": self.length, "t_start": self.t_start,
                "value": self.value, "tail": self.tail, "threshold": self.threshold,
                "probability": self.probability, "p_start": self.p_start,
                "p_continue": self.p_continue}


class FlaggedRecord(LogError):
    """A record refused for its status or its samples; ``flags`` says why."""

    def __init__(self, path: str, flags: list[RecordFlag]) -> None:
        self.flags = list(flags)
        super().__init__(path, "record refused: " + "; ".join(f.message for f in flags)
                         + " (--accept-flagged identifies it anyway)")


def _runs(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start indices and lengths of the maximal runs of identical consecutive samples."""
    change = np.flatnonzero(y[1:] != y[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [y.size]))
    return starts, ends - starts


def held_threshold(n_pairs: int, p_start: float, p_continue: float,
                   false_alarm: float = HELD_FALSE_ALARM) -> int:
    """The shortest run L with n · p · c^(L-2) < ``false_alarm`` (at least MIN_HELD_RUN)."""
    lead = n_pairs * p_start
    if lead < false_alarm:
        return MIN_HELD_RUN
    if p_continue >= 1.0:
        return 2**62
    extra = math.log(false_alarm / lead) / math.log(p_continue)
    return max(MIN_HELD_RUN, 2 + math.floor(extra) + 1)


def excitation_start(u: np.ndarray) -> int:
    """Index of the first sample whose u differs from the first one (u.size: never)."""
    moved = np.flatnonzero(u != u[0])
    return int(moved[0]) if moved.size else int(u.size)


def longest_run(exp: Experiment, false_alarm: float = HELD_FALSE_ALARM) -> HeldRun | None:
    """The longest run of identical y samples that starts once u has moved, judged against
    the repeat statistics of the rest of the record (module doc); None when the record has
    fewer than 3 samples or no such run of 2 or more."""
    y = np.asarray(exp.y, dtype=float)
    if y.size < 3:
        return None
    starts, lengths = _runs(y)
    first = max(1, excitation_start(np.asarray(exp.u, dtype=float)))
    judged = np.flatnonzero((starts >= first) & (lengths >= 2))
    if judged.size == 0:
        return None
    k = int(judged[np.argmax(lengths[judged])])
    start, length = int(starts[k]), int(lengths[k])
    eq = y[1:] == y[:-1]
    use = np.ones(eq.size, dtype=bool)
    use[start:start + length - 1] = False       # the run's own pairs
    prev_eq = np.concatenate(([False], eq[:-1]))
    prev_use = np.concatenate(([False], use[:-1]))
    trials = use & prev_use
    starts_n = int(np.count_nonzero(trials & eq & ~prev_eq))
    after_unequal = int(np.count_nonzero(trials & ~prev_eq))
    cont_n = int(np.count_nonzero(trials & eq & prev_eq))
    after_equal = int(np.count_nonzero(trials & prev_eq))
    p_start = (starts_n + 1) / (after_unequal + 2)
    p_continue = (cont_n + 1) / (after_equal + 2)
    n_pairs = int(np.count_nonzero(use)) + length - 1
    others = np.delete(lengths, k)
    longest_other = int(others.max()) if others.size else 1
    threshold = max(held_threshold(n_pairs, p_start, p_continue, false_alarm),
                    DWELL_FACTOR * longest_other)
    prob = min(1.0, n_pairs * p_start * p_continue ** max(0, length - 2))
    t = np.asarray(exp.t, dtype=float)
    return HeldRun(start, length, float(t[start]), float(y[start]),
                   start + length == y.size, threshold, prob, p_start, p_continue)


def _status_flags(meta: dict[str, Any]) -> list[RecordFlag]:
    reason = str(meta.get("abort_reason") or "").strip()
    if meta.get("aborted") is True:
        why = f": {reason}" if reason else " (no reason recorded)"
        return [RecordFlag("record_aborted", f"the experiment aborted{why}; its samples "
                                             "end on the fault, not on the process")]
    if meta.get("complete") is False:
        return [RecordFlag("record_incomplete", "the log ends inside the experiment (no END "
                                                "event): the record was cut")]
    if meta.get("done") is False:
        return [RecordFlag("record_incomplete", "the experiment did not finish (meta: done "
                                                "false, not aborted)")]
    return []


def held_flag(run: HeldRun, h: float) -> RecordFlag:
    where = (f"the record ends in {run.length} identical samples (y = {run.value:.6g}) from "
             f"t = {run.t_start:.6g} s (sample {run.start}): a frozen tail"
             if run.tail else
             f"y holds {run.length} identical samples (y = {run.value:.6g}) from "
             f"t = {run.t_start:.6g} s (sample {run.start}) to t = "
             f"{run.t_start + (run.length - 1) * h:.6g} s")
    return RecordFlag(HELD_CODE, f"{where}; this record's noise allows at most "
                                 f"{run.threshold - 1} (the sensor or its I/O stopped?)")


def check_record(exp: Experiment) -> list[RecordFlag]:
    """The record's flags: its status from the meta, then held samples (module doc)."""
    flags = _status_flags(exp.meta)
    run = longest_run(exp)
    if run is not None:
        exp.meta["held_run"] = run.as_dict()
        if run.held:
            flags.append(held_flag(run, exp.h))
    return flags


def apply_record_check(exp: Experiment, accept: frozenset[str] | set[str] = frozenset()
                       ) -> Experiment:
    """Check the record; raise :class:`FlaggedRecord` for a flag whose code is not in
    ``accept`` (``"*"`` accepts every flag).  Accepted flags go to meta
    ``record_flags``, the status to meta ``record_status``."""
    flags = check_record(exp)
    codes = {f.code for f in flags}
    exp.meta["record_status"] = ("aborted" if "record_aborted" in codes else
                                 "incomplete" if "record_incomplete" in codes else
                                 "held" if HELD_CODE in codes else "ok")
    refused = [f for f in flags if "*" not in accept and f.code not in accept]
    if refused:
        raise FlaggedRecord(exp.source or "<memory>", refused)
    exp.meta["record_flags"] = [f.as_dict() for f in flags]
    return exp


__all__ = ["HELD_FALSE_ALARM", "MIN_HELD_RUN", "DWELL_FACTOR", "STATUS_CODES", "HELD_CODE",
           "RecordFlag", "HeldRun", "FlaggedRecord", "held_threshold", "excitation_start",
           "longest_run", "check_record", "held_flag", "apply_record_check"]
