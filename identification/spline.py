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

The fit with a given lambda is scipy's ``make_smoothing_spline`` algorithm (Woltring's
natural-spline basis, one banded solve), specialised to unit-spaced abscissas and unit
weights: scipy builds the penalty matrix with a Python call per sample (about 0.1 s on
10,000 samples, a fifth of an identification); at unit spacing every column of it is the
same divided-difference stencil, so it is built in one vectorised step.  The result is
the same spline (the same arithmetic; ``tests/test_ident_fit.py`` compares it to scipy's).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.fft import dct
from scipy.interpolate import BSpline
from scipy.linalg import solve_banded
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
    spl = smoothing_spline_unit(np.column_stack((y, u)), lam)
    return spl, lam


def _divided_difference_coefficients(x: np.ndarray) -> np.ndarray:
    """1 / prod_{k != i} (x_i - x_k): the weights of the divided difference on ``x``."""
    return np.array([1.0 / np.prod([x[i] - x[k] for k in range(x.size) if k != i])
                     for i in range(x.size)])


class _Band:
    """Entries of a sparse B-spline design matrix by (row, column), read from its CSR
    arrays at once: scipy's sparse indexing costs about 50 us per lookup and the slicing
    of its diagonals milliseconds on 10,000 samples (speed).  A cubic
    B-spline row has four neighbouring entries, so the matrix is a band."""

    def __init__(self, csr: Any):
        self.rows, self.cols = csr.shape
        r = np.repeat(np.arange(self.rows), np.diff(csr.indptr))
        off = csr.indices - r
        self.omin = int(off.min())
        self.band = np.zeros((int(off.max()) - self.omin + 1, self.rows))
        self.band[off - self.omin, r] = csr.data  # band[o - omin, r] = entry (r, r + o)

    def diagonal(self, offset: int, start: int, count: int) -> np.ndarray:
        """Entries (r, r + offset) for r = start .. start + count - 1."""
        return self.band[offset - self.omin, start:start + count].copy()

    def __getitem__(self, rc: tuple[int, int]) -> float:
        r, c = rc[0] % self.rows, rc[1] % self.cols
        o = c - r - self.omin
        return float(self.band[o, r]) if 0 <= o < self.band.shape[0] else 0.0


def smoothing_spline_unit(y: np.ndarray, lam: float) -> BSpline:
    """``make_smoothing_spline(arange(n), y, lam=lam)`` (unit weights), built in O(n) numpy.

    ``y`` has shape (n,) or (n, m) (m curves smoothed together).  The same steps as scipy's
    implementation (natural-spline basis, equations (2.1.7) and (2.2.10) of its reference
    [4]), with the penalty stencil of the interior points computed once.
    """
    y = np.ascontiguousarray(y, dtype=float)
    n = y.shape[0]
    if n <= 4:
        raise ValueError("x and y length must be at least 5")
    if not lam >= 0.0:
        raise ValueError("regularization parameter should be non-negative")
    x = np.arange(n, dtype=float)
    t = np.r_[[x[0]] * 3, x, [x[-1]] * 3]
    # extrapolate=True: the same matrix (every x lies within [t[3], t[n]]) without
    # scipy's bounds check, a Python min() and max() over the samples (speed)
    X_bspl = _Band(BSpline.design_matrix(x, t, 3, extrapolate=True).tocsr())
    X = np.zeros((5, n))
    for i in range(1, 4):
        X[i, 2:-2] = X_bspl.diagonal(3 - i, i, n - 4)
    X[1, 1] = X_bspl[0, 0]
    X[2, :2] = ((x[2] + x[1] - 2 * x[0]) * X_bspl[0, 0], X_bspl[1, 1] + X_bspl[1, 2])
    X[3, :2] = ((x[2] - x[0]) * X_bspl[1, 1], X_bspl[2, 2])
    X[1, -2:] = (X_bspl[-3, -3], (x[-1] - x[-3]) * X_bspl[-2, -2])
    X[2, -2:] = (X_bspl[-2, -3] + X_bspl[-2, -2], (2 * x[-1] - x[-2] - x[-3]) * X_bspl[-1, -1])
    X[3, -2] = X_bspl[-1, -1]
    wE = np.zeros((5, n))
    wE[2:, 0] = _divided_difference_coefficients(x[:3])
    wE[1:, 1] = _divided_difference_coefficients(x[:4])
    # interior: (x[j+2] - x[j-2]) * stencil(x[j-2:j+3]) = 4 * stencil(0..4) for every j
    wE[:, 2:n - 2] = ((x[4] - x[0]) * _divided_difference_coefficients(x[:5]))[:, None]
    wE[:-1, -2] = -_divided_difference_coefficients(x[-4:])
    wE[:-2, -1] = _divided_difference_coefficients(x[-3:])
    wE *= 6
    c = solve_banded((2, 2), X + lam * wE, y)
    c0, c1 = c[0:1, ...], c[1:2, ...]
    cm0, cm1 = c[-1:-2:-1, ...], c[-2:-3:-1, ...]
    c_ = np.r_[c0 * (t[5] + t[4] - 2 * t[3]) + c1,
               c0 * (t[5] - t[3]) + c1,
               c[1:-1, ...],
               cm0 * (t[-4] - t[-6]) + cm1,
               cm0 * (2 * t[-4] - t[-5] - t[-6]) + cm1]
    return BSpline.construct_fast(t, c_, 3, axis=0)


__all__ = ["LOG_LAM_RANGE", "gcv_lambda", "smooth_pair", "smoothing_spline_unit"]
