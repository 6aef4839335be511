"""Tunings of the true process and the scoring of a tuning on it.

What a simulation knows and a plant does not: the true process.  The AMIGO batch
(``softplc batch``) and the benchmarks judge every suggestion against it with these:

- :func:`amigo_pi_step`: AMIGO PI from the FOTD read off a transfer function's exact step
  response (``identification.tuning.fotd_from_step``) - one path for the identified model
  and the truth, so the comparison measures the model, not the reduction;
- :func:`amigo_pi_true`: AMIGO PI from the true process reduced as the worker reduces its
  models (the step-response FOTD; where none exists, the ultimate point matched
  (:func:`fotd_equivalent_true`) or Skogestad's half rule (:func:`half_rule_true`),
  whichever gives M_s on the truth closest to 1.4);
- :func:`truth_reference`: both references of a case and the IAE horizon;
- :func:`load_iae`, :func:`setpoint_overshoot`, :func:`judge_on_truth`: a PI/PID in the
  product's PID block (``function_blocks.pid.PID``) on the true process: load-step IAE,
  setpoint overshoot, M_s.

No runtime here: the worker's dependencies (``identification``, ``function_blocks``) and the
process as any object that steps (:class:`SteppedProcess`, e.g. ``plant_sim.LTIProcess``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from function_blocks.pid import PID

from .models import Model
from .tuning import amigo, fotd_from_step, sensitivity_peak

__all__ = ["SteppedProcess", "TransferFunction", "TruthReference", "amigo_pi_step",
           "amigo_pi_true", "fotd_equivalent_true", "half_rule_true", "judge_on_truth",
           "load_iae", "setpoint_overshoot", "truth_reference"]

IAE_DIVERGED = 1e6
"""|y| beyond this in a closed-loop simulation: the loop is unstable, the figure inf."""


class TransferFunction(Protocol):
    """G(s) = num(s)/den(s)·e^(−delay·s), descending powers of s (``plant_sim.BatchEntry``)."""

    @property
    def num(self) -> Sequence[float]: ...

    @property
    def den(self) -> Sequence[float]: ...

    @property
    def delay(self) -> float: ...


class SteppedProcess(Protocol):
    """A discrete-time process of sampling interval ``h`` (``plant_sim.LTIProcess``)."""

    h: float

    def reset(self, u0: float = 0.0) -> None: ...

    def step(self, u: float) -> float: ...

    def ultimate(self) -> tuple[float, float]: ...

    @property
    def static_gain(self) -> float: ...


def fotd_equivalent_true(process: SteppedProcess) -> dict[str, float]:
    """FOTD (or integrating) equivalent of a true process: gain and ultimate point matched."""
    ku, wu = process.ultimate()
    kp = process.static_gain
    if math.isinf(kp):  # K_v e^{-sL}/s: phase -pi/2 - w L = -pi, |P| = K_v/w
        return {"Kv": wu / ku, "L": math.pi / (2 * wu)}
    x = kp * ku
    T = math.sqrt(max(x * x - 1.0, 0.0)) / wu
    return {"Kp": kp, "T": T, "L": (math.pi - math.atan(wu * T)) / wu}


def half_rule_true(num: list[float], den: list[float], delay: float) -> dict[str, float] | None:
    """Skogestad's half rule for a process with real poles (None otherwise).

    Time constants τ1 ≥ τ2 ≥ …: T = τ1 + τ2/2, L = θ + τ2/2 + Σ_{i≥3} τi + Σ (RHP-zero time
    constants); an integrator keeps K_v and counts every lag as delay. LHP zeros: None.
    """
    poles = np.roots(den)
    zeros = np.roots(num) if len(num) > 1 else np.array([])
    # repeated real poles ((s+1)^n) come out of np.roots split by ~eps^(1/n): a relative
    # imaginary part below 5 % counts as real (the batch's complex pairs have ~70 %)
    if np.any(np.abs(poles.imag) > 0.05 * np.maximum(1e-12, np.abs(poles))) or np.any(
            zeros.real < -1e-12):
        return None
    rhp = [1.0 / z.real for z in zeros if z.real > 1e-12]
    integ = [p for p in poles if abs(p) < 1e-12]
    taus = sorted((-1.0 / p.real for p in poles if abs(p) >= 1e-12), reverse=True)
    if len(integ) > 1 or any(t <= 0 for t in taus):
        return None
    if num[-1] == 0:
        return None
    d = list(den)
    while d and d[-1] == 0:  # strip the integrator: den = s·D(s)
        d.pop()
    gain = num[-1] / d[-1]  # K = num(0)/D(0): K_p, or K_v for an integrating process
    if integ:
        return {"Kv": gain, "L": delay + sum(taus) + sum(rhp)}
    if not taus:
        return None
    t1 = taus[0]
    t2 = taus[1] if len(taus) > 1 else 0.0
    return {"Kp": gain, "T": t1 + t2 / 2, "L": delay + t2 / 2 + sum(taus[2:]) + sum(rhp)}


def amigo_pi_step(num: Sequence[float], den: Sequence[float], delay: float) -> dict[str, float]:
    """AMIGO PI (K, Ti, Td, b) from the FOTD read off the exact step response of
    num/den·e^(−delay·s); ValueError where that FOTD does not exist (an unstable process)."""
    return amigo(fotd_from_step(num, den, delay))["pi"]


def amigo_pi_true(entry: TransferFunction, process: SteppedProcess
                  ) -> tuple[dict[str, float], str]:
    """AMIGO PI for the true process, its FOTD equivalent chosen as the worker chooses for
    its models: the step-response FOTD; where that does not exist, the ultimate-point match
    or the half rule, whichever gives M_s (on the true process) closest to 1.4."""
    true = Model(tuple(entry.num), tuple(entry.den), float(entry.delay))
    try:
        pi = amigo_pi_step(list(entry.num), list(entry.den), float(entry.delay))
        return {**pi, "Ms": sensitivity_peak(true, pi["K"], pi["Ti"])}, "step response"
    except ValueError:
        pass
    cands = {"ultimate point": fotd_equivalent_true(process)}
    half = half_rule_true(list(entry.num), list(entry.den), float(entry.delay))
    if half is not None:
        cands["half rule"] = half
    best = None
    for name, fo in cands.items():
        if fo.get("L", 0) <= 0:
            continue
        pi = amigo(fo)["pi"]
        ms = sensitivity_peak(true, pi["K"], pi["Ti"])
        score = abs(ms - 1.4) if math.isfinite(ms) else math.inf
        if best is None or score < best[0]:
            best = (score, {**pi, "Ms": ms}, name)
    assert best is not None  # at least one candidate
    return best[1], best[2]


@dataclass(frozen=True)
class TruthReference:
    """What a case's tunings are scored against on the true process.

    ``pi``: AMIGO PI from the truth's step-response FOTD (:func:`amigo_pi_step`, the
    reference of the identified model's AMIGO PI); ``pi_ms_rule`` and ``reduction``: AMIGO
    PI from the truth reduced as the worker reduces (:func:`amigo_pi_true`, the reference
    of the worker's suggestion); ``horizon``: the load-IAE horizon, max(40·T_u, 10·T_i of
    ``pi``), in seconds."""

    pi: dict[str, float]
    pi_ms_rule: dict[str, float]
    reduction: str
    horizon: float


def truth_reference(entry: TransferFunction, process: SteppedProcess,
                    tu: float) -> TruthReference:
    """The references of a case on the true process ``entry`` (ultimate period ``tu``)."""
    pi = amigo_pi_step(list(entry.num), list(entry.den), entry.delay)
    pi_ms, reduction = amigo_pi_true(entry, process)
    return TruthReference(pi=pi, pi_ms_rule=pi_ms, reduction=reduction,
                          horizon=max(40 * tu, 10 * pi["Ti"]))


def _td(params: Mapping[str, Any]) -> float:
    td = params.get("Td") or 0.0
    return float(td) if isinstance(td, (int, float)) and math.isfinite(td) and td > 0 else 0.0


def _usable(params: Mapping[str, Any] | None) -> bool:
    """K and Ti numbers, finite and positive: a PI/PID the PID block can run."""
    return params is not None and all(isinstance(params.get(k), (int, float))
                                      and math.isfinite(params[k]) and params[k] > 0
                                      for k in ("K", "Ti"))


def load_iae(process: SteppedProcess, pi: Mapping[str, Any] | None, horizon: float) -> float:
    """IAE of y after a unit load step at the process input (r = 0), PI in the PID block;
    NaN for an unusable PI, inf for an unstable loop."""
    if not pi or not _usable(pi):
        return math.nan
    process.reset(0.0)
    pid = PID(K=pi["K"], Ti=pi["Ti"], Td=_td(pi), b=0.0)
    h = process.h
    y, iae = 0.0, 0.0
    for _ in range(int(round(horizon / h))):
        pid(h, r=0.0, y=y)
        y = process.step(pid.u + 1.0)
        iae += abs(y) * h
        if not abs(y) < IAE_DIVERGED:  # unstable loop: stop early, the IAE is already huge
            return math.inf
    return iae


def setpoint_overshoot(process: SteppedProcess, params: Mapping[str, Any] | None,
                       horizon: float) -> float:
    """Overshoot of y after a unit setpoint step (fraction of the step), PI/PID in the PID
    block with the suggestion's b (1 if it has none); inf for an unstable loop."""
    if not _usable(params):
        return math.nan
    assert params is not None  # _usable
    b = params.get("b")
    b = float(b) if isinstance(b, (int, float)) and math.isfinite(b) else 1.0
    process.reset(0.0)
    pid = PID(K=params["K"], Ti=params["Ti"], Td=_td(params), b=b)
    y, peak = 0.0, 0.0
    for _ in range(int(round(horizon / process.h))):
        pid(process.h, r=1.0, y=y)
        y = process.step(pid.u)
        peak = max(peak, y)
        if not abs(y) < IAE_DIVERGED:
            return math.inf
    return max(0.0, peak - 1.0)


def judge_on_truth(entry: TransferFunction, process: SteppedProcess,
                   params: Mapping[str, Any] | None, iae_reference: float,
                   horizon: float) -> dict[str, float]:
    """A suggested PI/PID on the true process: M_s, load IAE and its ratio to the
    reference (AMIGO PI from the true process), setpoint overshoot (NaN each for an
    unusable suggestion)."""
    if not _usable(params):
        return {"ms": math.nan, "iae_load": math.nan, "iae_ratio": math.nan,
                "overshoot": math.nan}
    assert params is not None  # _usable
    true = Model(tuple(entry.num), tuple(entry.den), float(entry.delay))
    ms = float(sensitivity_peak(true, params["K"], params["Ti"], _td(params)))
    iae = load_iae(process, params, horizon)
    ok = math.isfinite(iae_reference) and iae_reference > 0
    return {"ms": ms, "iae_load": iae, "iae_ratio": iae / iae_reference if ok else math.nan,
            "overshoot": setpoint_overshoot(process, params, horizon)}
