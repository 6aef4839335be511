"""Closed PI loops with known faults, simulated for the audit's tests and benchmark.

A :class:`LoopCase` says how a loop is built: the process (an FOTD or SOTD, simulated
exactly by :class:`plant_sim.lti.LTIProcess`), the PI ``u = K (e + (1/Ti) ∫e dt)`` (K in CV
% per PV unit, Ti in s), the valve (ideal, or sticky by the Choudhury two-parameter model),
the CV limits, the loads at the process input (steps and an oscillating load), the
setpoint steps and the measurement noise. :func:`simulate_loop` runs it at the sample
period ``h`` and returns the record a historian would hold: t, SP, PV, CV.

:func:`make_case` draws a case of a given label (``ok``, ``aggressive``, ``sluggish``,
``stiction``, ``saturated``, ``disturbance``, ``insufficient``) from a seed; the label is
how the loop is built, never what an index says about it:

- ``ok``: a tuning with M_s 1.3..1.6 on the true process (AMIGO scaled 0.8..1.2);
- ``aggressive``: the integral and proportional action raised until M_s is 2.6..5;
- ``sluggish``: K scaled 0.15..0.35 and Ti 2.5..5 times AMIGO's;
- ``stiction``: a good tuning behind a Choudhury valve, S 2..6 % and J 0.2..0.6 S, the
  measurement noise at most S/(8 K) (the controller output's noise an eighth of the band:
  a noisier loop dithers its valve free, and its cycle is no longer the valve's);
- ``saturated``: a good tuning whose load needs more than the CV's high limit during
  35..65 % of the record;
- ``disturbance``: a good tuning with a sinusoidal load at the process input (period
  3..12 times the loop's ultimate period, amplitude 3..8 % of CV span);
- ``insufficient``: a good or sluggish loop seen for 8 minutes only, or with neither
  setpoint changes nor loads (measurement noise alone).

All but the last see random load steps (every 15..45 min, 2..6 % of CV span); half of
them see setpoint steps as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant_sim.lti import LTIProcess

from ..models import Model
from ..tuning import amigo, fotd_equivalent, sensitivity_peak

LABELS = ("ok", "aggressive", "sluggish", "stiction", "saturated", "disturbance",
          "insufficient")
"""The verdicts, in the order the audit reports them."""


class ChoudhuryValve:
    """A sticky valve: Choudhury, Thornhill & Shah (2005), two parameters in % of span.

    ``S`` is deadband plus stickband, ``J`` the slip jump. A stuck valve moves again when
    the controller output has travelled more than S from where it stuck after a reversal
    of direction, or more than J in the direction it was moving; it then jumps to
    ``cv - d (S - J)/2``. ``S = 0`` is an ideal valve."""

    def __init__(self, S: float, J: float, x0: float) -> None:
        self.S, self.J = float(S), float(J)
        self.pos = float(x0)
        self.prev = float(x0)
        self.stuck = True
        self.x_stick = float(x0)
        self.direction = 0.0

    def step(self, cv: float) -> float:
        """The valve position (%) for the controller output ``cv`` (%) of this sample."""
        if self.S <= 0.0:
            self.pos = cv
            return cv
        move = math.copysign(1.0, cv - self.prev) if cv != self.prev else 0.0
        if not self.stuck and (move == 0.0 or move != self.direction):
            self.stuck, self.x_stick = True, self.prev
        self.prev = cv
        if self.stuck:
            travel = cv - self.x_stick
            d = math.copysign(1.0, travel) if travel else 0.0
            limit = self.J if d == self.direction else self.S
            if d and abs(travel) > limit:
                self.stuck, self.direction = False, d
                self.pos = cv - d * (self.S - self.J) / 2.0
            return self.pos
        self.pos = cv - self.direction * (self.S - self.J) / 2.0
        return self.pos


@dataclass
class LoopCase:
    """How one loop is built (see the module doc); times in s, CV in %."""

    label: str
    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: float
    K: float
    Ti: float
    h: float = 1.0
    duration: float = 4 * 3600.0
    noise: float = 0.02
    stiction: tuple[float, float] = (0.0, 0.0)
    cv_limits: tuple[float, float] = (0.0, 100.0)
    cv0: float = 50.0
    sp0: float = 50.0
    load_steps: list[tuple[float, float]] = field(default_factory=list)
    load_sine: tuple[float, float] = (0.0, 0.0)
    sp_steps: list[tuple[float, float]] = field(default_factory=list)
    seed: int = 0

    def process(self) -> Model:
        """The true process as a :class:`~identification.models.Model`."""
        return Model(tuple(self.num), tuple(self.den), self.delay, "true")

    def as_dict(self) -> dict[str, Any]:
        return {"label": self.label, "num": list(self.num), "den": list(self.den),
                "delay": self.delay, "K": self.K, "Ti": self.Ti, "h": self.h,
                "duration": self.duration, "noise": self.noise,
                "stiction": list(self.stiction), "cv_limits": list(self.cv_limits),
                "load_sine": list(self.load_sine), "sp_steps": len(self.sp_steps),
                "load_steps": len(self.load_steps), "seed": self.seed}


def _schedule(steps: list[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    """A piecewise-constant signal: the sum of the steps (time, size) up to each t."""
    out = np.zeros_like(t)
    for when, size in steps:
        out[t >= when] += size
    return out


def simulate_loop(case: LoopCase) -> dict[str, np.ndarray]:
    """Run the loop; ``{"t", "sp", "pv", "cv", "valve"}`` sampled at ``case.h``."""
    h = case.h
    n = int(round(case.duration / h))
    t = np.arange(n) * h
    rng = np.random.default_rng(case.seed + 7919)
    proc = LTIProcess(case.num, case.den, case.delay, h)
    gain = float(np.polyval(case.num, 0.0) / np.polyval(case.den, 0.0))
    load = _schedule(case.load_steps, t)
    amp, period = case.load_sine
    if amp:
        load = load + amp * np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi))
    sp = case.sp0 + _schedule(case.sp_steps, t)
    noise = case.noise * rng.standard_normal(n)
    lo, hi = case.cv_limits
    y_offset = case.sp0 - gain * (case.cv0 + load[0])
    proc.reset(case.cv0 + load[0])
    valve = ChoudhuryValve(*case.stiction, case.cv0)
    integral = case.cv0 / case.K - (case.sp0 - (proc.output + y_offset))
    pv = np.empty(n)
    cv = np.empty(n)
    mv = np.empty(n)
    K, ki = case.K, h / case.Ti
    y = proc.output
    step = proc.step
    for k in range(n):
        meas = y + y_offset + noise[k]
        e = sp[k] - meas
        u = K * (e + integral)
        if u > hi:
            u = hi
        elif u < lo:
            u = lo
        else:
            integral += ki * e  # conditional integration: no windup at a limit
        pos = valve.step(u)
        pv[k], cv[k], mv[k] = meas, u, pos
        y = step(pos + load[k])
    return {"t": t, "sp": sp, "pv": pv, "cv": cv, "valve": mv}


# --- drawing cases ----------------------------------------------------------------------------
def _process(rng: np.random.Generator) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """An FOTD or SOTD (monic denominator) with gain 0.5..2 PV units per %, lag 20..150 s,
    delay 3..30 s."""
    kp = float(rng.uniform(0.5, 2.0))
    T = float(rng.uniform(20.0, 150.0))
    L = float(rng.uniform(3.0, 30.0))
    if rng.random() < 0.5:
        return (kp / T,), (1.0, 1.0 / T), L
    T2 = T * float(rng.uniform(0.2, 0.7))
    return (kp / (T * T2),), (1.0, (T + T2) / (T * T2), 1.0 / (T * T2)), L


def good_tuning(m: Model) -> tuple[float, float]:
    """AMIGO PI on the process's FOTD equivalent (K in % per PV unit, Ti in s)."""
    pi = amigo(fotd_equivalent(m))["pi"]
    return float(pi["K"]), float(pi["Ti"])


def _draw_tuning(label: str, m: Model, rng: np.random.Generator) -> tuple[float, float]:
    K0, Ti0 = good_tuning(m)
    if label == "sluggish":
        return K0 * float(rng.uniform(0.15, 0.35)), Ti0 * float(rng.uniform(2.5, 5.0))
    if label == "aggressive":
        target = float(rng.uniform(2.6, 5.0))
        ti = Ti0 * float(rng.uniform(0.4, 1.0))
        for scale in np.geomspace(1.0, 8.0, 200):
            ms = sensitivity_peak(m, K0 * scale, ti)
            if ms >= target:
                return K0 * float(scale), ti
        return K0 * 8.0, ti
    for _ in range(20):
        K, Ti = K0 * float(rng.uniform(0.8, 1.2)), Ti0 * float(rng.uniform(0.8, 1.25))
        if sensitivity_peak(m, K, Ti) <= 1.6:
            return K, Ti
    return K0, Ti0


def _loads(rng: np.random.Generator, duration: float) -> list[tuple[float, float]]:
    steps, when = [], float(rng.uniform(300, 1800))
    while when < duration - 600:
        steps.append((when, float(rng.choice([-1, 1]) * rng.uniform(2.0, 6.0))))
        when += float(rng.uniform(900, 2700))
    return steps


def _sp_steps(rng: np.random.Generator, duration: float, span: float
              ) -> list[tuple[float, float]]:
    steps, when, level = [], float(rng.uniform(600, 1800)), 0.0
    while when < duration - 1800:
        size = float(rng.choice([-1, 1]) * rng.uniform(0.05, 0.12) * span)
        if abs(level + size) > 0.2 * span:
            size = -size
        level += size
        steps.append((when, size))
        when += float(rng.uniform(2400, 4800))
    return steps


def make_case(label: str, seed: int, duration: float = 4 * 3600.0,
              with_sp_steps: bool | None = None) -> LoopCase:
    """A loop of the given label drawn from ``seed`` (see the module doc)."""
    if label not in LABELS:
        raise ValueError(f"unknown label {label!r} (known: {', '.join(LABELS)})")
    rng = np.random.default_rng([seed, LABELS.index(label)])
    num, den, L = _process(rng)
    m = Model(num, den, L, "true")
    kp = num[0] / den[-1]
    tuning_label = label
    if label == "insufficient":
        tuning_label = "sluggish" if rng.random() < 0.5 else "ok"
    elif label in ("stiction", "saturated", "disturbance"):
        tuning_label = "ok"
    K, Ti = _draw_tuning(tuning_label, m, rng)
    steps = with_sp_steps if with_sp_steps is not None else bool(rng.random() < 0.5)
    span = 100.0 * kp  # the PV range the CV's span covers
    case = LoopCase(label, num, den, L, K, Ti, duration=duration,
                    noise=float(rng.uniform(0.002, 0.01)) * span, seed=seed,
                    cv0=float(rng.uniform(35, 65)), sp0=50.0)
    if label == "insufficient":
        if rng.random() < 0.5:
            case.duration = 480.0
            case.load_steps = [(120.0, float(rng.uniform(2, 5)))]
        return case
    case.load_steps = _loads(rng, duration)
    if steps and label != "saturated":
        case.sp_steps = _sp_steps(rng, duration, span)
    if label == "stiction":
        # the valve moves by the control error, not by the noise: the controller output's
        # noise K σ at most S/8 (a noisier loop dithers its valve free)
        S = float(rng.uniform(2.0, 6.0))
        case.noise = min(case.noise, S / (8.0 * abs(K)))
        case.stiction = (S, S * float(rng.uniform(0.2, 0.6)))
    elif label == "saturated":
        case.cv0 = float(rng.uniform(75, 90))
        start = float(rng.uniform(0.15, 0.35)) * duration
        length = float(rng.uniform(0.35, 0.65)) * duration
        excess = 100.0 - case.cv0 + float(rng.uniform(5, 20))
        case.load_steps = [(start, -excess), (min(start + length, duration - 60), excess)]
    elif label == "disturbance":
        ku, wu = m.ultimate()
        tu = 2 * np.pi / wu
        case.load_sine = (float(rng.uniform(3.0, 8.0)), float(rng.uniform(3.0, 12.0)) * tu)
    return case


__all__ = ["LABELS", "ChoudhuryValve", "LoopCase", "simulate_loop", "good_tuning",
           "make_case"]
