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
            raise LogError(src, f"non-finite value (NaN/inf) in column {name} at sample {bad[0]}")
    if n < MIN_SAMPLES:
        raise LogError(src, f"too few samples: {n} (need at least {MIN_SAMPLES})")
    dt = np.diff(exp.t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise LogError(src, f"time not increasing at sample {k} (t={float(exp.t[k])!r} after "
                            f"{float(exp.t[k - 1])!r})")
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
    n = int(np.floor((exp.t[-1] - exp.t[0]) / h + 1e-9)) + 1
    t = exp.t[0] + h * np.arange(n)
    idx = np.clip(np.searchsorted(exp.t, t, side="right") - 1, 0, exp.t.size - 1)
    u = exp.u[idx]
    y = np.interp(t, exp.t, exp.y)
    phase = None if exp.phase is None else exp.phase[idx]
    extra = {k: np.interp(t, exp.t, v) for k, v in exp.extra.items()}
    return Experiment(t, u, y, phase, dict(exp.meta), exp.source, extra), True
