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
from collections.abc import Callable, Iterator, Sequence

import numpy as np

from .metrics import characteristic_frequencies
from .models import Model

Vec = Sequence[float] | np.ndarray  # a point of (log K, log T, log L)
GRID = 400
XATOL, FATOL, MAX_ITER = 1e-6, 1e-9, 600  # the Nelder-Mead stopping rule (log parameters)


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
    Prw, Piw, w2 = Pr * w, Pi * w, w * w
    inv_nP2 = 1.0 / (1 + Pr * Pr + Pi * Pi)
    sign = _gain_sign(best, P[0])

    log_t_max = float(np.log(t_max))

    def params(x: Vec) -> tuple[float, float, float]:
        """(K, T, L) with T <= t_max and the gain within 1e6 of the starting one's."""
        return (sign * math.exp(min(max(float(x[0]), k_lo), k_hi)),
                math.exp(min(float(x[1]), log_t_max)), math.exp(min(float(x[2]), log_t_max)))

    # the real and imaginary parts side by side (rows 0 and 1), so that each step of
    # kappa2 is one array operation for both (speed; element by element the
    # same arithmetic as the two separate rows it replaced, bit for bit)
    c_ri = np.stack((-Pr, Pi))  # K cos(wL) - Pr ..., K sin(wL) + Pi ...
    pw_ri = np.stack((Piw, Prw))  # ... + T w Pi, ... + T w Pr
    D = np.empty((2, GRID))
    D0, D1 = D  # the rows as views, made once
    tmp2 = np.empty((2, GRID))
    wL = np.empty(GRID)
    den = np.empty(GRID)
    out = np.empty(GRID)
    mul, add, div, cos, sin = np.multiply, np.add, np.divide, np.cos, np.sin

    def kappa2(x: Vec) -> np.ndarray:
        """kappa^2 on the grid in real arithmetic (speed): with F = K e^{-jwL} /
        (1 + jwT) and Q = P (1 + jwT), |F - P|^2 = |K e^{-jwL} - Q|^2 / (1 + w^2 T^2) and
        1 + |F|^2 = (1 + w^2 T^2 + K^2) / (1 + w^2 T^2), so
        kappa^2 = |K e^{-jwL} - Q|^2 / ((1 + w^2 T^2 + K^2) (1 + |P|^2)):
        one cos and one sin of w L, no complex arithmetic, few array operations, each
        into a buffer given as the positional ``out`` (speed: the call costs more than the
        arithmetic on 400 points).  The returned array is overwritten by the next call."""
        K, T, L = params(x)
        mul(w, L, wL)
        cos(wL, D0)
        sin(wL, D1)
        mul(D, K, D)
        add(D, c_ri, D)
        mul(pw_ri, T, tmp2)
        # K cos(wL) - Re Q, K sin(wL) + Im Q (Re Q = Pr - T w Pi, Im Q = Pi + T w Pr; the
        # sign of the imaginary part squares away)
        add(D, tmp2, D)
        mul(D, D, D)
        add(D0, D1, out)
        mul(w2, T * T, den)
        add(den, 1.0 + K * K, den)
        div(out, den, out)
        mul(out, inv_nP2, out)
        return out

    def soft(x: Vec) -> float:
        """The 16-norm of kappa: m mean((kappa / m)^16)^(1/16), m = max kappa."""
        k2 = kappa2(x)
        m2 = float(k2.max())
        if not m2 > 0:
            return 0.0
        r = np.divide(k2, m2, out=k2)  # kappa2's buffer: rewritten by its next call
        r *= r  # (kappa / m)^4
        r *= r  # ^8
        r *= r  # ^16
        return math.sqrt(m2) * (float(r.sum()) / GRID) ** (1 / 16)

    def hard(x: Vec) -> float:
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
        x: np.ndarray = np.array(nelder_mead(f, [float(v) for v in best_x], XATOL, FATOL,
                                             MAX_ITER), dtype=float)
        v = hard(x)
        if v < best_v:
            best_x, best_v = x, v
    return _fotd(*params(best_x)), float(best_v)


def nelder_mead(f: Callable[[list[float]], float], x0: list[float], xatol: float,
                fatol: float, maxiter: int) -> list[float]:
    """The minimiser of ``f`` by scipy's ``minimize(method="Nelder-Mead")`` (standard
    coefficients, its initial simplex, its stopping rule: every vertex within ``xatol``
    and every value within ``fatol`` of the best, or ``maxiter`` iterations), step for step
    the same arithmetic in plain floats: scipy's per-evaluation bookkeeping (array copies,
    wrappers, sorting arrays) cost about as much as this objective (speed)."""
    n = len(x0)
    sim = [list(x0)]
    for k in range(n):
        y = list(x0)
        y[k] = (1 + 0.05) * y[k] if y[k] != 0 else 0.00025
        sim.append(y)
    fsim = [f(v) for v in sim]
    sim, fsim = _sorted_simplex(sim, fsim)
    iterations = 1
    while iterations < maxiter:
        best, fbest = sim[0], fsim[0]
        if (_max_at_most((abs(v[i] - best[i]) for v in sim[1:] for i in range(n)), xatol)
                and _max_at_most((abs(fbest - fv) for fv in fsim[1:]), fatol)):
            break
        shrink = _replace_worst(f, sim, fsim)
        iterations += 1
        if shrink:
            for j in range(1, n + 1):
                sim[j] = [b + 0.5 * (v - b) for b, v in zip(best, sim[j], strict=True)]
                fsim[j] = f(sim[j])
            sim, fsim = _sorted_simplex(sim, fsim)
        else:
            _insert_last(sim, fsim)
    return sim[0]


def _sorted_simplex(sim: list[list[float]], fsim: list[float]
                    ) -> tuple[list[list[float]], list[float]]:
    """The vertices and their values, stably sorted by value."""
    order = sorted(range(len(fsim)), key=fsim.__getitem__)
    return [sim[i] for i in order], [fsim[i] for i in order]


def _replace_worst(f: Callable[[list[float]], float], sim: list[list[float]],
                   fsim: list[float]) -> bool:
    """One Nelder-Mead step on the worst vertex (reflection, expansion, outside or inside
    contraction), in place; True when none is accepted and the simplex must shrink."""
    n = len(sim) - 1
    xbar = [c / n for c in _column_sums(sim[:-1])]
    worst = sim[-1]
    xr = [2.0 * xb - 1.0 * xw for xb, xw in zip(xbar, worst, strict=True)]
    fxr = f(xr)
    if fxr < fsim[0]:
        xe = [3.0 * xb - 2.0 * xw for xb, xw in zip(xbar, worst, strict=True)]
        fxe = f(xe)
        sim[-1], fsim[-1] = (xe, fxe) if fxe < fxr else (xr, fxr)
        return False
    if fxr < fsim[-2]:
        sim[-1], fsim[-1] = xr, fxr
        return False
    if fxr < fsim[-1]:  # outside contraction
        xc = [1.5 * xb - 0.5 * xw for xb, xw in zip(xbar, worst, strict=True)]
        fxc = f(xc)
        if fxc <= fxr:
            sim[-1], fsim[-1] = xc, fxc
            return False
        return True
    xcc = [0.5 * xb + 0.5 * xw for xb, xw in zip(xbar, worst, strict=True)]  # inside
    fxcc = f(xcc)
    if fxcc < fsim[-1]:
        sim[-1], fsim[-1] = xcc, fxcc
        return False
    return True


def _max_at_most(values: Iterator[float], tol: float) -> bool:
    """``max(values) <= tol`` (Python's max: the first element, replaced by every later
    one that compares greater, so a leading NaN stays and a later one is passed over),
    stopping at the first running maximum above ``tol``: the answer is then False."""
    it = iter(values)
    m = next(it)
    if not m <= tol:
        return False
    for v in it:
        if v > m:
            m = v
            if not m <= tol:
                return False
    return True


def _insert_last(sim: list[list[float]], fsim: list[float]) -> None:
    """Restore the stable sort by value after only the last vertex changed: what
    ``sorted(range(n + 1), key=fsim.__getitem__)`` gives when the others are sorted.  The
    new vertex goes after every vertex whose value it does not undercut (stable: ties keep
    it last among equals) - for comparable values; with a NaN anywhere the full sort."""
    v = fsim[-1]
    if any(x != x for x in fsim):  # NaN: no total order, keep the sort's own answer
        order = sorted(range(len(fsim)), key=fsim.__getitem__)
        sim[:] = [sim[i] for i in order]
        fsim[:] = [fsim[i] for i in order]
        return
    j = len(fsim) - 1
    while j > 0 and v < fsim[j - 1]:
        j -= 1
    if j < len(fsim) - 1:
        sim.insert(j, sim.pop())
        fsim.insert(j, fsim.pop())


def _column_sums(rows: list[list[float]]) -> list[float]:
    """Sums down the columns, row after row (numpy's add.reduce over axis 0)."""
    out = list(rows[0])
    for r in rows[1:]:
        out = [a + b for a, b in zip(out, r, strict=True)]
    return out


__all__ = ["GRID", "XATOL", "FATOL", "MAX_ITER", "reduce_to_fotd", "nelder_mead"]
