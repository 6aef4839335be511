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
meaningful in every direction.  A few starting points (the best minima of the delay grid)
are screened with one cost evaluation each; the best is refined.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import nlopt
import numpy as np
from scipy.signal import lfilter

from .initial import ORDER, Candidate
from .models import Model, build, delayed, zoh_filters

MAX_EVAL = 400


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


class Projection:
    """Cost of (a, L) with the linear parameters projected out (see module doc)."""

    def __init__(self, kind: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, h: float,
                 drift: bool = True, initial_state: bool = True):
        self.kind = kind
        self.n = ORDER[kind]
        self.h = h
        self.y = y
        self.du = u - u[0]
        self.N = y.size
        self.tn = (t - t[0]) / max(t[-1] - t[0], h)
        self.impulse = np.zeros(self.N)
        self.impulse[0] = 1.0
        self.nforced = 2 if kind == "soztd" else 1
        self.drift = drift
        self.initial_state = initial_state
        self.k = self.nforced + 1 + int(drift) + (self.n if initial_state else 0)
        self.X = np.empty((self.N, self.k))
        self.X[:, self.nforced] = 1.0
        if drift:
            self.X[:, self.nforced + 1] = self.tn
        self.evaluations = 0

    def design(self, a: np.ndarray, L: float) -> np.ndarray:
        nums, den, d = zoh_filters(a, L, self.h)
        X = self.X
        du = delayed(self.du, d)
        if self.kind == "soztd":
            X[:, 0] = lfilter(nums[0], den, du)
            X[:, 1] = lfilter(nums[1], den, du)
        else:
            X[:, 0] = lfilter(nums[-1], den, du)
        if self.initial_state:
            free = lfilter([1.0], den, self.impulse)
            j = self.nforced + 1 + int(self.drift)
            X[:, j] = free
            if self.n == 2:
                X[0, j + 1] = 0.0
                X[1:, j + 1] = free[:-1]
        return X

    def solve(self, a: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
        """Linear parameters and residual for (a, L)."""
        X = self.design(a, L)
        scale = np.sqrt(np.einsum("ij,ij->j", X, X))
        scale[scale == 0] = 1.0
        Xs = X / scale
        G = Xs.T @ Xs
        c = Xs.T @ self.y
        theta, *_ = np.linalg.lstsq(G, c, rcond=1e-12)
        theta = theta / scale
        r = self.y - X @ theta
        return theta, r

    def cost(self, a: np.ndarray, L: float) -> float:
        self.evaluations += 1
        if not (np.all(np.isfinite(a)) and np.isfinite(L)):
            return float("inf")
        _, r = self.solve(a, L)
        v = float(r @ r) / self.N
        return v if np.isfinite(v) else float("inf")


def refine(kind: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, h: float,
           starts: list[Candidate], max_eval: int = MAX_EVAL, drift: bool = True,
           initial_state: bool = True) -> FitResult:
    """Best model of ``kind`` from the starting candidates (see module doc)."""
    proj = Projection(kind, t, u, y, h, drift, initial_state)
    duration = max(t[-1] - t[0], h)
    n = ORDER[kind]
    l_max = 0.5 * duration

    def clean(c: Candidate) -> tuple[np.ndarray, float]:
        a = np.maximum(np.asarray(c.a, dtype=float), 0.0)
        if n == 2:
            a[0] = max(a[0], 1e-3 / duration)
        else:
            a[0] = max(a[0], 0.0)
        return a, float(np.clip(c.delay, 0.0, l_max))

    screened = []
    for c in starts:
        a, L = clean(c)
        screened.append((proj.cost(a, L), a, L))
    screened.sort(key=lambda s: s[0])
    _, a0v, L0 = screened[0]

    floors = np.array([1.0 / duration]) if n == 1 else np.array([1.0 / duration,
                                                                   1.0 / duration**2])
    sa = np.maximum(a0v, floors)
    sL = max(L0, h)
    scale = np.concatenate((sa, [sL]))
    x0 = np.concatenate((a0v, [L0])) / scale
    ub = np.concatenate((np.maximum(1e3, 1e3 * floors / sa), [l_max / sL]))
    x0 = np.clip(x0, 0.0, ub)

    def f(x, grad):
        p = x * scale
        return proj.cost(p[:n], p[n])

    opt = nlopt.opt(nlopt.LN_BOBYQA, n + 1)
    opt.set_lower_bounds(np.zeros(n + 1))
    opt.set_upper_bounds(ub)
    opt.set_min_objective(f)
    opt.set_xtol_rel(1e-7)
    opt.set_ftol_rel(1e-12)
    opt.set_maxeval(max_eval)
    step = np.concatenate((np.full(n, 0.3), [max(0.3 * L0, h) / sL]))
    opt.set_initial_step(np.minimum(step, np.maximum(ub - x0, 1e-3)))
    try:
        xbest = opt.optimize(x0)
    except (nlopt.RoundoffLimited, ValueError):
        xbest = x0
    p = xbest * scale
    if proj.cost(p[:n], p[n]) > screened[0][0]:
        p = np.concatenate((a0v, [L0]))
    a, L = p[:n], float(p[n])
    theta, r = proj.solve(a, L)
    b = theta[: proj.nforced]
    offset = float(theta[proj.nforced])
    drift_n = float(theta[proj.nforced + 1]) if drift else 0.0
    model = build(kind, a, b, L)
    mse = float(r @ r) / proj.N
    dev = np.linalg.norm(y - y.mean())
    fit = 100.0 * (1.0 - np.linalg.norm(r) / dev) if dev > 0 else 0.0
    return FitResult(model, mse, float(fit), y - r, offset + 0.0, drift_n / duration,
                     proj.evaluations, {"a": [float(v) for v in a0v], "delay": float(L0)})
