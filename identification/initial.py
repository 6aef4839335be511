"""Initial values: least squares on the differential equations over a grid of delays.

With the smoothing splines y^, u^ (unit sample spacing x = t/h), for each delay D (samples)
the paper's equations (6a-c) plus a constant (the operating point) are linear in the
parameters:

    FOTD   y^'  = -a0 y^           + b0 u^(x-D)                + c
    SOTD   y^'' = -a1 y^' - a0 y^  + b0 u^(x-D)                + c
    SOZTD  y^'' = -a1 y^' - a0 y^  + b1 u^'(x-D) + b0 u^(x-D)   + c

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
ORDER = {"fotd": 1, "sotd": 2, "soztd": 2}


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
        self.Y, self.Y1, self.Y2 = (spl(x, k)[:, 0] for k in (0, 1, 2))
        xh = np.arange(0.0, n, 0.5)
        self.U = spl(xh)[:, 1]
        self.U1 = spl(xh, 1)[:, 1]

    def u_delayed(self, D: float) -> tuple[np.ndarray, np.ndarray]:
        """u^(x - D) and u^'(x - D) on the rows; held at u^(0) (slope 0) before the start."""
        idx = 2 * self.rows - int(round(2 * D))
        before = idx < 0
        idx = np.where(before, 0, idx)
        return self.U[idx], np.where(before, 0.0, self.U1[idx])


def initial_candidates(table: SplineTable, h: float, kind: str,
                       keep: int = 3) -> list[Candidate]:
    """Least-squares (a, b) for each delay of :func:`delay_grid`; the ``keep`` best minima."""
    Y, Y1, Y2 = table.Y, table.Y1, table.Y2
    order = ORDER[kind]
    target = Y1 if order == 1 else Y2
    grid = delay_grid(table.n)
    ones = np.ones_like(Y)
    sols, res = [], []
    for D in grid:
        U, U1 = table.u_delayed(D)
        cols = [-Y] if order == 1 else [-Y1, -Y]
        if kind == "soztd":
            cols.append(U1)
        cols += [U, ones]
        X = np.column_stack(cols)
        scale = np.linalg.norm(X, axis=0)
        scale[scale == 0] = 1.0
        theta, *_ = np.linalg.lstsq(X / scale, target, rcond=None)
        theta /= scale
        r = target - X @ theta
        sols.append(theta)
        res.append(float(r @ r))
    res_a = np.asarray(res)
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


__all__ = ["MAX_ROWS", "ORDER", "Candidate", "delay_grid", "SplineTable",
           "initial_candidates"]
