"""The FOTD reported to engineers: a frequency-domain reduction of the chosen model.

An FOTD K e^{-Ls}/(1 + Ts) read as "gain, lag, dead time" must approximate the process
where it matters for feedback.  The time-domain MSE optimum of the FOTD structure on a
short relay record of a lag-dominated process is a near-integrator (T -> infinity, the
static gain several times the truth): it fits the excited band's phase by giving up the
gain.  So the FOTD is instead the FOTD closest to the chosen (best-evidence) model in the
chordal metric, the metric the nu-gap is made of:

    minimise over (K, T, L):   max_w kappa(F(jw), P_best(jw))

on a log frequency grid from 1e-3 of the slowest to 1e3 of the fastest characteristic
frequency of the chosen model (a soft max, the 16-norm, then the true max, by Nelder-Mead on
(log K, log T, log L) from the fitted FOTD, the half rule and the ultimate-point match).
The chordal distance is small where both gains are large (the low-frequency, integral-
action range) and where both are small (beyond the bandwidth) and weights most the
crossover region, which is what a tuning depends on.  By the triangle inequality of the
chordal metric, nu(F, truth) <= nu(F, P_best) + nu(P_best, truth).

An integrating chosen model (a0 = 0) gets an integrating FOTD-equivalent for tuning
(``tuning.fotd_equivalent``); its reported FOTD is still the finite-gain reduction, with
T bounded at 1000 times the record length.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

from .metrics import characteristic_frequencies
from .models import Model

GRID = 400


def _fotd(K: float, T: float, L: float) -> Model:
    return Model((K / T,), (1.0, 1.0 / T), L, "fotd")


def _gain_sign(m: Model, p_low: complex) -> float:
    """The sign of the low-frequency gain: of b0 / a0, or of b0 / a1 for an integrating
    model (a0 = 0: P ~ b0 / (a1 s), whose real part at low frequency is the lag's, of either
    sign), or of Re P at the lowest grid frequency when b0 = 0."""
    b0 = float(m.num[-1])
    den = [float(c) for c in m.den[1:] if c != 0.0]
    if b0 != 0.0 and den:
        return 1.0 if b0 * den[-1] > 0 else -1.0
    return 1.0 if np.real(p_low) >= 0 else -1.0


def reduce_to_fotd(best: Model, starts: list[tuple[float, float, float]],
                   t_max: float) -> tuple[Model, float]:
    """(FOTD, its max chordal distance to ``best`` on the grid); see module doc."""
    lo, hi = characteristic_frequencies(best)
    w = np.geomspace(lo, hi, GRID)
    P = best.freqresp(w)
    Pr, Pi = P.real, P.imag
    nP2 = 1 + Pr * Pr + Pi * Pi
    sign = _gain_sign(best, P[0])

    log_t_max = float(np.log(t_max))

    def params(x: np.ndarray) -> tuple[float, float, float]:
        """(K, T, L) with T <= t_max and the gain within 1e6 of the starting one's."""
        return (sign * math.exp(min(max(float(x[0]), k_lo), k_hi)),
                math.exp(min(float(x[1]), log_t_max)), math.exp(min(float(x[2]), log_t_max)))

    def kappa2(x: np.ndarray) -> np.ndarray:
        """kappa^2 on the grid, in real arithmetic (issue 10: speed): F = K e^{-jwL} (1 -
        jwT) / (1 + w^2 T^2), so Re F, Im F and |F|^2 = K^2 / (1 + w^2 T^2) need one cos
        and one sin of w L and no complex division."""
        K, T, L = params(x)
        wT = w * T
        g = K / (1.0 + wT * wT)
        wL = w * L
        c, sn = np.cos(wL), np.sin(wL)
        dr = g * (c - sn * wT) - Pr
        di = -g * (sn + c * wT) - Pi
        return (dr * dr + di * di) / ((1.0 + K * g) * nP2)

    def soft(x: np.ndarray) -> float:
        """The 16-norm of kappa: m mean((kappa / m)^16)^(1/16), m = max kappa."""
        k2 = kappa2(x)
        m2 = float(k2.max())
        if not m2 > 0:
            return 0.0
        r = k2 / m2
        r *= r  # (kappa / m)^4
        r *= r  # ^8
        r *= r  # ^16
        return math.sqrt(m2) * float(np.mean(r)) ** (1 / 16)

    def hard(x: np.ndarray) -> float:
        return math.sqrt(float(kappa2(x).max()))

    tiny = 1e-9 * t_max
    gains = [abs(K) for K, _, _ in starts if np.isfinite(K) and K != 0]
    if not gains:
        raise ValueError("reduce_to_fotd: no finite starting FOTD")
    k_lo, k_hi = np.log(min(gains)) - np.log(1e6), np.log(max(gains)) + np.log(1e6)
    best_x, best_v = None, np.inf
    for K, T, L in starts:
        if not (np.isfinite(K) and np.isfinite(T) and np.isfinite(L)) or K == 0:
            continue
        x0 = np.log([abs(K), min(max(T, tiny), t_max), max(L, tiny)])
        v0 = hard(x0)
        if v0 < best_v:
            best_x, best_v = x0, v0
    if best_x is None:
        raise ValueError("reduce_to_fotd: no finite starting FOTD")
    for f in (soft, hard):
        r = minimize(f, best_x, method="Nelder-Mead",
                     options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 600})
        if hard(r.x) < best_v:
            best_x, best_v = r.x, hard(r.x)
    return _fotd(*params(best_x)), float(best_v)


__all__ = ["GRID", "reduce_to_fotd"]
