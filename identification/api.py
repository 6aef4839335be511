"""The notebook API of the identification: ``identify(log_or_arrays) -> Identification``.

Typed results in the manner of python-control's response objects: frozen dataclasses
with the numbers as attributes (``ModelFit``, ``Tuning``: the hand-off's own types,
:mod:`identification.result`), the raw result dict (the worker's JSON) in ``.result`` and
its typed form in ``.answer``::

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
from .result import IdentifyResult, ModelFit, Tuning

__all__ = ["Identification", "ModelFit", "Tuning", "identify"]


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
    def answer(self) -> IdentifyResult:
        """The result in the hand-off's typed form (what the worker returns)."""
        return IdentifyResult.from_dict(self.result)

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
    answer = IdentifyResult.from_dict(full.result)
    suggested = answer.tuning
    tuning = {name: t for name in ("pi", "pid")
              if suggested is not None and (t := suggested.get(name)) is not None}
    best = answer.best or next(iter(answer.models), "")
    return Identification(models=dict(answer.models), best=best, tuning=tuning,
                          experiment=full.experiment, result=full.result, full=full)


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
