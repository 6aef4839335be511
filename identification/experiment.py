"""The experiment record the identification works on, and its validation.

An :class:`Experiment` holds the sampled time ``t`` (s), the controller output ``u`` (held
constant over [t_k, t_k+1): zero-order hold, as the PLC writes it) and the measured ``y``,
plus optional per-sample ``phase`` labels and ``extra`` columns, and the sequencer's
``meta`` dict (h, y0, noise_sigma, switch_times, t_period, design...).

:func:`validate` checks what the fit needs and raises :class:`LogError` naming the problem:
too few samples, NaN/inf values, time not strictly increasing, no excitation (constant u).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import LogError

MIN_SAMPLES = 20
"""Fewer samples than this cannot determine a second-order model with delay and offset."""

JITTER_TOLERANCE = 0.01
"""Relative spread of the sampling interval accepted as uniform (else resampled, reported)."""

MAX_SAMPLES = 2_000_000
"""Most samples identified from; a longer log is refused before it is fitted.

Why this number: the identification's time and memory grow linearly with the record
beyond ``identification.fit.FIT_SAMPLES`` (the search runs on a decimated copy; the
polish, the uncertainty's Jacobian and the metrics touch every sample), measured about
3 s and 0.5 GB peak per million samples on one core (BENCHMARKS.md, section
"Identification speed"). Two million samples (5.5 hours at 10 ms, 23 days at 1 s) keep one
identification within about 10 s and 1 GB, the budget of a worker beside a PLC; a longer
log is better cut to the experiment than fitted whole."""

MAX_ABS_VALUE = 1e12
"""|u| or |y| beyond this is not a measurement but a damaged sample (3.4e38 = float32 max)."""

H_RANGE = (1e-6, 86_400.0)
"""Plausible sampling interval in seconds: 1 us to one day (a t scaled by 1e-300 is not)."""

MAX_GAP_STEPS = 5.0
"""A time step longer than this many sampling intervals is a gap (missing samples)."""


@dataclass
class Experiment:
    """One identification experiment (numpy arrays, SI units, t from the experiment start)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    phase: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.u = np.asarray(self.u, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        if self.phase is not None:
            self.phase = np.asarray(self.phase)

    @property
    def samples(self) -> int:
        return int(self.t.size)

    @property
    def h(self) -> float:
        """Sampling period: the median time step (the sequencer's meta h when uniform)."""
        return float(np.median(np.diff(self.t)))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<memory>") -> Experiment:
        """Build from the sequencer's ``experiment()`` dict ``{"t","u","y","phase","meta"}``."""
        if not isinstance(d, dict):
            raise LogError(source, f"experiment must be a dict, got {type(d).__name__}")
        missing = [k for k in ("t", "u", "y") if k not in d]
        if missing:
            raise LogError(source, f"missing columns: {', '.join(missing)}")
        try:
            t, u, y = (np.asarray(d[k], dtype=float).ravel() for k in ("t", "u", "y"))
        except (TypeError, ValueError) as exc:
            raise LogError(source, f"non-numeric values in t/u/y ({exc})") from None
        phase = d.get("phase")
        extra = {}
        for k, v in d.items():
            if k in ("t", "u", "y", "phase", "meta", "models", "true_model", "source"):
                continue
            try:
                arr = np.asarray(v, dtype=float).ravel()
            except (TypeError, ValueError):
                continue
            if arr.size == t.size:
                extra[k] = arr
        meta = d.get("meta") or {}
        if not isinstance(meta, dict):
            raise LogError(source, "meta must be a dict")
        exp = cls(t, u, y, None if phase is None else np.asarray(phase), dict(meta), source, extra)
        return exp


MAX_REPAIRED_FRACTION = 0.01


def repair_isolated(exp: Experiment) -> tuple[Experiment, list[int]]:
    """Fill a few non-finite y samples (a sensor glitch the sequencer held and listed in
    meta ``bad_indices``) by linear interpolation; return the experiment and their indices.

    Only when they are at most 1 % of the samples and neither the first nor the last;
    otherwise the experiment is returned unchanged and :func:`validate` rejects it.
    """
    y = exp.y
    bad = ~np.isfinite(y)
    n_bad = int(bad.sum())
    if n_bad == 0 or n_bad > MAX_REPAIRED_FRACTION * y.size or bad[0] or bad[-1]:
        return exp, []
    if not (np.all(np.isfinite(exp.t)) and np.all(np.isfinite(exp.u))):
        return exp, []
    y2 = y.copy()
    y2[bad] = np.interp(exp.t[bad], exp.t[~bad], y[~bad])
    fixed = Experiment(exp.t, exp.u, y2, exp.phase, dict(exp.meta), exp.source, exp.extra)
    return fixed, [int(i) for i in np.flatnonzero(bad)]


def validate(exp: Experiment) -> Experiment:
    """Check the experiment can be identified from; return it (raises :class:`LogError`)."""
    src = exp.source or "<memory>"
    n = exp.t.size
    if not (exp.u.size == n and exp.y.size == n):
        raise LogError(src, f"columns differ in length (t {n}, u {exp.u.size}, y {exp.y.size})")
    if n == 0:
        raise LogError(src, "no samples (empty log)")
    if exp.phase is not None and np.size(exp.phase) != n:
        raise LogError(src, f"phase column has {np.size(exp.phase)} entries for {n} samples")
    for name, arr in (("t", exp.t), ("u", exp.u), ("y", exp.y)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            why = (f" ({bad.size} of {n} samples; up to {MAX_REPAIRED_FRACTION:.0%} of y, "
                   "not the first or the last sample, is filled in by interpolation, more "
                   "is refused)") if name == "y" else ""
            raise LogError(src, f"non-finite value (NaN/inf) in column {name} at sample "
                                f"{bad[0]}{why}")
    if n < MIN_SAMPLES:
        raise LogError(src, f"too few samples: {n} (need at least {MIN_SAMPLES})")
    if n > MAX_SAMPLES:
        raise LogError(src, f"too many samples: {n} (at most {MAX_SAMPLES}; cut the log to "
                            "the experiment)")
    for name, arr in (("u", exp.u), ("y", exp.y)):
        big = np.flatnonzero(np.abs(arr) > MAX_ABS_VALUE)
        if big.size:
            k = int(big[0])
            raise LogError(src, f"implausible value {float(arr[k]):.4g} in column {name} at "
                                f"sample {k} (beyond ±{MAX_ABS_VALUE:g}: a damaged sample?)")
    dt = np.diff(exp.t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise LogError(src, f"time not increasing at sample {k} (t={float(exp.t[k])!r} after "
                            f"{float(exp.t[k - 1])!r})")
    h = float(np.median(dt))
    if not H_RANGE[0] <= h <= H_RANGE[1]:
        raise LogError(src, f"implausible sampling interval {h:.4g} s (expected "
                            f"{H_RANGE[0]:g} to {H_RANGE[1]:g} s): is the time unit right?")
    # u_k is held over [t_k, t_k+1): the last sample's u acts after the last measurement
    u_acting = exp.u[:-1]
    if np.ptp(u_acting) <= 1e-12 * max(1.0, float(np.max(np.abs(u_acting)))):
        raise LogError(src, "no excitation: u is constant (before the last sample)")
    if np.ptp(exp.y) == 0.0:
        raise LogError(src, "y is constant: the process did not respond")
    return exp


def uniform(exp: Experiment) -> tuple[Experiment, bool]:
    """Return an experiment on a uniform grid and whether it had to be resampled.

    A jittered log (CAN timestamps) is put on the grid of its median step: u is held
    (zero-order hold, as the PLC output is), y linearly interpolated.  Never silent: the
    result reports ``"resampled": true``.
    """
    dt = np.diff(exp.t)
    h = float(np.median(dt))
    if np.max(np.abs(dt - h)) <= JITTER_TOLERANCE * h:
        return exp, False
    span = (exp.t[-1] - exp.t[0]) / h
    if not span < min(MAX_SAMPLES, 2 * exp.t.size + 10):
        k = int(np.argmax(dt)) + 1
        raise LogError(exp.source or "<memory>",
                       f"time gap of {float(dt[k - 1]):.4g} s at sample {k} (t="
                       f"{float(exp.t[k - 1])!r} to {float(exp.t[k])!r}): resampling would need"
                       f" {span:.3g} samples for {exp.t.size} measured")
    n = int(np.floor(span + 1e-9)) + 1
    t = exp.t[0] + h * np.arange(n)
    idx = np.clip(np.searchsorted(exp.t, t, side="right") - 1, 0, exp.t.size - 1)
    u = exp.u[idx]
    y = np.interp(t, exp.t, exp.y)
    phase = None if exp.phase is None else exp.phase[idx]
    extra = {k: np.interp(t, exp.t, v) for k, v in exp.extra.items()}
    return Experiment(t, u, y, phase, dict(exp.meta), exp.source, extra), True


@dataclass(frozen=True)
class Gap:
    """Missing samples between sample ``index - 1`` and ``index`` (t_before -> t_after)."""

    index: int
    t_before: float
    t_after: float
    missing: int


def find_gaps(exp: Experiment, max_steps: float = MAX_GAP_STEPS) -> list[Gap]:
    """Time steps longer than ``max_steps`` sampling intervals (the median step)."""
    dt = np.diff(exp.t)
    if dt.size == 0:
        return []
    h = float(np.median(dt))
    out = []
    for k in np.flatnonzero(dt > max_steps * h):
        i = int(k) + 1
        out.append(Gap(i, float(exp.t[i - 1]), float(exp.t[i]),
                       int(round(float(dt[k]) / h)) - 1))
    return out


def missing_samples(exp: Experiment) -> int:
    """Samples missing on the median grid (steps of about 2h or more), gaps included."""
    dt = np.diff(exp.t)
    if dt.size == 0:
        return 0
    h = float(np.median(dt))
    extra = np.round(dt / h) - 1
    return int(np.sum(extra[dt > 1.5 * h]))


def segment(exp: Experiment, start: int, stop: int) -> Experiment:
    """Samples ``start:stop`` as an experiment of their own (time from their start kept)."""
    sl = slice(start, stop)
    return Experiment(exp.t[sl], exp.u[sl], exp.y[sl],
                      None if exp.phase is None else exp.phase[sl], dict(exp.meta), exp.source,
                      {k: v[sl] for k, v in exp.extra.items()})


def check_gaps(exp: Experiment, longest_segment: bool = False,
               max_steps: float = MAX_GAP_STEPS) -> Experiment:
    """Refuse a log with a gap (the first one named), or keep its longest clean segment.

    With ``longest_segment`` the experiment is cut to the longest run of samples without a
    gap, and meta ``segment`` says which samples and why; the segment must still pass
    :func:`validate`. The count of missing samples goes to meta ``missing_samples``.
    """
    src = exp.source or "<memory>"
    gaps = find_gaps(exp, max_steps)
    if not gaps:
        exp.meta.setdefault("missing_samples", missing_samples(exp))
        return exp
    if not longest_segment:
        g = gaps[0]
        more = f" (and {len(gaps) - 1} more)" if len(gaps) > 1 else ""
        raise LogError(src, f"gap in the log at sample {g.index}: t={g.t_before:.6g} to "
                            f"{g.t_after:.6g} s, about {g.missing} samples missing{more}; "
                            "refused (--longest-segment uses the longest clean part)")
    bounds = [0] + [g.index for g in gaps] + [exp.t.size]
    lengths = [(b - a, a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    _, a, b = max(lengths)
    part = segment(exp, a, b)
    part.meta["segment"] = {"start_sample": a, "stop_sample": b, "t_start": float(exp.t[a]),
                            "t_end": float(exp.t[b - 1]), "of_samples": int(exp.t.size),
                            "gaps": len(gaps),
                            "reason": f"{len(gaps)} gap(s) in the log; the longest clean segment"
                                      " is used"}
    part.meta["missing_samples"] = missing_samples(part)
    return validate(part)


__all__ = ["MIN_SAMPLES", "JITTER_TOLERANCE", "MAX_SAMPLES", "MAX_ABS_VALUE", "H_RANGE",
           "MAX_GAP_STEPS", "Experiment", "MAX_REPAIRED_FRACTION", "repair_isolated",
           "validate", "uniform", "Gap", "find_gaps", "missing_samples", "segment",
           "check_gaps"]
