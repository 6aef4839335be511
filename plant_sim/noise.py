"""Measurement noise, slow drift and step load disturbances — seeded and reproducible.

- ``MeasurementNoise``: ``measured = true + drift·t + σ·e`` per output, e white N(0, 1) from a
  ``numpy.random.Generator(PCG64(seed))``.  A standard normal is drawn for every output at
  every sample, whether σ is zero or not, so the noise of one output does not depend on
  the σ of another; ``reset()`` re-seeds, so a rerun is bit-for-bit identical.
- ``LoadSteps``: a sum of steps ``value·1(t − t_i)``; steps add up (remove one with a
  negative step).  A step at t_i acts on the hold interval starting at the first sample
  time ``t_k ≥ t_i``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

_CHUNK = 4096


class MeasurementNoise:
    """White noise (σ) and linear drift (rate, units per second) for named outputs."""

    def __init__(self, outputs: Sequence[str], sigma: float | Mapping[str, float] = 0.0,
                 drift: float | Mapping[str, float] = 0.0, seed: int = 0) -> None:
        self.outputs = tuple(outputs)
        self.sigma = self._per_output(sigma, "sigma", nonneg=True)
        self.drift = self._per_output(drift, "drift", nonneg=False)
        self.seed = int(seed)
        self.reset()

    def _per_output(self, value: float | Mapping[str, float], what: str,
                    nonneg: bool) -> dict[str, float]:
        if isinstance(value, Mapping):
            unknown = set(value) - set(self.outputs)
            if unknown:
                raise ValueError(f"{what}: unknown output(s) {sorted(unknown)} "
                                 f"(outputs: {list(self.outputs)})")
            out = {name: float(value.get(name, 0.0)) for name in self.outputs}
        else:
            out = {name: float(value) for name in self.outputs}
        for name, v in out.items():
            if not math.isfinite(v) or (nonneg and v < 0):
                raise ValueError(f"{what} of {name}: must be a finite number"
                                 f"{' ≥ 0' if nonneg else ''}, got {v!r}")
        return out

    def reset(self) -> None:
        """Re-seed: the noise sequence starts again from the beginning."""
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        self._buf: list[float] = []
        self._pos = 0

    def _normal(self) -> float:
        if self._pos >= len(self._buf):
            self._buf = self._rng.standard_normal(_CHUNK).tolist()
            self._pos = 0
        e = self._buf[self._pos]
        self._pos += 1
        return e

    def apply(self, true: Mapping[str, float], t: float) -> dict[str, float]:
        """Measured values at time t (one normal drawn per output, in output order)."""
        return {name: true[name] + self.drift[name] * t + self.sigma[name] * self._normal()
                for name in self.outputs}


class LoadSteps:
    """Piecewise-constant load: the sum of the steps whose time has come."""

    def __init__(self, steps: Iterable[tuple[float, float]] = ()) -> None:
        self.steps = sorted((float(t), float(v)) for t, v in steps)
        for t, v in self.steps:
            if not (math.isfinite(t) and math.isfinite(v)) or t < 0:
                raise ValueError(f"load step ({t!r}, {v!r}): need a time ≥ 0 and a finite value")

    def value_at(self, t: float, h: float = 0.0) -> float:
        """Load on the hold interval starting at t (steps at ``t_i ≤ t`` up to h·1e-9)."""
        tol = 1e-9 * max(h, 1e-12)
        return sum(v for ti, v in self.steps if ti <= t + tol)


__all__ = ["MeasurementNoise", "LoadSteps"]
