"""The AMIGO test batch (Åström & Hägglund, *Advanced PID Control*, 2006, §7).

The paper (Hansson et al.) calls it 134 processes; every public listing adds up to **133**,
which is what ships here.  Numbering is 1-based in family order (P1 … P9), which makes
model 41 = e^{-s}/(1+200s)², as the paper states.

====  =====  ===================================================  ==========================
 #    fam.   transfer function                                    values
====  =====  ===================================================  ==========================
1–21   P1    e^{-s}/(1+sT)                                        T = 0.02 … 1000 (21)
22–42  P2    e^{-s}/(1+sT)²                                       T = 0.01 … 500 (21)
43–52  P3    1/((s+1)(1+sT)²)            (no delay)               T = 0.005 … 10 (10)
53–58  P4    1/(s+1)ⁿ                    (no delay)               n = 3 … 8
59–67  P5    1/((1+s)(1+αs)(1+α²s)(1+α³s))  (no delay)            α = 0.1 … 0.9
68–76  P6    e^{-sL₁}/(s(1+sT₁)), T₁ = 1 − L₁   (integrating)     L₁ = 0.01 … 1.0 (9)
77–112 P7    T e^{-sL₁}/((1+sT)(1+sT₁)), T₁ = 1 − L₁               T = 1,2,5,10 × L₁ (36)
113–123 P8   (1 − αs)/(s+1)³             (no delay, RHP zero)     α = 0.1 … 1.1
124–133 P9   1/((s+1)((sT)²+1.4sT+1))    (no delay)               T = 0.1 … 1.0
====  =====  ===================================================  ==========================

With L₁ = 1 the lag of P6/P7 vanishes (T₁ = 0).

Suggested sample period ``h``: the ultimate period T_u = 2π/ω_u of the true model divided by
100, snapped **down** to the 1-2-5 series (…, 0.01, 0.02, 0.05, 0.1, …) and clamped to
[0.5 ms, 1 s].  Down, not nearest: an engineer choosing a task interval keeps at least the
100 samples per period the rule asks for, never fewer; the clamp is the range of task
intervals a soft-PLC offers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

from plant_sim.lti import LTIProcess

H_MIN = 0.0005
H_MAX = 1.0

_P1_T = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1, 1.3, 1.5, 2, 4, 6, 8, 10, 20, 50, 100, 200,
         500, 1000)
_P2_T = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1, 1.3, 1.5, 2, 4, 6, 8, 10, 20, 50, 100,
         200, 500)
_P3_T = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 2, 5, 10)
_P4_N = (3, 4, 5, 6, 7, 8)
_P5_ALPHA = tuple(round(0.1 * i, 10) for i in range(1, 10))
_L1 = (0.01, 0.02, 0.05, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0)
_P7_T = (1, 2, 5, 10)
_P8_ALPHA = tuple(round(0.1 * i, 10) for i in range(1, 12))
_P9_T = tuple(round(0.1 * i, 10) for i in range(1, 11))


def _conv(*polys: tuple[float, ...]) -> tuple[float, ...]:
    out = [1.0]
    for p in polys:
        res = [0.0] * (len(out) + len(p) - 1)
        for i, a in enumerate(out):
            for j, b in enumerate(p):
                res[i + j] += a * b
        out = res
    return tuple(out)


def snap_125_down(x: float) -> float:
    """The largest value of the 1-2-5 series (…, 0.1, 0.2, 0.5, 1, …) not above x."""
    if not (x > 0 and math.isfinite(x)):
        raise ValueError(f"snap_125_down: need a finite positive number, got {x!r}")
    e = math.floor(math.log10(x))
    best = 0.0
    for ee in (e - 1, e, e + 1):
        for m in (1, 2, 5):
            v = float(f"{m}e{ee}")
            if v <= x * (1 + 1e-12) and v > best:
                best = v
    return best


def suggested_h(ultimate_period: float) -> float:
    """T_u/100 snapped down to the 1-2-5 series, clamped to [0.5 ms, 1 s]."""
    if not math.isfinite(ultimate_period):
        return H_MAX
    return min(max(snap_125_down(ultimate_period / 100.0), H_MIN), H_MAX)


@dataclass(frozen=True)
class BatchEntry:
    """One process of the batch: its number, family, parameters and true model."""

    index: int
    family: str
    params: dict[str, float] = field(hash=False)
    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: float
    h: float

    @property
    def name(self) -> str:
        """E.g. ``"P2 T=200"`` or ``"P7 T=5 L1=0.3"``."""
        shown = {k: v for k, v in self.params.items() if k != "T1"}
        return self.family + " " + " ".join(f"{k}={v:g}" for k, v in shown.items())

    def process(self, h: float | None = None) -> LTIProcess:
        """The LTI process at sample period h (default: the suggested ``self.h``)."""
        return LTIProcess(self.num, self.den, self.delay, self.h if h is None else h)


def _families() -> list[tuple[str, dict[str, Any], tuple[float, ...], tuple[float, ...], float]]:
    rows: list[tuple[str, dict[str, Any], tuple[float, ...], tuple[float, ...], float]] = []
    for T in _P1_T:
        rows.append(("P1", {"T": T}, (1.0,), (float(T), 1.0), 1.0))
    for T in _P2_T:
        rows.append(("P2", {"T": T}, (1.0,), _conv((T, 1.0), (T, 1.0)), 1.0))
    for T in _P3_T:
        rows.append(("P3", {"T": T}, (1.0,), _conv((1.0, 1.0), (T, 1.0), (T, 1.0)), 0.0))
    for n in _P4_N:
        rows.append(("P4", {"n": n}, (1.0,), _conv(*[(1.0, 1.0)] * n), 0.0))
    for a in _P5_ALPHA:
        rows.append(("P5", {"alpha": a}, (1.0,),
                     _conv((1.0, 1.0), (a, 1.0), (a ** 2, 1.0), (a ** 3, 1.0)), 0.0))
    for L1 in _L1:
        T1 = round(1.0 - L1, 12)
        den = _conv((1.0, 0.0), (T1, 1.0)) if T1 > 0 else (1.0, 0.0)
        rows.append(("P6", {"L1": L1, "T1": T1}, (1.0,), den, float(L1)))
    for T in _P7_T:
        for L1 in _L1:
            T1 = round(1.0 - L1, 12)
            den = _conv((T, 1.0), (T1, 1.0)) if T1 > 0 else (float(T), 1.0)
            rows.append(("P7", {"T": T, "L1": L1, "T1": T1}, (float(T),), den, float(L1)))
    for a in _P8_ALPHA:
        rows.append(("P8", {"alpha": a}, (-a, 1.0), _conv(*[(1.0, 1.0)] * 3), 0.0))
    for T in _P9_T:
        rows.append(("P9", {"T": T}, (1.0,), _conv((1.0, 1.0), (T * T, 1.4 * T, 1.0)), 0.0))
    return rows


@lru_cache(maxsize=1)
def _batch() -> tuple[BatchEntry, ...]:
    out = []
    for i, (fam, params, num, den, delay) in enumerate(_families(), start=1):
        _, wu = LTIProcess(num, den, delay, h=1.0).ultimate()
        h = suggested_h(2 * math.pi / wu)
        out.append(BatchEntry(i, fam, dict(params), tuple(float(c) for c in num),
                              tuple(float(c) for c in den), delay, h))
    return tuple(out)


def amigo_batch() -> list[BatchEntry]:
    """The 133 entries in reference order (``entries[k].index == k + 1``); fresh copies."""
    return [replace(e, params=dict(e.params)) for e in _batch()]


def batch_entry(index: int) -> BatchEntry:
    """Entry by its 1-based number; ``ValueError`` outside 1…133."""
    entries = _batch()
    if not isinstance(index, int) or isinstance(index, bool) or not 1 <= index <= len(entries):
        raise ValueError(f"batch index must be an integer in 1..{len(entries)}, got {index!r}")
    e = entries[index - 1]
    return replace(e, params=dict(e.params))


__all__ = ["H_MIN", "H_MAX", "snap_125_down", "suggested_h", "BatchEntry", "amigo_batch",
           "batch_entry"]
