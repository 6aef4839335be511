"""The notebook API of the identification: ``identify(log_or_arrays) -> Identification``.

Typed results in the manner of python-control's response objects: frozen dataclasses
with the numbers as attributes, the raw result dict (the worker's JSON) in ``.result``::

    >>> import numpy as np
    >>> from identification import identify
    >>> from plant_sim import LTIProcess
    >>> t = np.arange(0.0, 60.0, 0.1)
    >>> u = np.where(t >= 5.0, 1.0, 0.0)
    >>> y = LTIProcess([2.0], [10.0, 1.0], delay=1.5, h=0.1).simulate(u)
    >>> ident = identify((t, u, y), models=("fotd",))
    >>> fotd = ident.models["fotd"]
    >>> round(fotd.gain, 2), round(fotd.delay, 1)
    (2.0, 1.5)
    >>> ident.tuning["pi"].K > 0
    True
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .experiment import Experiment
from .models import KINDS

__all__ = ["Identification", "ModelFit", "Tuning", "identify"]


@dataclass(frozen=True)
class Tuning:
    """A PI/PID tuning in ISA form: u = K·(b·r − y + (1/(Ti·s))·e − Td·s·y)."""

    K: float
    Ti: float
    Td: float = 0.0
    b: float = 1.0
    method: str = ""
    Ms: float | None = None  # predicted maximum sensitivity on the model

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], method: str = "") -> Tuning:
        return cls(K=float(d["K"]), Ti=float(d["Ti"]), Td=float(d.get("Td") or 0.0),
                   b=float(d["b"]) if d.get("b") is not None else 1.0, method=method,
                   Ms=_opt_float(d.get("Ms")))


@dataclass(frozen=True)
class ModelFit:
    """One identified model G(s) = num(s)/den(s)·e^(−delay·s) and how well it fits.

    ``num``/``den`` in descending powers of s; ``mse`` the simulation error on the
    experiment, ``fit_percent`` the NRMSE fit; ``nugap`` the distance to the true process
    when one was given (else None)."""

    kind: str
    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: float
    mse: float | None
    fit_percent: float | None
    nugap: float | None = None
    tunings: dict[str, Tuning] = field(default_factory=dict)

    @property
    def gain(self) -> float:
        """Static gain G(0) (inf for an integrating model)."""
        return self.num[-1] / self.den[-1] if self.den[-1] != 0 else float("inf")

    def freqresp(self, w: Sequence[float] | np.ndarray) -> np.ndarray:
        """G(jω) at the angular frequencies ``w`` (rad/s), complex."""
        s = 1j * np.asarray(w, dtype=float)
        return np.polyval(self.num, s) / np.polyval(self.den, s) * np.exp(-self.delay * s)

    @classmethod
    def from_dict(cls, kind: str, d: Mapping[str, Any]) -> ModelFit:
        tunings = {name: Tuning.from_dict(t, name) for name, t in (d.get("tunings") or {}).items()
                   if isinstance(t, Mapping) and "K" in t and "Ti" in t}
        return cls(kind=kind, num=tuple(float(c) for c in d["num"]),
                   den=tuple(float(c) for c in d["den"]), delay=float(d["delay"]),
                   mse=_opt_float(d.get("mse")), fit_percent=_opt_float(d.get("fit_percent")),
                   nugap=_opt_float(d.get("nugap")), tunings=tunings)


@dataclass(frozen=True)
class Identification:
    """What ``identify`` found: the models by kind, the best one and its tuning.

    ``tuning`` maps ``"pi"``/``"pid"`` to the suggested ``Tuning`` of the best model;
    ``result`` is the full result dict (what the worker writes as JSON);
    ``experiment`` the data it was computed from."""

    models: dict[str, ModelFit]
    best: str
    tuning: dict[str, Tuning]
    experiment: Experiment
    result: dict[str, Any]
    full: Any = field(default=None, repr=False, compare=False)  # identify.Identification

    @property
    def best_model(self) -> ModelFit:
        return self.models[self.best]

    def plot(self, path: str | os.PathLike[str] = "identification.png") -> str:
        """Save the figure (fits over time, u, Bode diagrams) as a PNG; return its path."""
        from .plot import plot_identification

        plot_identification(self.full, path)
        return os.fspath(path)


def identify(log_or_arrays: Any, *, models: Sequence[str] = KINDS,
             true_model: Any = None) -> Identification:
    """Fit FOTD/SOTD/SOZTD/TOZTD models to an experiment and tune PI/PID (AMIGO).

    ``log_or_arrays``: a log file (CSV ``t,u,y`` or a CAN log, see ``read_log``), an
    ``Experiment``, the sequencer's experiment dict, or a tuple ``(t, u, y)`` of arrays
    (seconds, input, output).  ``models``: the kinds to fit, by default all of
    ``identification.models.KINDS`` (the paper's three and TOZTD, the third-order model
    with a zero).  ``true_model`` ((num, den, delay)) adds the ν-gap.
    Raises ``LogError`` (an ``IdentificationError``) for unusable data."""
    from .identify import identify_full

    exp = _experiment(log_or_arrays)
    full = identify_full(exp, tuple(models), true_model)
    result = full.result
    fits = {kind: ModelFit.from_dict(kind, m) for kind, m in result.get("models", {}).items()
            if isinstance(m, Mapping) and "num" in m}
    tuning_d = result.get("tuning") or {}
    tuning = {name: Tuning.from_dict(tuning_d[name], str(tuning_d.get(f"{name}_method", "")))
              for name in ("pi", "pid") if isinstance(tuning_d.get(name), Mapping)}
    best = str(result.get("best") or next(iter(fits), ""))
    return Identification(models=fits, best=best, tuning=tuning, experiment=full.experiment,
                          result=result, full=full)


def _experiment(source: Any) -> Experiment:
    if isinstance(source, Experiment):
        return source
    if isinstance(source, (str, os.PathLike)):
        from .readers import read_log

        return read_log(source)
    if isinstance(source, Mapping):
        return Experiment.from_dict(dict(source))
    if isinstance(source, (tuple, list)) and len(source) == 3:
        t, u, y = (np.asarray(a, dtype=float) for a in source)
        return Experiment(t, u, y, source="arrays")
    raise TypeError("identify: give a log path, an Experiment, an experiment dict or "
                    f"(t, u, y) arrays, not {type(source).__name__}")


def _opt_float(v: Any) -> float | None:
    if v is None:
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None
