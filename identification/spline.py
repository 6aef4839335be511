"""Cubic smoothing splines with the smoothing chosen by generalised cross-validation.

The paper's J_alpha (eq. 5) is a cubic smoothing spline.  Time is normalised to unit sample
spacing (x = (t - t0)/h) so the smoothing parameter search is well posed whatever h is.

Choosing lambda: scipy's ``make_smoothing_spline(lam=None)`` runs GCV but costs ~3 s on
10,000 samples.  We evaluate GCV instead on the discrete analogue of the spline penalty
(sum of squared second differences ~ integral of g''^2 at unit spacing), whose influence
matrix is diagonalised by the DCT-II (eigenvalues (2 - 2cos(pi k/n))^2): each GCV
evaluation is O(n) and the whole search takes about a millisecond.  The cubic smoothing
spline is then fitted with that lambda (one banded solve).

u is smoothed with the *same* lambda as y (chosen by GCV on y): the same linear smoother on
both sides keeps the differential equations (6a-c) consistent between the smoothed signals
(as in state-variable-filter identification), while u itself is noise-free and GCV on it
would pick an interpolating spline that rings at every relay step.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import dct
from scipy.interpolate import BSpline, make_smoothing_spline
from scipy.optimize import minimize_scalar

LOG_LAM_RANGE = (-4.0, 12.0)


def gcv_lambda(y: np.ndarray) -> float:
    """GCV-optimal smoothing parameter for unit-spaced samples ``y`` (see module doc)."""
    n = y.size
    yk2 = dct(y - y.mean(), norm="ortho") ** 2
    mu = (2.0 - 2.0 * np.cos(np.pi * np.arange(n) / n)) ** 2

    def gcv(loglam: float) -> float:
        g = 1.0 / (1.0 + 10.0**loglam * mu)
        rss = np.dot((1.0 - g) ** 2, yk2)
        return n * rss / (n - g.sum()) ** 2

    grid = np.linspace(*LOG_LAM_RANGE, 33)
    vals = [gcv(v) for v in grid]
    i = int(np.argmin(vals))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if hi <= lo:
        return float(10.0 ** grid[i])
    res = minimize_scalar(gcv, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3})
    return float(10.0 ** res.x)


def smooth_pair(y: np.ndarray, u: np.ndarray, lam: float | None = None) -> tuple[BSpline, float]:
    """Smoothing spline of (y, u) on x = 0..n-1 (one 2-column spline) and the lambda used."""
    if lam is None:
        lam = gcv_lambda(y)
    x = np.arange(y.size, dtype=float)
    spl = make_smoothing_spline(x, np.column_stack((y, u)), lam=lam)
    return spl, lam


__all__ = ["LOG_LAM_RANGE", "gcv_lambda", "smooth_pair"]
