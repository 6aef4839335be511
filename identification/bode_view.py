"""What a Bode plot of identified models shows: the band the experiment excited, the models
with their degenerate parts folded away, and the phase unwrapped.

One implementation for every Bode plot of the product (the faceplate's, ``bode.png``, the
replay figure), so that they agree:

* :func:`excited_band`: about a decade either side of the relay's frequency (from the
  switch times of the record), capped at the Nyquist frequency; without switch times the
  models' phase-crossover frequency stands in for it.  A relay experiment says little
  about the process outside that band, and a plot running to 1e9 rad/s hides the band it
  did measure.
* :func:`fold_degenerate`: a real pole or zero (or a complex pair) whose time constant is
  below :data:`FOLD_RATIO` of the sampling interval cannot have been seen in the record
  (its corner frequency is beyond three times the Nyquist frequency); it is replaced by its
  static value, so the static gain and every in-band value stay as they were, and the plot
  is not stretched by it (a 1e-7 s lag: 1e7 rad/s on the axis, -90 degrees more phase).
* :func:`bode_curve`: the magnitude and the continuous phase, the sum of each pole's and
  zero's own angle (no 2 pi jumps to unwrap, the low-frequency phase of an integrator or a
  negative gain correct), minus the delay's omega L.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .models import Model

FOLD_RATIO = 0.1
"""A pole or zero with a time constant below this fraction of the sampling interval is
degenerate: folded away before drawing."""
DECADES = 1.0
"""The band spans this many decades either side of the relay's frequency."""
POINTS = 200


@dataclass(frozen=True)
class Band:
    """The frequency band of a Bode plot (rad/s) and where its centre came from."""

    w_lo: float
    w_hi: float
    w_centre: float
    source: str  # "relay" (the record's switch times) or "crossover" (the models')

    def grid(self, points: int = POINTS) -> np.ndarray:
        return np.geomspace(self.w_lo, self.w_hi, points)

    def as_dict(self) -> dict[str, Any]:
        return {"w_lo": self.w_lo, "w_hi": self.w_hi, "w_centre": self.w_centre,
                "source": self.source}


@dataclass(frozen=True)
class Folded:
    """A model as drawn, with what was folded away (for a note beside the plot)."""

    model: Model
    notes: list[str] = field(default_factory=list)


def relay_frequency(switch_times: Sequence[float] | None,
                    t_period: Any = None) -> float | None:
    """The relay's oscillation frequency (rad/s): 2 pi over the median full period (switch
    k to switch k + 2) of the later half of the record (after the exponential start); with
    fewer than three switches pi over the half-period (the record's ``t_period``, the
    longest interval between switches, else the one interval); None without either."""
    try:  # a record's meta may hold anything: what is not a list of numbers is no help
        t = np.asarray([float(v) for v in switch_times or ()], dtype=float)
    except (TypeError, ValueError):
        t = np.empty(0)
    t = t[np.isfinite(t)]
    if not (isinstance(t_period, (int, float)) and not isinstance(t_period, bool)):
        t_period = None
    if t.size >= 3:
        periods = t[2:] - t[:-2]
        period = float(np.median(periods[len(periods) // 2:]))
        return 2 * math.pi / period if period > 0 else None
    half = t_period if t_period is not None and math.isfinite(t_period) else (
        float(t[1] - t[0]) if t.size == 2 else None)
    return math.pi / half if half is not None and half > 0 else None


def _crossover(models: Iterable[Model]) -> float | None:
    for m in models:
        try:
            _ku, wu = m.ultimate()
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            continue
        if math.isfinite(wu) and wu > 0:
            return float(wu)
    return None


def excited_band(switch_times: Sequence[float] | None = None, *, h: float | None = None,
                 models: Iterable[Model] = (), decades: float = DECADES,
                 t_period: Any = None) -> Band:
    """The band to draw: ``decades`` either side of the relay's frequency
    (:func:`relay_frequency`), else of the first model's phase crossover, else of 0.1 rad/s;
    the top capped at the Nyquist frequency pi/h when the sampling interval is known."""
    w = relay_frequency(switch_times, t_period)
    source = "relay"
    if w is None:
        w, source = _crossover(models), "crossover"
    if w is None:
        w, source = 0.1, "default"
    lo, hi = w / 10 ** decades, w * 10 ** decades
    if h is not None and h > 0 and math.isfinite(h):
        hi = min(hi, math.pi / h)
        lo = min(lo, hi / 10)
    return Band(lo, hi, w, source)


def _fold_roots(roots: np.ndarray, limit: float) -> tuple[np.ndarray, complex, list[float]]:
    """(kept roots, the product of -root over the folded ones, their time constants)."""
    kept, scale, folded = [], complex(1.0), []
    for r in roots:
        if abs(r) > limit:
            scale *= -r
            folded.append(1.0 / abs(r))
        else:
            kept.append(r)
    return np.asarray(kept, dtype=complex), scale, folded


def fold_degenerate(model: Model, h: float | None, ratio: float = FOLD_RATIO,
                    name: str | None = None) -> Folded:
    """``model`` without the poles and zeros faster than ``ratio`` * ``h`` (see the module
    doc); each replaced by its static value, so P(0) and the in-band response are kept.
    Unchanged when ``h`` is unknown or nothing is that fast.  The notes name the model
    ``name`` (else its kind)."""
    if h is None or not (h > 0 and math.isfinite(h)):
        return Folded(model)
    limit = 1.0 / (ratio * h)
    num = np.trim_zeros(np.asarray(model.num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(model.den, dtype=float), "f")
    if num.size == 0 or den.size == 0:
        return Folded(model)
    zeros, zscale, zfold = _fold_roots(np.roots(num), limit)
    poles, pscale, pfold = _fold_roots(np.roots(den), limit)
    if not zfold and not pfold:
        return Folded(model)
    new_num = (num[0] * zscale * np.poly(zeros)).real if zeros.size else \
        np.array([(num[0] * zscale).real])
    new_den = (den[0] * pscale * np.poly(poles)).real if poles.size else \
        np.array([(den[0] * pscale).real])
    lead = new_den[0]
    label = (name or model.kind or "model").upper()
    notes = [f"{label}: a {what} of {tc:.3g} s (below {ratio:g} of h = {h:g} s) folded away"
             for what, tcs in (("lag", pfold), ("zero", zfold)) for tc in tcs]
    folded = Model(tuple(float(c) for c in new_num / lead),
                   tuple(float(c) for c in new_den / lead), model.delay, model.kind)
    return Folded(folded, notes)


def bode_curve(model: Model, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(|P(jw)|, continuous phase in degrees, the delay included) on the grid ``w`` > 0."""
    w = np.asarray(w, dtype=float)
    num = np.trim_zeros(np.asarray(model.num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(model.den, dtype=float), "f")
    jw = 1j * w
    phase = np.zeros_like(w)
    for z in np.roots(num) if num.size > 1 else ():
        phase += np.angle(jw - z)
    for p in np.roots(den) if den.size > 1 else ():
        phase -= np.angle(jw - p)
    if num.size and den.size and num[0] * den[0] < 0:
        phase -= math.pi  # a negative gain: 180 degrees below
    mag = np.abs(model.freqresp(w))
    return mag, np.degrees(phase - w * model.delay)


def bode_view(models: dict[str, Model], *, h: float | None = None,
              switch_times: Sequence[float] | None = None, t_period: Any = None,
              points: int = POINTS) -> dict[str, Any]:
    """Every model's Bode data as drawn: the band (:func:`excited_band`, centred by the
    first model when there are no switch times), each model folded (:func:`fold_degenerate`)
    with its notes, ``{"band": {...}, "curves": {name: {"w", "mag", "phase_deg",
    "folded"}}}`` (plain lists: JSON)."""
    folded = {name: fold_degenerate(m, h, name=name) for name, m in models.items()}
    band = excited_band(switch_times, h=h, models=[f.model for f in folded.values()],
                        t_period=t_period)
    w = band.grid(points)
    curves = {}
    for name, f in folded.items():
        mag, phase = bode_curve(f.model, w)
        curves[name] = {"w": [float(v) for v in w], "mag": [float(v) for v in mag],
                        "phase_deg": [float(v) for v in phase], "folded": f.notes}
    return {"band": band.as_dict(), "curves": curves}


__all__ = ["FOLD_RATIO", "DECADES", "POINTS", "Band", "Folded", "relay_frequency",
           "excited_band", "fold_degenerate", "bode_curve", "bode_view"]
