"""Refinement: minimise the simulation error of the model driven by the logged u, with NLopt.

The model output is simulated *exactly* for the piecewise-constant controller output: the
continuous model is discretised with zero-order hold and the fractional delay
L = d h + tau (:func:`identification.models.zoh_filters`) and run with ``lfilter``.

Variable projection.  Given the denominator A(s) and the delay L, the simulated output is
linear in everything else:

    y_k ~ sum_i b_i [s^i/A e^{-Ls} (u - u_0)]_k + c + r t_k + sum_j x_j [free response j]_k

(numerator coefficients b_i, offset c, drift r and the n initial-state directions: the
experiment may start away from stationarity; the free response of the discrete model spans
the effect of any initial state and of the input held before the start).  These are
eliminated by linear least squares inside each cost evaluation, so NLopt only searches the
poles and the delay: 2 parameters for FOTD (a0, L), 3 for SOTD/SOZTD (a1, a0, L).  That
small, well-scaled problem needs some tens to a couple of hundred evaluations.

Algorithm: NLopt ``LN_BOBYQA`` (Powell's derivative-free bound-constrained quadratic-model
method).  Derivative-free because the cost is only piecewise smooth in L (the split of L
into whole samples and a fraction), bound-constrained because L >= 0 and a1, a0 >= 0 (a0 = 0
is an integrating process, reachable on the bound), and model-based so it converges in few
evaluations on this smooth, low-dimensional least-squares surface.  The parameters are
scaled by their starting values (from the delay-grid least squares) so a unit step is
meaningful in every direction.

Stages per model: (1) screen starting points with one cost evaluation each: the best
minima of the delay-grid least squares (clamped to the bounds) and, at their delays, time
constants spread over the record (the least squares can give an unstable a0); (2) BOBYQA
from the best, without drift, restarted from its own result (fresh trust region) while
that lowers the cost by more than 0.1 % (measured: a noise-free SOZTD fit stalled at 18 %
parameter error, the restart reached 1e-6); (3) for FOTD/SOZTD (relative degree one: the cost has a
V-shaped kink wherever L is a whole number of samples) the poles re-optimised with L on the
nearest whole sample, kept if better (:func:`_polish_kink`); (4) a warm-started BOBYQA
with a drift regressor, kept only if BIC prefers it (a drift is nearly collinear with the
slow modes of a lag-dominated process and costs accuracy when there is none).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import nlopt
import numpy as np
from scipy.signal import lfilter

from .initial import ORDER, Candidate
from .models import Model, build, delayed, zoh_filters

MAX_EVAL = 400
DRIFT_EVAL = 40  # the warm-started refit with a drift regressor
POLISH_EVAL = 100  # poles at a whole-sample delay (see _polish_kink)
RESTARTS = 2  # BOBYQA restarted from its own result while that still lowers the cost
SECOND_START = 4.0  # run BOBYQA from the other start too if it screens within this factor


@dataclass
class FitResult:
    model: Model
    mse: float
    fit_percent: float
    yhat: np.ndarray
    offset: float
    drift: float
    evaluations: int
    start: dict = field(default_factory=dict)
    a: np.ndarray = field(default_factory=lambda: np.zeros(0))  # denominator tail
    L: float = 0.0
    theta: np.ndarray = field(default_factory=lambda: np.zeros(0))  # projected parameters
    drift_used: bool = False
    initial_state_used: bool = False
    fixed_offset: float | None = None  # the operating point measured before the relay


class Projection:
    """Cost of (a, L) with the linear parameters projected out (see module doc)."""

    def __init__(self, kind: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, h: float,
                 drift: bool = True, initial_state: bool = True,
                 offset: float | None = None):
        self.kind = kind
        self.n = ORDER[kind]
        self.h = h
        self.fixed_offset = offset  # None: estimated (a regressor); else y - offset is fitted
        self.y = y if offset is None else y - offset
        self.du = u - u[0]
        self.N = y.size
        self.tn = (t - t[0]) / max(t[-1] - t[0], h)
        self.impulse = np.zeros(self.N)
        self.impulse[0] = 1.0
        self.nforced = 2 if kind == "soztd" else 1
        self.drift = drift
        self.initial_state = initial_state
        self.i_offset = self.nforced if offset is None else -1
        self.i_drift = self.nforced + int(offset is None) if drift else -1
        self.i_state = self.nforced + int(offset is None) + int(drift)
        self.k = self.i_state + (self.n if initial_state else 0)
        self.X = np.empty((self.k, self.N))  # regressors as rows: contiguous writes
        if offset is None:
            self.X[self.i_offset] = 1.0
        if drift:
            self.X[self.i_drift] = self.tn
        self.yy = float(self.y @ self.y)
        self.evaluations = 0

    def offset_of(self, theta: np.ndarray) -> float:
        return float(theta[self.i_offset]) if self.fixed_offset is None else self.fixed_offset

    def drift_of(self, theta: np.ndarray) -> float:
        """The drift per unit of normalised time (see ``tn``)."""
        return float(theta[self.i_drift]) if self.drift else 0.0

    def design(self, a: np.ndarray, L: float) -> np.ndarray:
        nums, den, d = zoh_filters(a, L, self.h)
        X = self.X
        du = delayed(self.du, d)
        if self.kind == "soztd":
            X[0] = lfilter(nums[0], den, du)
            X[1] = lfilter(nums[1], den, du)
        else:
            X[0] = lfilter(nums[-1], den, du)
        if self.initial_state:
            free = lfilter([1.0], den, self.impulse)
            j = self.i_state
            X[j] = free
            if self.n == 2:
                X[j + 1, 0] = 0.0
                X[j + 1, 1:] = free[:-1]
        return X

    def solve(self, a: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
        """Linear parameters and residual for (a, L)."""
        X = self.design(a, L)
        G = X @ X.T
        c = X @ self.y
        scale = np.sqrt(np.diag(G))
        scale[scale == 0] = 1.0
        theta, *_ = np.linalg.lstsq(G / np.outer(scale, scale), c / scale, rcond=1e-12)
        theta = theta / scale
        r = self.y - theta @ X
        return theta, r

    def cost(self, a: np.ndarray, L: float) -> float:
        self.evaluations += 1
        if not (np.all(np.isfinite(a)) and np.isfinite(L)):
            return float("inf")
        _, r = self.solve(a, L)
        v = float(r @ r) / self.N
        return v if np.isfinite(v) else float("inf")


def _starts(kind: str, starts: list[Candidate], duration: float, h: float,
            l_max: float) -> list[tuple[np.ndarray, float]]:
    """The least-squares candidates (clamped to the bounds) plus, at each of their delays,
    a few time constants spread over the record (the LS can land on an unstable a0)."""
    n = ORDER[kind]
    out = []
    for c in starts:
        a = np.maximum(np.asarray(c.a, dtype=float), 0.0)
        if n == 2:
            a[0] = max(a[0], 1e-3 / duration)
        L = float(np.clip(c.delay, 0.0, l_max))
        out.append((a, L))
        for frac in (0.03, 0.1, 0.3, 1.0):
            p = 1.0 / (frac * duration)
            out.append((np.array([p]) if n == 1 else np.array([2 * p, p * p]), L))
    return out


def _optimise(proj: Projection, a0v: np.ndarray, L0: float, duration: float, h: float,
              max_eval: int, step_frac: float = 0.3,
              l_range: tuple[float, float] | None = None) -> tuple[np.ndarray, float, float]:
    """BOBYQA on (a, L) scaled by the start, L within ``l_range``; returns (a, L, cost)."""
    n = proj.n
    l_lo, l_max = l_range if l_range is not None else (0.0, 0.5 * duration)
    L0 = float(np.clip(L0, l_lo, l_max))
    floors = np.array([1.0 / duration]) if n == 1 else np.array([1.0 / duration,
                                                                   1.0 / duration**2])
    sa = np.maximum(a0v, floors)
    sL = max(L0, h)
    scale = np.concatenate((sa, [sL]))
    ub = np.concatenate((np.maximum(1e3, 1e3 * floors / sa), [l_max / sL]))
    lb = np.concatenate((np.zeros(n), [l_lo / sL]))
    x0 = np.clip(np.concatenate((a0v, [L0])) / scale, lb, ub)
    c0 = proj.cost(a0v, L0)

    def f(x, grad):
        p = x * scale
        return proj.cost(p[:n], p[n])

    opt = nlopt.opt(nlopt.LN_BOBYQA, n + 1)
    opt.set_lower_bounds(lb)
    opt.set_upper_bounds(ub)
    opt.set_min_objective(f)
    opt.set_xtol_rel(1e-6)
    opt.set_ftol_rel(1e-10)
    opt.set_maxeval(max_eval)
    step = np.concatenate((np.full(n, step_frac), [max(step_frac * L0, h) / sL]))
    step = np.maximum(np.minimum(step, 0.45 * (ub - lb)), 1e-12)
    opt.set_initial_step(step)
    try:
        xbest = opt.optimize(x0)
        cbest = opt.last_optimum_value()
    except (nlopt.RoundoffLimited, ValueError, RuntimeError, nlopt.invalid_argument):
        xbest, cbest = x0, c0
    if not np.isfinite(cbest) or cbest > c0:
        return a0v, L0, c0
    p = xbest * scale
    return p[:n], float(p[n]), float(cbest)


def _polish_kink(proj: Projection, a: np.ndarray, L: float, cost: float, duration: float,
                 h: float) -> tuple[np.ndarray, float, float]:
    """Re-optimise the poles with L fixed on the nearest whole number of samples.

    With relative degree one (FOTD, SOZTD with b1 != 0) the sampled response to a step of
    the held input has a kink wherever L crosses a whole number of samples: the cost is
    V-shaped in L there, steep next to flat directions in the poles, and BOBYQA's quadratic
    model stalls near it (measured: 5 % pole errors on noise-free data with L = 16 h).  A
    delay of a whole number of samples is common, so the optimum on that kink is tried
    with a smooth 1-2 parameter search and kept if it is better.
    """
    Lk = float(np.round(L / h)) * h
    if Lk > 0.5 * duration:
        return a, L, cost
    n = proj.n
    floors = np.full(n, 1.0 / duration) if n == 1 else np.array([1.0 / duration,
                                                                   1.0 / duration**2])
    sa = np.maximum(a, floors)

    def f(x, grad):
        return proj.cost(x * sa, Lk)

    opt = nlopt.opt(nlopt.LN_BOBYQA, n)
    opt.set_lower_bounds(np.zeros(n))
    opt.set_upper_bounds(np.full(n, 1e3) * np.maximum(1.0, floors / sa))
    opt.set_min_objective(f)
    opt.set_xtol_rel(1e-8)
    opt.set_ftol_rel(1e-14)
    opt.set_maxeval(POLISH_EVAL)
    opt.set_initial_step(np.full(n, 0.05))
    try:
        x = opt.optimize(a / sa)
        c = opt.last_optimum_value()
    except (nlopt.RoundoffLimited, ValueError, RuntimeError, nlopt.invalid_argument):
        return a, L, cost
    if np.isfinite(c) and c < cost:
        return x * sa, Lk, float(c)
    return a, L, cost


def nested_starts(kind: str, simpler: FitResult | None, h: float) -> list[tuple[np.ndarray, float]]:
    """Starting points for ``kind`` that contain the simpler model's optimum.

    SOZTD from the SOTD optimum: the same (a, L) with b1 free (projected out), so the start
    is at least as good as the SOTD.  SOTD from the FOTD optimum b0/(s + a0) e^{-Ls}: a fast
    second pole p, (s + a0)(s + p), 1/p = 1e-6 h, the delay shortened by 1/p (the FOTD's
    cost to ~1e-12 relative, measured; 1/p = 0.01 h was 0.5 % worse next to a whole-sample
    delay), and a few slower p, the delay again shortened by 1/p.
    """
    if simpler is None:
        return []
    den = np.asarray(simpler.model.den, dtype=float)
    L = float(simpler.model.delay)
    if kind == "soztd" and den.size == 3:
        return [(den[1:].copy(), L)]
    if kind == "sotd" and den.size == 2:
        a0 = max(float(den[1]), 0.0)
        out = []
        for tc in (1e-6 * h, 0.3 * h, h, 0.3 * max(L, h)):
            p = 1.0 / tc
            out.append((np.array([a0 + p, a0 * p]), max(L - tc, 0.0)))
        return out
    return []


def refine(kind: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, h: float,
           starts: list[Candidate], max_eval: int = MAX_EVAL, drift: bool = False,
           initial_state: bool = False,
           extra_starts: list[tuple[np.ndarray, float]] | tuple = (),
           warm: tuple[np.ndarray, float] | None = None,
           offset: float | None = None) -> FitResult:
    """Best model of ``kind`` from the starting candidates (see module doc).

    ``drift`` / ``initial_state`` add the drift and initial-state regressors (the caller
    decides whether the record supports them, see :func:`identification.identify`).
    ``offset``: the output's operating point when it was measured (the noise phase before
    the relay); None estimates it.  ``extra_starts`` are screened with the least-squares
    candidates (the nested starts from the simpler model's optimum).  ``warm`` = (a, L):
    a short warm-started refit only (``max_eval`` evaluations), as used when nuisance
    regressors are added to a fit.
    """
    duration = max(t[-1] - t[0], h)
    l_max = 0.5 * duration
    proj = Projection(kind, t, u, y, h, drift, initial_state, offset)
    if warm is not None:
        a_s, L_s = np.asarray(warm[0], dtype=float), float(warm[1])
        a, L, cost = _optimise(proj, a_s, L_s, duration, h, max_eval, step_frac=0.1)
    else:
        cands = _starts(kind, starts, duration, h, l_max)
        cands += [(np.maximum(np.asarray(a, dtype=float), 0.0), float(np.clip(L, 0.0, l_max)))
                  for a, L in extra_starts]
        screened = sorted(((proj.cost(a, L), i, a, L) for i, (a, L) in enumerate(cands)),
                          key=lambda s: (s[0], s[1]))
        best = None
        # BOBYQA from the best screened start and from the best nested start (if different):
        # the nested start guarantees a richer model never ends worse than the simpler one
        n_ls = len(cands) - len(extra_starts)
        own = [s for s in screened if s[1] < n_ls]
        nested = [s for s in screened if s[1] >= n_ls]
        firsts = sorted(own[:1] + nested[:1], key=lambda s: s[0])
        for j, (c_s0, _, a_s0, L_s0) in enumerate(firsts):
            # the second start only where it may lead elsewhere (it screens within
            # SECOND_START of the first) or where the first run ended worse than it starts
            if j and c_s0 > SECOND_START * firsts[0][0] and best is not None \
                    and best[2] <= c_s0:
                continue
            a1, L1, c1 = _optimise(proj, a_s0, L_s0, duration, h, max_eval)
            for _ in range(RESTARTS):  # BOBYQA can stop early when its trust region shrinks
                a2, L2, c2 = _optimise(proj, a1, L1, duration, h, max_eval // 2)
                improved = c2 < c1 * (1.0 - 1e-3)
                if c2 < c1:
                    a1, L1, c1 = a2, L2, c2
                if not improved:
                    break
            if best is None or c1 < best[2]:
                best = (a1, L1, c1, a_s0, L_s0)
        assert best is not None
        a, L, cost, a_s, L_s = best
        if kind != "sotd":
            a, L, cost = _polish_kink(proj, a, L, cost, duration, h)
    evaluations = proj.evaluations
    theta, r = proj.solve(a, L)
    b = theta[: proj.nforced]
    offset = proj.offset_of(theta)
    drift_n = proj.drift_of(theta)
    model = build(kind, a, b, L)
    mse = float(r @ r) / proj.N
    dev = np.linalg.norm(y - y.mean())
    fit = 100.0 * (1.0 - np.linalg.norm(r) / dev) if dev > 0 else 0.0
    return FitResult(model, mse, float(fit), y - r, offset, drift_n / duration, evaluations,
                     {"a": [float(v) for v in a_s], "delay": float(L_s),
                      "drift_estimated": proj.drift, "initial_state": proj.initial_state},
                     a=np.asarray(a, dtype=float), L=float(L), theta=theta,
                     drift_used=proj.drift, initial_state_used=proj.initial_state,
                     fixed_offset=proj.fixed_offset)


__all__ = ["MAX_EVAL", "DRIFT_EVAL", "POLISH_EVAL", "RESTARTS", "SECOND_START",
           "FitResult", "Projection", "nested_starts", "refine"]
