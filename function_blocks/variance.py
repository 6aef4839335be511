"""Noise and drift estimate from the one-step difference (Hansson et al., II-A.1)."""

from __future__ import annotations

import math

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output


class VarianceEstimator(FunctionBlock):
    """Welford's online estimate of the noise and drift of y = a·t + b + η(t).

    ::

        FUNCTION_BLOCK VarianceEstimator
        VAR_INPUT
            y       : REAL;          (* measurement of this scan *)
            n_ready : INT := 100;    (* valid samples of y until ready *)
            reset   : BOOL := FALSE; (* TRUE: forget everything, then take this scan's y *)
        END_VAR
        VAR_OUTPUT
            sigma   : REAL;  (* σ_η = sqrt(Var[e]/2); NaN until two differences *)
            drift   : REAL;  (* a = Σe / Σh  [y-units/s]; NaN until one difference *)
            drift_ls: REAL;  (* least-squares slope of y on t; NaN until two samples *)
            drift_se: REAL;  (* its standard error σ_η/√Σ(t − t̄)²; NaN until known *)
            mean    : REAL;  (* mean of the valid y; NaN until one sample *)
            t_mean  : REAL;  (* mean time of the valid samples, s since the first call *)
            n       : INT;   (* valid samples of y *)
            skipped : INT;   (* NaN/inf samples skipped (counted, never used) *)
            ready   : BOOL;  (* n >= n_ready AND sigma known *)
        END_VAR
        VAR
            y_prev : REAL;  have_prev : BOOL;  h_acc : REAL;  n_e : INT;
            mean_e, m2_e, sum_e, sum_h, t : REAL;  called : BOOL;  c_ty, m2_t : REAL;
        END_VAR

    Behaviour: e(t) = y(t) − y(t−h) with h the dt of this call. For white η,
    Var[e] = 2σ_η² whatever the drift (the drift only shifts the mean of e to a·h), so
    σ_η = √(Var[e]/2) with Var[e] the unbiased Welford variance M2/(n_e − 1), and the drift
    a = mean(e)/h, computed as Σe/Σh so a varying dt is weighted correctly. A non-finite y is
    skipped and counted; the difference across the gap is not formed (the next valid sample
    restarts the difference chain), so a gap never biases σ_η or a.

    Σe/Σh telescopes to (y_last − y_first)/(t_last − t_first): unbiased, but its standard
    deviation is √2·σ_η/(n·h). The least-squares slope ``drift_ls`` over the same samples
    (online co-moments of t and y) has σ_η·√(12/n³)/h, about √n/2.4 times smaller (4× at
    n = 100); the sequencer uses it, since the drift is extrapolated over the whole
    experiment, and ``drift_se`` to test whether it is significant at all.
    Time runs from the first call (its dt ignored), NaN calls included.
    """

    # VAR_INPUT
    y: float = var_input(math.nan)
    n_ready: int = var_input(100)
    reset: bool = var_input(False)
    # VAR_OUTPUT
    sigma: float = var_output(math.nan)
    drift: float = var_output(math.nan)
    drift_ls: float = var_output(math.nan)
    drift_se: float = var_output(math.nan)
    mean: float = var_output(math.nan)
    t_mean: float = var_output(math.nan)
    n: int = var_output(0)
    skipped: int = var_output(0)
    ready: bool = var_output(False)
    # VAR
    y_prev: float = var_internal(0.0)
    have_prev: bool = var_internal(False)
    h_acc: float = var_internal(0.0)
    n_e: int = var_internal(0)
    mean_e: float = var_internal(0.0)
    m2_e: float = var_internal(0.0)
    sum_e: float = var_internal(0.0)
    sum_h: float = var_internal(0.0)
    t: float = var_internal(0.0)
    called: bool = var_internal(False)
    c_ty: float = var_internal(0.0)
    m2_t: float = var_internal(0.0)

    def clear(self) -> None:
        """Forget all samples (the same as a call with reset=TRUE, without a sample)."""
        self.sigma = self.drift = self.drift_ls = self.drift_se = math.nan
        self.mean = self.t_mean = math.nan
        self.n = self.skipped = self.n_e = 0
        self.ready = self.have_prev = self.called = False
        self.y_prev = self.h_acc = self.mean_e = self.m2_e = self.sum_e = self.sum_h = 0.0
        self.t = self.c_ty = self.m2_t = 0.0

    def execute(self, dt: float) -> None:
        if self.reset:
            self.clear()
        if self.called:
            self.t += dt
        else:
            self.called = True
            self.t = 0.0
        y = self.y
        if y != y or y in (math.inf, -math.inf):  # NaN or inf: skip, break the chain
            self.skipped += 1
            self.have_prev = False
            return
        n = self.n + 1
        self.n = n
        t = self.t
        if n == 1:
            self.mean, self.t_mean = y, t
        else:
            d_t = t - self.t_mean
            self.t_mean += d_t / n
            self.mean += (y - self.mean) / n
            self.c_ty += d_t * (y - self.mean)  # co-moment: old t mean, new y mean
            self.m2_t += d_t * (t - self.t_mean)
            if self.m2_t > 0.0:
                self.drift_ls = self.c_ty / self.m2_t
        if self.have_prev:
            h = self.h_acc + dt
            e = y - self.y_prev
            n_e = self.n_e + 1
            self.n_e = n_e
            d = e - self.mean_e
            self.mean_e += d / n_e
            self.m2_e += d * (e - self.mean_e)
            self.sum_e += e
            self.sum_h += h
            if self.sum_h > 0.0:
                self.drift = self.sum_e / self.sum_h
            if n_e >= 2:
                self.sigma = math.sqrt(max(self.m2_e, 0.0) / (n_e - 1) / 2.0)
                if self.m2_t > 0.0:
                    self.drift_se = self.sigma / math.sqrt(self.m2_t)
        self.y_prev = y
        self.h_acc = 0.0
        self.have_prev = True
        self.ready = n >= self.n_ready and self.n_e >= 2


__all__ = ["VarianceEstimator"]
