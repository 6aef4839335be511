"""Refinement: minimise the simulation error of the model driven by the logged u.

The model output is simulated *exactly* for the piecewise-constant controller output: the
continuous model is discretised with zero-order hold and the fractional delay
L = d h + tau (:func:`identification.models.zoh_batch`, the batched form of
:func:`identification.models.zoh_filters`) and run with ``lfilter``: the input through
the common denominator 1/A once per A, then, delayed by the whole samples of L, through
each state's numerator as a short FIR (the delay moves only the numerators, so points that
differ only in L share the filter).

Variable projection.  Given the denominator A(s) and the delay L, the simulated output is
linear in everything else:

    y_k ~ sum_i b_i [s^i/A e^{-Ls} (u - u_0)]_k + c + r t_k + sum_j x_j [free response j]_k

(numerator coefficients b_i, offset c, drift r and the n initial-state directions: the
experiment may start away from stationarity; the free response of the discrete model spans
the effect of any initial state and of the input held before the start).  These are
eliminated by linear least squares inside each evaluation, so the search is only over the
poles and the delay: 2 parameters for FOTD (a0, L), 3 for SOTD/SOZTD (a1, a0, L), 4 for the
third-order models (a2, a1, a0, L), which have no least-squares candidates and are started
from the nested starts alone (the best ``NESTED_ONLY_STARTS`` of them, then refined
further).

Algorithm: bounded Levenberg-Marquardt on the projected residual
(:func:`_lsq`), with a forward-difference Jacobian whose neighbours are discretised as one
batch.  NLopt's derivative-free ``LN_BOBYQA`` with restarts, the paper's choice,
needed 300-600 evaluations per record; Gauss-Newton steps on this small least-squares
problem need about 40 % fewer with the same optima (17 batch processes x 2 seeds x
Rel2Ch2/Rel2Ch0/Rel3Ch0: 305 of 306 fits at the same or a lower MSE, the one other 0.2 %
higher), and each evaluation is cheaper (batched discretisation, one filter per model).
Not scipy's ``least_squares``: its trust-region solver costs an SVD of the N x p Jacobian
per iteration, more than the evaluations themselves on 10,000 samples; the p x p normal
equations (p <= 3, well scaled) are all Levenberg-Marquardt needs here.  Parameters are
scaled by their starting values so a unit step means the same in every direction; bounds
L >= 0 and a1, a0 >= 0 (a0 = 0 is an integrating process, reachable on the bound).

Stages per model: (1) screen starting points with one evaluation each: the best minima of
the delay-grid least squares (clamped to the bounds) and, at their delays, time constants
spread over the record (the least squares can give an unstable a0), plus the nested starts
from the simpler model's optimum; (2) Levenberg-Marquardt from the ``OWN_STARTS`` best
screened starts and the best nested start (the nested start guarantees a richer model never
ends worse than the simpler one), at most ``START_EVAL`` evaluations each; (3) for
FOTD/SOZTD (relative degree one: the cost is smooth in L only between whole samples and has
a V-shaped kink wherever L crosses one, where Gauss-Newton zigzags) the best is refined with
L confined to its sample segment [d h, (d+1) h] and moved to a neighbouring segment while
that lowers the cost (:func:`_segments`).

Long records: above ``FIT_SAMPLES`` samples, stages (1)-(3) run on a decimated
copy (:func:`decimate`: every q-th sample of y, u averaged over each block of q, so the
coarse held input has the same integral), and the optimum is then polished on the full
record with at most ``POLISH_EVAL`` evaluations (a few Gauss-Newton steps from a start
within a coarse sample of the optimum); the best nested start is polished too where it is
better on the full record, so the nesting guarantee holds there as well.  The decimated
copy keeps the full record's rest input (``u_rest``).  A record of at most
``FIT_SAMPLES`` samples is fitted as before, on every sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .initial import NUMERATOR, ORDER, RELATIVE_DEGREE, Candidate

# lfilter's own C kernel, without its argument checks (~8 us of ~50 per call here) and
# without importing scipy.signal (identification/lfilter.py says why)
from .lfilter import lfilter
from .lfilter import linear_filter as _linear_filter
from .models import Model, build, zoh_batch

MAX_EVAL = 400  # evaluations of one Levenberg-Marquardt run at most (warm refits)
START_EVAL = 40  # ... of the run from each screened start (the best is refined further)
OWN_STARTS = 1  # the best screened starts of the model's own candidates that are run
NESTED_ONLY_STARTS = 3  # ... of the nested starts of a model without own candidates (TOZTD)
FTOL = 1e-8  # stop when an accepted step lowers the cost by less than this (relative)
GRAM_DET = 1e-9  # the scaled Gram matrix is solved directly above this determinant
FD_STEP = 1e-7  # forward-difference step of the scaled parameters (scaled to ~1)
MAX_SEGMENTS = 6  # sample segments of L walked by :func:`_segments`
FIT_SAMPLES = 20_000  # longer records: the search on a decimated copy (module doc); at
# 2,500 the 10k benchmark was ~20 % faster but 2 of the 102 peers-subset cases (process 21,
# 6-8k samples) ended on a slightly different FOTD (nu-gap +0.007 / +0.009): every batch
# record (<= 12,148 samples) is fitted on every sample
POLISH_EVAL = 16  # evaluations of the polish on the full record of a long one
SMALL_BATCH = 8  # :meth:`Projection.residuals` of at most this many finite sets: no masks
SCREEN_PREFIX = 0.5  # the screening's cost bound on this share of the record (module doc)
SCREEN_MIN = 400  # ... on records of at least this many samples
SCREEN_MARGIN = 1e-9  # a start is cut only when its bound exceeds the limit by this (rel.)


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


def _keep(cache: dict[Any, np.ndarray], key: Any, value: np.ndarray, limit: int) -> None:
    """Store ``value`` under ``key``, first dropping the oldest entry when ``cache`` holds
    ``limit`` (a bounded first-in, first-out memo: the filters and residuals of the last
    few points)."""
    if len(cache) >= limit:
        cache.pop(next(iter(cache)))
    cache[key] = value


class Projection:
    """Cost of (a, L) with the linear parameters projected out (see module doc)."""

    def __init__(self, kind: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, h: float,
                 drift: bool = True, initial_state: bool = True,
                 offset: float | None = None, u_rest: float | None = None):
        self.kind = kind
        self.n = ORDER[kind]
        self.h = h
        self.fixed_offset = offset  # None: estimated (a regressor); else y - offset is fitted
        self.y = y if offset is None else y - offset
        # the process is taken at rest with the input held at u_rest (default u[0])
        # before the start (a decimated copy passes the full record's first sample)
        self.du = u - (u[0] if u_rest is None else u_rest)
        self.N = y.size
        self.tn = (t - t[0]) / max(t[-1] - t[0], h)
        self.impulse = np.zeros(self.N)
        self.impulse[0] = 1.0
        self.nforced = NUMERATOR[kind]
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
        self._w_cache: dict[bytes, np.ndarray] = {}
        # the filters of the last few poles held (:meth:`_common`): at least a Jacobian's
        # base point and its pole neighbours (up to 3), so that its delay neighbour finds
        # the base's filter; 32 on records of at most FIT_SAMPLES samples (~5 MB: poles
        # met again a few steps later, 5 % fewer filters on the 10k benchmark), 4 on long
        # ones (memory)
        self._w_keep = 32 if self.N <= FIT_SAMPLES else 6 if self.N <= 200_000 else 4
        # the last single-point residuals by their exact parameters: a search started where
        # the screening or the previous search evaluated does not evaluate it again
        self._r_cache: dict[tuple[bytes, float], np.ndarray] = {}
        self._r_keep = max(3, min(32, 1_000_000 // max(self.N, 1)))  # ~8 MB at most
        # the regressors that do not depend on (a, L) (offset, drift): their Gram entries
        # and right-hand sides once (speed; see :meth:`_project`)
        self._const = [i for i in (self.i_offset, self.i_drift) if i >= 0]
        self._const_gram = {(i, j): float(self.X[i] @ self.X[j])
                            for i in self._const for j in self._const}
        self._const_rhs = {i: float(self.X[i] @ self.y) for i in self._const}
        self._tmp = np.empty(self.N)
        # the Gram entries (i, j), j <= i, and how each is computed: 0 a dot product, 1 the
        # sum of row j (row i is the offset's ones), 2 of row i, 3 precomputed
        self._pairs = self._gram_plan()
        self._sum_y = float(self.y.sum())
        # one input row and the offset, nothing else (the plain FOTD/SOTD fits); two input
        # rows and the offset (the plain SOZTD/TOZTD)
        self._plain = (self.nforced == 1 and self.k == 2 and self.i_offset == 1)
        self._plain3 = (self.nforced == 2 and self.k == 3 and self.i_offset == 2)
        self.t, self.u, self.y_in = t, u, y  # for the screening's prefix (:meth:`cost_below`)
        self.u_rest = float(u[0]) if u_rest is None else float(u_rest)
        self._prefix: Projection | None = None

    def _gram_plan(self) -> list[tuple[int, int, int, float]]:
        """How each Gram entry (i, j), j <= i, is computed: 0 a dot product, 1 the sum of
        row j (row i is the offset's ones), 2 of row i, 3 precomputed (with its value)."""
        plan = []
        for i in range(self.k):
            for j in range(i + 1):
                if i in self._const and j in self._const:
                    plan.append((i, j, 3, self._const_gram[(i, j)]))
                elif i == self.i_offset:
                    plan.append((i, j, 1, 0.0))
                elif j == self.i_offset:
                    plan.append((i, j, 2, 0.0))
                else:
                    plan.append((i, j, 0, 0.0))
        return plan

    def offset_of(self, theta: np.ndarray) -> float:
        return float(theta[self.i_offset]) if self.fixed_offset is None else self.fixed_offset

    def drift_of(self, theta: np.ndarray) -> float:
        """The drift per unit of normalised time (see ``tn``)."""
        return float(theta[self.i_drift]) if self.drift else 0.0

    def design(self, a: np.ndarray, L: float) -> np.ndarray:
        """The regressors at (a, L) (rows; the linear parameters' columns of the model)."""
        nums, den, d = zoh_batch(np.asarray(a, dtype=float)[None, :], np.array([float(L)]),
                                 self.h)
        return self._fill(nums[0], den[0], int(d[0]))

    def _common(self, den: np.ndarray) -> np.ndarray:
        """The input through 1/A, undelayed (one IIR filter), kept for the last few A.
        The whole delay is applied afterwards by :meth:`_forced`: the filter from rest
        stays exactly at rest over a delayed input's leading zeros, so the delayed input's
        output is this one shifted, bit for bit.  The delay only moves the numerators
        (:func:`.models.zoh_batch`), so every point with the same poles (the Jacobian's
        delay neighbour, a segment's points, the delay grid's) shares one filter (speed)."""
        key = den.tobytes()
        w = self._w_cache.get(key)
        if w is None:
            w = _iir(_ONE, den, self.du)
            _keep(self._w_cache, key, w, self._w_keep)
        return w

    def _remember(self, a: np.ndarray, L: float, r: np.ndarray) -> None:
        """Keep the residual ``r`` at (a, L) (read by :meth:`known_residual`)."""
        _keep(self._r_cache, (np.asarray(a, dtype=float).tobytes(), float(L)), r,
              self._r_keep)

    def known_residual(self, a: np.ndarray, L: float) -> np.ndarray | None:
        """The residual at exactly (a, L) if one of the last evaluations was there (the
        array itself: not to be written to), else None."""
        return self._r_cache.get((np.asarray(a, dtype=float).tobytes(), float(L)))

    def _forced(self, w: np.ndarray, d: int, num: np.ndarray, out: np.ndarray) -> np.ndarray:
        """One input regressor into ``out``: the undelayed common-denominator output ``w``
        (:meth:`_common`) delayed by ``d`` samples, through the state's numerator taps
        (z^-1 .. z^-(n+1)) as a short FIR.  Only the samples the delay leaves are
        convolved (the same sums as over the delayed signal's zeros)."""
        s = max(int(d), 0) + 1  # the first sample the input can reach
        m = self.N - s
        if m <= 0:
            out.fill(0.0)
            return out
        out[:s] = 0.0
        out[s:] = np.convolve(w[:m], num)[:m]
        return out

    def _fill(self, nums: np.ndarray, den: np.ndarray, d: int) -> np.ndarray:
        """Write the regressors of one discretised model into ``self.X`` (see ``design``):
        one filter through the common denominator (:meth:`_common`), then each numerator
        (the last state, and for SOZTD/TOZTD the one before: s/A and 1/A) as a short FIR
        (speed)."""
        X = self.X
        w = self._common(den)
        for row, num in enumerate(nums[-self.nforced:]):
            self._forced(w, d, num, X[row])
        if self.initial_state:
            free = _iir(_ONE, den, self.impulse)
            j = self.i_state
            X[j] = free
            for m in range(1, self.n):  # the free response's shifts span the n states
                X[j + m, :m] = 0.0
                X[j + m, m:] = free[:-m]
        return X

    def _project(self, X: np.ndarray,
                 out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The least-squares linear parameters on the rows of ``X`` and the residual.

        Normal equations with the columns scaled to unit norm, solved in closed form (two
        regressors) or by ``numpy.linalg.solve`` (more) where the scaled Gram matrix is
        safely regular (determinant above ``GRAM_DET``: its eigenvalues, at most k, then
        exceed GRAM_DET / k^(k-1), far above the 1e-12 cut of the least squares), otherwise
        ``lstsq`` with rcond 1e-12 (the same solution as before in both cases).  The Gram
        matrix from row dot products (OpenBLAS's X X^T on a 2-3 x 10,000 matrix took 4x
        as long), the constant rows' entries precomputed (speed).  ``out``: an
        array of N to write the residual into (the batch row of :meth:`residuals`: no
        copy; the same numbers)."""
        k = X.shape[0]
        y = self.y
        if k == 2 and self.i_offset == 1:  # the plain fits: one input row and the offset
            return self._project_plain(X[0], out)
        if k == 3 and self.i_offset == 2:  # the plain SOZTD: two input rows and the offset
            return self._project3(X, out)
        G = np.empty((k, k))
        c = np.empty(k)
        for i in range(k):
            c[i] = self._const_rhs[i] if i in self._const else float(X[i] @ y)
        for i, j, how, v in self._pairs:
            if how == 0:
                v = float(X[i] @ X[j])
            elif how == 1:
                v = float(X[j].sum())
            elif how == 2:
                v = float(X[i].sum())
            G[i, j] = G[j, i] = v
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(c))):
            return np.full(k, np.nan), _filled(out, self.N, np.inf)
        scale = np.sqrt(np.diag(G))
        scale[scale == 0] = 1.0
        Gs = G / np.outer(scale, scale)
        cs = c / scale
        theta = None
        if k == 2:
            rho = float(Gs[0, 1])
            det = 1.0 - rho * rho
            if det > GRAM_DET:
                theta = np.array([(cs[0] - rho * cs[1]) / det, (cs[1] - rho * cs[0]) / det])
        elif np.linalg.det(Gs) > GRAM_DET:
            theta = np.linalg.solve(Gs, cs)
        if theta is None:
            theta, *_ = np.linalg.lstsq(Gs, cs, rcond=1e-12)
        theta = theta / scale
        r = np.multiply(X[0], -theta[0], out=out)
        r += y
        tmp = self._tmp
        for i in range(1, k):
            if i == self.i_offset:
                r -= theta[i]
            else:
                np.multiply(X[i], theta[i], out=tmp)
                r -= tmp
        return theta, r

    def _project_plain(self, x: np.ndarray,
                       out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_project` of the plain FOTD/SOTD (one input row ``x`` and the offset),
        in plain floats."""
        k = 2
        y = self.y
        g00, g01, g11 = float(x @ x), float(_add(x)), float(self.N)
        c0, c1 = float(x @ y), self._sum_y
        if not (math.isfinite(g00) and math.isfinite(g01) and math.isfinite(c0)):
            return np.full(k, np.nan), _filled(out, self.N, np.inf)
        s0 = math.sqrt(g00) or 1.0
        s1 = math.sqrt(g11)
        rho = g01 / (s0 * s1)
        det = 1.0 - rho * rho
        cs0, cs1 = c0 / s0, c1 / s1
        if det > GRAM_DET:
            t0, t1 = (cs0 - rho * cs1) / det / s0, (cs1 - rho * cs0) / det / s1
        else:
            th, *_ = np.linalg.lstsq(np.array([[1.0, rho], [rho, 1.0]]),
                                     np.array([cs0, cs1]), rcond=1e-12)
            t0, t1 = float(th[0]) / s0, float(th[1]) / s1
        r = np.multiply(x, -t0, out=out)
        r += y
        r -= t1
        return np.array([t0, t1]), r

    def _project3(self, X: np.ndarray,
                  out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_project` for two input rows and the offset, in plain floats: the scaled
        (unit-diagonal) 3 x 3 Gram matrix inverted by its adjugate where its determinant
        exceeds ``GRAM_DET``, else ``lstsq`` as in :meth:`_project`."""
        y = self.y
        x0, x1 = X[0], X[1]
        g00, g01, g11 = float(x0 @ x0), float(x0 @ x1), float(x1 @ x1)
        g02, g12, g22 = float(_add(x0)), float(_add(x1)), float(self.N)
        c0, c1, c2 = float(x0 @ y), float(x1 @ y), self._sum_y
        if not all(math.isfinite(v) for v in (g00, g01, g11, g02, g12, c0, c1)):
            return np.full(3, np.nan), _filled(out, self.N, np.inf)
        s0, s1, s2 = math.sqrt(g00) or 1.0, math.sqrt(g11) or 1.0, math.sqrt(g22)
        a, b, c = g01 / (s0 * s1), g02 / (s0 * s2), g12 / (s1 * s2)
        cs0, cs1, cs2 = c0 / s0, c1 / s1, c2 / s2
        det = 1.0 + 2.0 * a * b * c - a * a - b * b - c * c
        if det > GRAM_DET:
            i00, i11, i22 = 1.0 - c * c, 1.0 - b * b, 1.0 - a * a
            i01, i02, i12 = b * c - a, a * c - b, a * b - c
            t0 = (i00 * cs0 + i01 * cs1 + i02 * cs2) / det / s0
            t1 = (i01 * cs0 + i11 * cs1 + i12 * cs2) / det / s1
            t2 = (i02 * cs0 + i12 * cs1 + i22 * cs2) / det / s2
        else:
            Gs = np.array([[1.0, a, b], [a, 1.0, c], [b, c, 1.0]])
            th, *_ = np.linalg.lstsq(Gs, np.array([cs0, cs1, cs2]), rcond=1e-12)
            t0, t1, t2 = float(th[0]) / s0, float(th[1]) / s1, float(th[2]) / s2
        r = np.multiply(x0, -t0, out=out)
        r += y
        tmp = self._tmp
        np.multiply(x1, t1, out=tmp)
        r -= tmp
        r -= t2
        return np.array([t0, t1, t2]), r

    def solve(self, a: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
        """Linear parameters and residual for (a, L)."""
        return self._project(self.design(a, L))

    def residuals(self, a: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Projected residuals y - X theta for B parameter sets a (B, n), L (B,) at once
        (one batched discretisation; B evaluations); rows of non-finite parameters inf."""
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging set costs inf
            return self._residuals(np.asarray(a, dtype=float), np.asarray(L, dtype=float))

    def _residuals(self, a: np.ndarray, L: np.ndarray) -> np.ndarray:
        B = a.shape[0]
        self.evaluations += B
        out = np.empty((B, self.N))
        if B <= SMALL_BATCH and all(map(math.isfinite, a.ravel().tolist() + L.tolist())):
            # the usual call (one point or a Jacobian's neighbours, all finite): no masks
            # (speed; the same numbers)
            nums, den, d = zoh_batch(a, L, self.h)
            for b in range(B):
                if self._plain:  # the input row straight into the residual's buffer
                    x = self._forced(self._common(den[b]), int(d[b]), nums[b, -1], out[b])
                    self._project_plain(x, out[b])
                else:
                    self._project(self._fill(nums[b], den[b], int(d[b])), out[b])
            if B == 1:
                self._remember(a[0], float(L[0]), out[0])
            return out
        good = np.all(np.isfinite(a), axis=1) & np.isfinite(L)
        out[~good] = np.inf
        if not np.any(good):
            return out
        nums, den, d = zoh_batch(a[good], L[good], self.h)
        for i, row in enumerate(np.flatnonzero(good)):
            self._project(self._fill(nums[i], den[i], int(d[i])), out[row])
        return out

    def residual(self, a: np.ndarray, L: float) -> np.ndarray:
        """The projected residual y - X(a, L) theta(a, L) (one evaluation)."""
        return self.residuals(np.asarray(a, dtype=float)[None, :], np.array([float(L)]))[0]

    def cost(self, a: np.ndarray, L: float) -> float:
        r = self.residual(a, L)
        v = float(r @ r) / self.N
        return v if np.isfinite(v) else float("inf")

    def cost_below(self, a: np.ndarray, L: float, limit: float) -> float | None:
        """:meth:`cost` (the same number), or None where the cost is proven to exceed
        ``limit`` (speed: the screening of starting points needs the best few
        only).  The proof: the record's first ``SCREEN_PREFIX`` share is filtered first;
        the least-squares residual of that prefix alone (its own linear parameters) is at
        most the whole record's residual over the same samples, so a prefix sum of squares
        above ``limit`` N (by ``SCREEN_MARGIN``, against rounding) bounds the cost above
        ``limit``.  Otherwise the filter continues from the prefix's final state (bit for
        bit the whole record filtered at once) and the cost is computed as in
        :meth:`cost`.  One evaluation either way.  The plain fits (offset estimated, no
        drift, no initial state) of records of at least ``SCREEN_MIN`` samples; others
        :meth:`cost`."""
        a = np.asarray(a, dtype=float)
        if not (math.isfinite(limit) and self.N >= SCREEN_MIN
                and (self._plain or self._plain3)
                and all(map(math.isfinite, [*a.tolist(), float(L)]))):
            return self.cost(a, L)
        if self._prefix is None:
            M = int(self.N * SCREEN_PREFIX)
            self._prefix = Projection(self.kind, self.t[:M], self.u[:M], self.y_in[:M],
                                      self.h, False, False, None, self.u_rest)
        pre = self._prefix
        M = pre.N
        self.evaluations += 1
        nums, den, dd = zoh_batch(a[None, :], np.array([float(L)]), self.h)
        d = int(dd[0])
        du = self.du
        # the common-denominator output w on the prefix, its input rows (FIR) and the
        # prefix's least squares; then w continued from the prefix's final state
        key = den[0].tobytes()
        if key not in self._w_cache:
            w1, zf = _iir_state(_ONE, den[0], du[:M], np.zeros(den[0].size - 1))
            X1 = pre.X
            for row, num in enumerate(nums[0][-self.nforced:]):
                pre._forced(w1, d, num, X1[row])
            r1 = pre._project(X1)[1]
            lb = float(r1 @ r1)
            if math.isfinite(lb) and lb > limit * self.N * (1.0 + SCREEN_MARGIN):
                return None
            w2, _ = _iir_state(_ONE, den[0], du[M:], zf)
            _keep(self._w_cache, key, np.concatenate((w1, w2)), self._w_keep)
        r = self._project(self._fill(nums[0], den[0], d))[1]
        self._remember(a, float(L), r)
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


_ONE = np.ones(1)
_add = np.add.reduce  # ndarray.sum() without its Python wrapper: the same reduction


def _filled(out: np.ndarray | None, n: int, value: float) -> np.ndarray:
    """``out`` (or a new array of ``n``) filled with ``value``."""
    if out is None:
        return np.full(n, value)
    out.fill(value)
    return out


def _iir(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``lfilter(b, a, x)`` for 1-d float arrays with len(a) > 1: the refinement calls it
    ~300 times per identification (speed)."""
    if _linear_filter is not None:
        return _linear_filter(b, a, x, -1)
    return lfilter(b, a, x)


def _iir_state(b: np.ndarray, a: np.ndarray, x: np.ndarray,
               zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lfilter(b, a, x, zi=zi)``: the output and the final state.  A record filtered in
    two pieces, the second from the first's final state, is bit for bit the record
    filtered at once (``tests/test_ident_speed_exact.py``)."""
    if _linear_filter is not None:
        y, zf = _linear_filter(b, a, x, -1, zi)
    else:
        y, zf = lfilter(b, a, x, zi=zi)
    return y, zf


def _clip(x: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """``np.clip(x, lb, ub)`` for lb <= ub without its dispatch overhead (a few
    microseconds per call of a 2-3 element array; the same values, NaN kept)."""
    return np.minimum(np.maximum(x, lb), ub)


def _gram(J: np.ndarray) -> np.ndarray:
    """J J^T from row dot products: OpenBLAS's matrix product of a 2-3 x 10,000 matrix with
    its transpose took four times as long (speed)."""
    m = J.shape[0]
    H = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            H[i, j] = H[j, i] = J[i] @ J[j]
    return H


def _fd_jacobian(res: Callable[[np.ndarray], np.ndarray], x: np.ndarray, r: np.ndarray,
                 ubl: list[float], eye: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Forward-difference Jacobian (m, N) at x, the m neighbours as one batch, each step
    turned inwards where it would leave the upper bound; also x as a list of floats."""
    xl = x.tolist()
    dxl = [FD_STEP * max(abs(xi), 1.0) for xi in xl]
    dxl = [-d if xi + d > u else d for xi, d, u in zip(xl, dxl, ubl, strict=True)]
    dx = np.array(dxl)
    J = res(x[None, :] + eye * dx)
    J -= r  # in place: the neighbours' residuals become the differences
    J /= dx[:, None]  # (m, N): rows are the partial derivatives
    return J, xl


def _free_variables(xl: list[float], gl: list[float], lbl: list[float],
                    ubl: list[float]) -> list[bool]:
    """The active set: a variable on a bound whose gradient points outwards is held."""
    return [not ((xi <= lo and gi > 0) or (xi >= hi and gi < 0))
            for xi, gi, lo, hi in zip(xl, gl, lbl, ubl, strict=True)]


def _damped_step(res: Callable[[np.ndarray], np.ndarray], x: np.ndarray, c: float,
                 H: np.ndarray, g: np.ndarray, hdl: list[float], free: list[bool],
                 mu: float, used: int, max_eval: int, lb: np.ndarray, ub: np.ndarray,
                 xtol: float = 0.0
                 ) -> tuple[tuple[np.ndarray, np.ndarray, float] | None, float, int]:
    """Marquardt's damped step on the free variables, the damping raised until the clipped
    trial point lowers the cost: ((x, residuals, cost) or None, damping, evaluations).
    None without an evaluation once the step is too small to matter: the clipped trial
    point moves x by less than ``xtol`` (relative, as :func:`levenberg_marquardt`
    measures it), or, after a rejected trial, the Gauss-Newton model predicts the step
    lowers the cost by at most ``FTOL`` relative (the reduction -(2 g.s + s.H.s) of the
    linearised sum of squares, MINPACK's "predicted reduction"; a rejected trial shows the
    model over-optimistic here).  Raising the damping only shortens the step, and such a
    step, accepted, would end the search anyway (speed: a search at its optimum otherwise
    spends up to 25 evaluations raising the damping to its limit; over 41 batch processes
    x 3 designs, 3 of 2,239 such trials lowered the cost by more than ``FTOL``)."""
    tiny = 1e-14 * max(max(hdl), 1e-300)
    every = all(free)  # the usual case: no index copies (the same values)
    if every:
        D = np.diag(np.array([v + tiny for v in hdl]))
        Hf, gf = H, g
    else:
        fm = np.array(free)
        D = np.diag(np.array([v + tiny for v, f in zip(hdl, free, strict=True) if f]))
        Hf, gf = H[np.ix_(fm, fm)], g[fm]
    mu0 = mu
    while used < max_eval and mu < 1e12:
        try:
            step = -np.linalg.solve(Hf + mu * D, gf)
        except np.linalg.LinAlgError:
            mu *= 10.0
            continue
        if mu > mu0 and -float(step @ (2.0 * gf + Hf @ step)) <= FTOL * c:
            return None, mu, used
        if every:
            xn = x + step
        else:
            xn = x.copy()
            xn[fm] += step
        xn = _clip(xn, lb, ub)
        if xtol > 0 and max(abs(a - b) / max(abs(b), 1.0)
                            for a, b in zip(xn.tolist(), x.tolist(), strict=True)) < xtol:
            return None, mu, used
        rn = res(xn[None, :])[0]
        used += 1
        cn = float(rn @ rn)
        if math.isfinite(cn) and cn < c:
            return (xn, rn, cn), max(mu / 3.0, 1e-9), used
        mu *= 4.0
    return None, mu, used


def levenberg_marquardt(res: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                        lb: np.ndarray, ub: np.ndarray, max_eval: int,
                        xtol: float = 1e-8,
                        r0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Bounded Levenberg-Marquardt on residuals ``res`` (a (B, m) array of parameter sets
    to the (B, N) residuals, one batch) within [lb, ub]; returns (x, sum of squares).

    Forward-difference Jacobian, its neighbours evaluated as one batch; the step from the
    m x m normal equations with Marquardt's diagonal damping, variables on a bound whose
    gradient points outwards held there (active set), the trial point clipped to the box
    and kept only if it lowers the cost.  Stops when an accepted step lowers the cost by
    less than ``FTOL`` relative or moves x by less than ``xtol``, when no trial step left
    could do more (:func:`_damped_step`), or after ``max_eval`` evaluations (the start
    counts as one; ``r0``: its residual where the caller has it, not evaluated again).
    Used by the refinement (:func:`_lsq`) and by the critically damped SOTD
    (:func:`identification.forms.overdamped_sotd`).  The per-iteration logic on 2-4
    numbers runs in plain floats (speed), element by element the same arithmetic as
    array forms."""
    m = x0.size
    x = _clip(x0, lb, ub)
    # the start's residual where the caller has it (x0 inside the box), else evaluated
    r = r0 if r0 is not None and np.array_equal(x, x0) else res(x[None, :])[0]
    c = float(r @ r)
    if not np.isfinite(c):
        return x, float("inf")
    used = 1
    mu = -1.0
    eye = np.eye(m)
    lbl, ubl = [float(v) for v in lb], [float(v) for v in ub]
    while used < max_eval:
        J, xl = _fd_jacobian(res, x, r, ubl, eye)
        used += m
        H = _gram(J)
        hdl = [float(H[i, i]) for i in range(m)]
        if not all(math.isfinite(v) for v in hdl):  # a non-finite entry of J makes its
            break  # row's sum of squares inf or nan: the same test as on J, without a pass
        g = J @ r
        free = _free_variables(xl, g.tolist(), lbl, ubl)
        if not any(free):
            break
        if mu < 0:
            mu = 1e-3
        trial, mu, used = _damped_step(res, x, c, H, g, hdl, free, mu, used, max_eval,
                                       lb, ub, xtol)
        if trial is None:
            break
        xn, rn, cn = trial
        moved = max(abs(a - b) / max(abs(b), 1.0)
                    for a, b in zip(xn.tolist(), xl, strict=True))
        gain = (c - cn) / c if c > 0 else 0.0
        x, r, c = xn, rn, cn
        if gain < FTOL or moved < xtol:
            break
    return x, c


def _lsq(proj: Projection, x0: np.ndarray, scale: np.ndarray, lb: np.ndarray,
         ub: np.ndarray, L_fixed: float | None, max_eval: int,
         xtol: float = 1e-8, r0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """:func:`levenberg_marquardt` on the projected residual over scaled parameters x
    (p = x scale: the denominator tail, then L unless ``L_fixed``) within [lb, ub];
    returns (x, cost).  ``r0``: the residual at the start where it is known."""
    n = proj.n

    def res(X: np.ndarray) -> np.ndarray:
        P = X * scale
        if L_fixed is None:
            return proj.residuals(P[:, :n], P[:, n])
        return proj.residuals(P, np.full(X.shape[0], L_fixed))

    x, c = levenberg_marquardt(res, x0, lb, ub, max_eval, xtol, r0)
    return x, c / proj.N


def _optimise(proj: Projection, a0v: np.ndarray, L0: float, duration: float, h: float,
              max_eval: int, l_range: tuple[float, float] | None = None
              ) -> tuple[np.ndarray, float, float]:
    """Levenberg-Marquardt on (a, L) scaled by the start, L within ``l_range`` (default
    [0, duration / 2]); returns (a, L, cost)."""
    n = proj.n
    l_lo, l_max = l_range if l_range is not None else (0.0, 0.5 * duration)
    L0 = float(np.clip(L0, l_lo, l_max))
    floors = np.array([1.0 / duration ** (k + 1) for k in range(n)])
    sa = np.maximum(a0v, floors)
    sL = max(L0, h)
    scale = np.concatenate((sa, [sL]))
    ub = np.concatenate((np.maximum(1e3, 1e3 * floors / sa), [l_max / sL]))
    lb = np.concatenate((np.zeros(n), [l_lo / sL]))
    x, c = _lsq(proj, np.concatenate((a0v, [L0])) / scale, scale, lb, ub, None,
                max_eval, r0=proj.known_residual(a0v, L0))
    p = x * scale
    return p[:n], float(p[n]), c


def _segments(proj: Projection, a: np.ndarray, L: float, c: float, duration: float,
              h: float, max_eval: int) -> tuple[np.ndarray, float, float]:
    """For relative degree one the cost is smooth in L only between whole samples (a kink
    wherever L crosses one): Levenberg-Marquardt with L confined to the
    sample segment [d h, (d+1) h] of the optimum and to its neighbours, moving to the best
    neighbour while that lowers the cost (at most ``MAX_SEGMENTS`` moves)."""
    l_hi = 0.5 * duration
    d = int(np.floor(L / h + 1e-9))
    done: set[int] = set()

    def seg_fit(k: int) -> tuple[np.ndarray, float, float] | None:
        done.add(k)
        lo, hi = k * h, min((k + 1) * h, l_hi)
        if k < 0 or hi <= lo:
            return None
        return _optimise(proj, a, float(np.clip(L, lo, hi)), duration, h, max_eval,
                             l_range=(lo, hi))

    r = seg_fit(d)
    if r is not None and r[2] < c:
        a, L, c = r
    for _ in range(MAX_SEGMENTS):
        tries = [(k, seg_fit(k)) for k in (d - 1, d + 1) if k not in done]
        found = [(rr[2], k, rr) for k, rr in tries if rr is not None and rr[2] < c]
        if not found:
            break
        _, d, (a, L, c) = min(found, key=lambda f: f[0])
    return a, L, c


def _screen(proj: Projection, cands: list[tuple[np.ndarray, float]], group: range,
            keep: int) -> list[tuple[float, int, np.ndarray, float]]:
    """The ``keep`` best of the starting points ``cands[i]``, i in ``group``, by their cost
    (ties: the lower index), as (cost, i, a, L): the first ``keep`` of the group sorted by
    :meth:`Projection.cost`.  Each start after the first ``keep`` is evaluated against the
    ``keep``-th best cost so far (:meth:`Projection.cost_below`): one proven to cost more
    cannot be among the best (the limit only falls), so the answer is the same."""
    found: list[tuple[float, int]] = []
    for i in group:
        limit = sorted(found)[keep - 1][0] if len(found) >= keep else math.inf
        a, L = cands[i]
        c = proj.cost_below(a, L, limit)
        if c is not None:
            found.append((c, i))
    return [(c, i, cands[i][0], cands[i][1]) for c, i in sorted(found)[:keep]]


def nested_starts(kind: str, simpler: FitResult | None, h: float) -> list[tuple[np.ndarray, float]]:
    """Starting points for ``kind`` that contain the simpler model's optimum.

    SOZTD from the SOTD optimum: the same (a, L) with b1 free (projected out), so the start
    is at least as good as the SOTD.  SOTD from the FOTD optimum b0/(s + a0) e^{-Ls}: a fast
    second pole p, (s + a0)(s + p), 1/p = 1e-6 h, the delay shortened by 1/p (the FOTD's
    cost to ~1e-12 relative, measured; 1/p = 0.01 h was 0.5 % worse next to a whole-sample
    delay), and a few slower p, the delay again shortened by 1/p.  TOZTD from a
    second-order optimum (:func:`third_order_starts`).
    """
    if simpler is None:
        return []
    den = np.asarray(simpler.model.den, dtype=float)
    L = float(simpler.model.delay)
    if kind == "toztd" and den.size == 3:
        return third_order_starts(den, L, h)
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


def third_order_starts(den: np.ndarray, L: float, h: float) -> list[tuple[np.ndarray, float]]:
    """TOZTD starts from a second-order denominator s^2 + a1 s + a0 and its delay L.

    (i) A fast third pole, 1/p = 1e-6 h, the delay shortened by 1/p: the second-order
    model itself (its zero is free in the TOZTD), so the TOZTD never fits worse than the
    model it contains.  (ii) What a higher-order lag looks like to a second-order fit: part
    of its delay or of a time constant is really a lag.  A third pole split off the delay
    (1/p = 0.3 L, 0.7 L, the delay shortened by it) and each of the pair's time constants
    T shared out as (1 + f T s)^2 (f = 0.5: the same sum of lags, the delay unchanged) or
    kept with a third pole 0.3 T beside it (the delay shortened by it).  A complex pair's
    "time constants" are 1/w_n twice.  Screened by one evaluation each (:func:`_screen`)."""
    a1, a0 = float(den[1]), float(den[2])
    roots = np.roots([1.0, a1, a0])
    if a0 > 0 and np.all(np.abs(roots.imag) <= 1e-9 * np.abs(roots)) and np.all(roots.real < 0):
        tcs = sorted(-1.0 / roots.real)
    elif a0 > 0:
        tcs = [1.0 / np.sqrt(a0)] * 2
    else:
        tcs = []

    def with_pole(tc: float, delay: float) -> tuple[np.ndarray, float]:
        p = 1.0 / tc
        return (np.array([a1 + p, a0 + a1 * p, a0 * p]), max(delay, 0.0))

    out = [with_pole(1e-6 * h, L - 1e-6 * h)]
    for f in (0.3, 0.7):
        if L > h:
            out.append(with_pole(f * L, L - f * L))
    for i, T in enumerate(tcs):
        other = tcs[1 - i]
        # (1 + T s) -> (1 + T/2 s)^2 beside the other lag: (s + 2/T)^2 (s + 1/other)
        p, q = 2.0 / T, 1.0 / other
        out.append((np.array([2 * p + q, p * p + 2 * p * q, p * p * q]), L))
        out.append(with_pole(0.3 * T, L - 0.3 * T))
    return [(a, d) for a, d in out if np.all(np.isfinite(a))]


def decimate(t: np.ndarray, u: np.ndarray, y: np.ndarray,
             q: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A q times coarser copy of a uniformly sampled record for the search on long logs:
    t and y at every q-th sample (the block starts), u averaged over each block of q
    samples (the coarse held input then has the fine input's integral over every block;
    a relay switch inside a block is smeared over it, which the polish on the full record
    removes).  The trailing partial block is dropped."""
    m = t.size // q
    tc = t[: m * q: q]
    yc = y[: m * q: q]
    uc = u[: m * q].reshape(m, q).mean(axis=1)
    return tc, uc, yc


def _warm_refit(proj: Projection, kind: str, a_s: np.ndarray, L_s: float, polish: bool,
                extra_starts: list[tuple[np.ndarray, float]] | tuple, duration: float,
                h: float, max_eval: int) -> tuple[np.ndarray, float, float]:
    """The short refit from a warm start (a nuisance regressor added, or the polish of a
    decimated search's optimum on every sample); returns (a, L, cost)."""
    l_max = 0.5 * duration
    a, L, cost = _optimise(proj, a_s, L_s, duration, h, max_eval)
    if RELATIVE_DEGREE[kind] == 1 and not polish:
        a, L, cost = _segments(proj, a, L, cost, duration, h, max_eval)
    if polish and extra_starts:
        # the polish of the coarse optimum may land elsewhere than the simpler model's
        # polish did: the best nested start is polished too where it is better, so a
        # richer model never ends worse than the simpler one on the full record either
        nest = min(((proj.cost(np.maximum(np.asarray(an, dtype=float), 0.0),
                               float(np.clip(Ln, 0.0, l_max))), np.asarray(an, dtype=float),
                     float(Ln)) for an, Ln in extra_starts), key=lambda e: e[0])
        if nest[0] < cost:
            a2, L2, c2 = _optimise(proj, np.maximum(nest[1], 0.0),
                                   float(np.clip(nest[2], 0.0, l_max)), duration, h,
                                   max_eval)
            if c2 < cost:
                a, L, cost = a2, L2, c2
    return a, L, cost


def _searched_fit(proj: Projection, kind: str, starts: list[Candidate],
                  extra_starts: list[tuple[np.ndarray, float]] | tuple, duration: float,
                  h: float, max_eval: int
                  ) -> tuple[np.ndarray, float, float, np.ndarray, float]:
    """The global search: the best screened least-squares starts and the best nested start
    (which guarantees a richer model never ends worse than the simpler one), each refined;
    returns (a, L, cost) of the best and its start (a, L)."""
    l_max = 0.5 * duration
    cands = _starts(kind, starts, duration, h, l_max)
    cands += [(np.maximum(np.asarray(a, dtype=float), 0.0), float(np.clip(L, 0.0, l_max)))
              for a, L in extra_starts]
    best = None
    n_ls = len(cands) - len(extra_starts)
    own = _screen(proj, cands, range(n_ls), OWN_STARTS)
    nested = _screen(proj, cands, range(n_ls, len(cands)),
                     1 if n_ls else NESTED_ONLY_STARTS)
    for _, _, a_s0, L_s0 in own + nested:
        a1, L1, c1 = _optimise(proj, a_s0, L_s0, duration, h, min(max_eval, START_EVAL))
        if best is None or c1 < best[2]:
            best = (a1, L1, c1, a_s0, L_s0)
    assert best is not None
    a, L, cost, a_s, L_s = best
    if not n_ls:  # the TOZTD: four search parameters need more steps than a start's
        a, L, cost = _optimise(proj, a, L, duration, h, max_eval)
    if RELATIVE_DEGREE[kind] == 1:
        a, L, cost = _segments(proj, a, L, cost, duration, h, max_eval)
    return a, L, cost, a_s, L_s


def refine(kind: str, t: np.ndarray, u: np.ndarray, y: np.ndarray, h: float,
           starts: list[Candidate], max_eval: int = MAX_EVAL, drift: bool = False,
           initial_state: bool = False,
           extra_starts: list[tuple[np.ndarray, float]] | tuple = (),
           warm: tuple[np.ndarray, float] | None = None,
           offset: float | None = None, u_rest: float | None = None) -> FitResult:
    """Best model of ``kind`` from the starting candidates (see module doc).

    ``drift`` / ``initial_state`` add the drift and initial-state regressors (the caller
    decides whether the record supports them, see :func:`identification.identify`).
    ``offset``: the output's operating point when it was measured (the noise phase before
    the relay); None estimates it.  ``extra_starts`` are screened with the least-squares
    candidates (the nested starts from the simpler model's optimum).  ``warm`` = (a, L):
    a short warm-started refit only (``max_eval`` evaluations), as used when nuisance
    regressors are added to a fit.  A record longer than ``FIT_SAMPLES`` is searched on a
    decimated copy and polished on every sample (module doc).  ``u_rest``: the input the
    process rested at before the record (default ``u[0]``; the decimated copy's first
    block mean may mix the noise phase with the relay's first level).
    """
    duration = max(t[-1] - t[0], h)
    coarse: FitResult | None = None
    q = -(-y.size // FIT_SAMPLES)
    if q > 1:
        tc, uc, yc = decimate(t, u, y, q)
        coarse = refine(kind, tc, uc, yc, q * h, starts, max_eval, drift, initial_state,
                        extra_starts, warm, offset, u_rest=float(u[0]))
        warm = (coarse.a, coarse.L)
        max_eval = POLISH_EVAL
    proj = Projection(kind, t, u, y, h, drift, initial_state, offset, u_rest)
    if warm is not None:
        a_s, L_s = np.asarray(warm[0], dtype=float), float(warm[1])
        a, L, cost = _warm_refit(proj, kind, a_s, L_s, coarse is not None, extra_starts,
                                 duration, h, max_eval)
    else:
        a, L, cost, a_s, L_s = _searched_fit(proj, kind, starts, extra_starts, duration, h,
                                             max_eval)
    evaluations = proj.evaluations + (coarse.evaluations if coarse is not None else 0)
    theta, r = proj.solve(a, L)
    b = theta[: proj.nforced]
    offset = proj.offset_of(theta)
    drift_n = proj.drift_of(theta)
    model = build(kind, a, b, L)
    mse = float(r @ r) / proj.N
    dev = np.linalg.norm(y - y.mean())
    fit = 100.0 * (1.0 - np.linalg.norm(r) / dev) if dev > 0 else 0.0
    start = {"a": [float(v) for v in a_s], "delay": float(L_s),
             "drift_estimated": proj.drift, "initial_state": proj.initial_state}
    if coarse is not None:
        start = {**coarse.start, "decimated_by": q}
    return FitResult(model, mse, float(fit), y - r, offset, drift_n / duration, evaluations,
                     start, a=np.asarray(a, dtype=float), L=float(L), theta=theta,
                     drift_used=proj.drift, initial_state_used=proj.initial_state,
                     fixed_offset=proj.fixed_offset)


__all__ = ["MAX_EVAL", "START_EVAL", "OWN_STARTS", "FTOL", "FD_STEP", "MAX_SEGMENTS",
           "FIT_SAMPLES", "POLISH_EVAL", "GRAM_DET", "FitResult", "Projection",
           "NESTED_ONLY_STARTS", "levenberg_marquardt", "nested_starts", "third_order_starts",
           "decimate", "refine"]
