"""Initial values: least squares on the differential equations over a grid of delays.

With the smoothing splines y^, u^ (unit sample spacing x = t/h), for each delay D (samples)
the paper's equations (6a-c) plus a constant (the operating point) are linear in the
parameters:

    FOTD   y^'  = -a0 y^           + b0 u^(x-D)                + c
    SOTD   y^'' = -a1 y^' - a0 y^  + b0 u^(x-D)                + c
    SOZTD  y^'' = -a1 y^' - a0 y^  + b1 u^'(x-D) + b0 u^(x-D)   + c

The TOZTD has no candidates here: its equation needs the third derivative of y^, which the
cubic smoothing spline gives only piecewise constant; it starts from the second-order
optima instead (:func:`.fit.nested_starts`).

Before the log starts u^ is held at its first value.  Delays are multiples of half a
sample, so u^(x - D) is read from one half-sample table shared by the models.  The rows are
the interior samples,
evenly thinned to at most ``MAX_ROWS`` (this stage only gives starting values; the
refinement uses every sample).  All local minima of the residual over the delay grid are
returned, best first, so the refinement can start from the few most promising ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline

MAX_ROWS = 2000
RESIDUAL_BLOCK = 16  # delays per block of the residual computation (:func:`_batched_lstsq`)
# poles and numerator coefficients; "totd" (three poles, no zero) is internal: the
# real-pole alternative of a TOZTD (:func:`.identify.real_pole_toztd`), reported as a TOZTD
ORDER = {"fotd": 1, "sotd": 2, "soztd": 2, "toztd": 3, "totd": 3}
NUMERATOR = {"fotd": 1, "sotd": 1, "soztd": 2, "toztd": 2, "totd": 1}
# relative degree one (FOTD, SOZTD): the simulated output jumps with the held input, so
# the cost has a kink wherever the delay crosses a whole sample (:func:`.fit._segments`)
RELATIVE_DEGREE = {k: ORDER[k] - NUMERATOR[k] + 1 for k in ORDER}


@dataclass
class Candidate:
    """Starting values in physical units: denominator tail a, numerator b, delay L (s)."""

    a: np.ndarray
    b: np.ndarray
    delay: float
    residual: float


def delay_grid(n: int) -> np.ndarray:
    """Delays in samples, multiples of 0.5: every 0.5 up to 20, then ~geometric to n/3."""
    dense = np.arange(0.0, 20.0, 0.5)
    top = max(n / 3.0, 21.0)
    geo = np.unique(np.round(np.geomspace(20.0, top, 50) * 2.0) / 2.0)
    return np.concatenate((dense, geo))


class SplineTable:
    """The spline values the delay grid needs, evaluated once for all models: y^, y^',
    y^'' on the rows and u^, u^' on a half-sample grid (so u^(x - D) is a lookup)."""

    def __init__(self, spl: BSpline, n: int):
        margin = min(5, n // 10)
        rows = np.arange(margin, n - margin)
        if rows.size > MAX_ROWS:
            rows = rows[np.linspace(0, rows.size - 1, MAX_ROWS).astype(int)]
        self.n = n
        self.rows = rows
        x = rows.astype(float)
        # each column of the (y, u) spline on its own: y only on the rows, u only on the
        # half-sample grid (the columns are independent: the same values, half the work)
        c = np.asarray(spl.c)
        if c.ndim == 2 and c.shape[1] == 2:
            spl_y = BSpline.construct_fast(spl.t, np.ascontiguousarray(c[:, 0]), spl.k)
            spl_u = BSpline.construct_fast(spl.t, np.ascontiguousarray(c[:, 1]), spl.k)
            self.Y, self.Y1, self.Y2 = (spl_y(x, k) for k in (0, 1, 2))
            xh = np.arange(0.0, n, 0.5)
            self.U = spl_u(xh)
            self.U1 = spl_u(xh, 1)
        else:
            self.Y, self.Y1, self.Y2 = (spl(x, k)[:, 0] for k in (0, 1, 2))
            xh = np.arange(0.0, n, 0.5)
            self.U = spl(xh)[:, 1]
            self.U1 = spl(xh, 1)[:, 1]
        self._cache_key: bytes | None = None
        self._cache: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 0)), np.zeros((0, 0)))

    def u_delayed(self, D: float) -> tuple[np.ndarray, np.ndarray]:
        """u^(x - D) and u^'(x - D) on the rows; held at u^(0) (slope 0) before the start."""
        idx = 2 * self.rows - int(round(2 * D))
        before = idx < 0
        idx = np.where(before, 0, idx)
        return self.U[idx], np.where(before, 0.0, self.U1[idx])

    def u_delayed_all(self, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`u_delayed` for every delay of ``grid`` at once: arrays (delays, rows),
        computed once and shared by the models."""
        key = grid.tobytes()
        if self._cache_key != key:
            # index j + 1 into the tables with one leading entry (u^(0), slope 0), clipped
            # at 0: the values before the start without masks (speed)
            j = (2 * self.rows + 1)[None, :] - np.round(2 * grid).astype(int)[:, None]
            U = np.concatenate((self.U[:1], self.U))
            U1 = np.concatenate(([0.0], self.U1))
            self._cache = (np.take(U, j, mode="clip"), np.take(U1, j, mode="clip"))
            self._cache_key = key
        return self._cache


def _batched_lstsq(F: np.ndarray, V: list[np.ndarray],
                   target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ``target`` on the columns [F, V_D] for every delay D at once.

    F (R, f): the columns shared by all delays; V: the delayed-input columns, each (nD, R)
    (row D = that column at delay D).  Normal equations with the columns scaled to unit
    norm (one batched solve), then the residual computed directly (not from the normal
    equations, so a near-exact fit keeps its ordering).  Returns theta (nD, f + v) and the
    residual sums of squares (nD,).  A delay whose scaled Gram matrix is (nearly) singular
    is solved by ``lstsq`` instead.
    """
    nD = V[0].shape[0]
    f, v = F.shape[1], len(V)
    G = np.empty((nD, f + v, f + v))
    G[:, :f, :f] = F.T @ F
    for j, Vj in enumerate(V):
        FVj = Vj @ F  # (nD, f)
        G[:, :f, f + j] = FVj
        G[:, f + j, :f] = FVj
        for i in range(j + 1):
            G[:, f + i, f + j] = G[:, f + j, f + i] = np.einsum("dr,dr->d", V[i], Vj)
    rhs = np.empty((nD, f + v))
    rhs[:, :f] = F.T @ target
    for j, Vj in enumerate(V):
        rhs[:, f + j] = Vj @ target
    scale = np.sqrt(np.einsum("dii->di", G))
    scale[scale == 0] = 1.0
    Gs = G / (scale[:, :, None] * scale[:, None, :])
    theta = np.full((nD, f + v), np.nan)
    with np.errstate(all="ignore"):
        ok = np.linalg.cond(Gs) < 1e12
    if np.any(ok):
        theta[ok] = np.linalg.solve(Gs[ok], (rhs / scale)[ok][..., None])[..., 0]
    theta /= scale
    for k in np.flatnonzero(~ok):
        X = np.column_stack((F, *(Vj[k] for Vj in V)))
        sc = np.linalg.norm(X, axis=0)
        sc[sc == 0] = 1.0
        th, *_ = np.linalg.lstsq(X / sc, target, rcond=None)
        theta[k] = th / sc
    # the residuals in blocks of delays that stay in the cache (speed: the whole
    # (delays x rows) matrix at once took twice as long), the same arithmetic per row
    FT = np.ascontiguousarray(F.T)
    rss = np.empty(nD)
    for s in range(0, nD, RESIDUAL_BLOCK):
        e = min(s + RESIDUAL_BLOCK, nD)
        r = target[None, :] - theta[s:e, :f] @ FT
        for j, Vj in enumerate(V):
            r -= theta[s:e, f + j, None] * Vj[s:e]
        rss[s:e] = np.einsum("dr,dr->d", r, r)
    return theta, rss


def initial_candidates(table: SplineTable, h: float, kind: str,
                       keep: int = 3) -> list[Candidate]:
    """Least-squares (a, b) for each delay of :func:`delay_grid`; the ``keep`` best minima.

    All delays in one batched solve (:func:`_batched_lstsq`; the columns of the equations
    above in the same order: poles, input terms, constant)."""
    Y, Y1, Y2 = table.Y, table.Y1, table.Y2
    order = ORDER[kind]
    if order > 2:  # no third derivative of a cubic spline (module doc)
        return []
    target = Y1 if order == 1 else Y2
    grid = delay_grid(table.n)
    UD, U1D = table.u_delayed_all(grid)
    poles = np.column_stack([-Y] if order == 1 else [-Y1, -Y])
    F = np.column_stack((poles, np.ones_like(Y)))
    V = [U1D, UD] if kind == "soztd" else [UD]
    theta_fv, res_a = _batched_lstsq(F, V, target)
    # back to the column order [poles, (U1,) U, 1]
    sols = np.concatenate((theta_fv[:, :order], theta_fv[:, F.shape[1]:],
                           theta_fv[:, order:F.shape[1]]), axis=1)
    is_min = np.r_[True, res_a[1:] <= res_a[:-1]] & np.r_[res_a[:-1] <= res_a[1:], True]
    idx = [int(i) for i in np.argsort(res_a) if is_min[i]][:keep]
    out = []
    for i in idx:
        th = sols[i]
        if order == 1:
            a = np.array([th[0] / h])
            b = np.array([th[1] / h])
        else:
            a = np.array([th[0] / h, th[1] / h**2])
            b = (np.array([th[2] / h, th[3] / h**2]) if kind == "soztd"
                 else np.array([th[2] / h**2]))
        out.append(Candidate(a, b, float(grid[i] * h), float(res_a[i])))
    return out


__all__ = ["MAX_ROWS", "ORDER", "NUMERATOR", "RELATIVE_DEGREE", "Candidate", "delay_grid",
           "SplineTable", "initial_candidates"]
