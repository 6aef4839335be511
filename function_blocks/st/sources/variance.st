(* VarianceEstimator: Welford's online estimate of the noise and drift of
   y = a*t + b + eta(t) from the one-step difference (Hansson et al., II-A.1).
   Same behaviour as function_blocks/variance.py (see its docstring): e = y(t) - y(t-h);
   sigma = sqrt(Var[e]/2); drift = sum(e)/sum(h); drift_ls = least-squares slope of y on t
   with its standard error drift_se; a non-finite y is skipped, counted, and breaks the
   difference chain. Time runs from the first call (its dt ignored).
   Outputs that are not known yet are NaN (from the first call on). *)

FUNCTION_BLOCK VarianceEstimator
VAR_INPUT
    y       : LREAL;          (* measurement of this scan *)
    n_ready : DINT := 100;    (* valid samples of y until ready *)
    reset   : BOOL := FALSE;  (* TRUE: forget everything, then take this scan's y *)
    dt      : LREAL;          (* cycle time, s *)
END_VAR
VAR_OUTPUT
    sigma    : LREAL;  (* sigma_eta = sqrt(Var[e]/2); NaN until two differences *)
    drift    : LREAL;  (* a = sum(e)/sum(h) [y-units/s]; NaN until one difference *)
    drift_ls : LREAL;  (* least-squares slope of y on t; NaN until two samples *)
    drift_se : LREAL;  (* its standard error; NaN until known *)
    mean     : LREAL;  (* mean of the valid y; NaN until one sample *)
    t_mean   : LREAL;  (* mean time of the valid samples, s since the first call *)
    n        : DINT;   (* valid samples of y *)
    skipped  : DINT;   (* NaN/inf samples skipped *)
    ready    : BOOL;   (* n >= n_ready AND sigma known *)
    n_e      : DINT;   (* one-step differences used (the Python block's internal n_e) *)
END_VAR
VAR
    y_prev    : LREAL;
    have_prev : BOOL;
    h_acc     : LREAL;
    mean_e    : LREAL;
    m2_e      : LREAL;
    sum_e     : LREAL;
    sum_h     : LREAL;
    t         : LREAL;
    called    : BOOL;
    c_ty      : LREAL;
    m2_t      : LREAL;
END_VAR
VAR_TEMP
    d_t : LREAL;
    h   : LREAL;
    e   : LREAL;
    d   : LREAL;
END_VAR

IF reset OR NOT called THEN  (* forget all samples *)
    sigma := NAN_LREAL();
    drift := sigma;
    drift_ls := sigma;
    drift_se := sigma;
    mean := sigma;
    t_mean := sigma;
    n := 0;
    skipped := 0;
    n_e := 0;
    ready := FALSE;
    have_prev := FALSE;
    called := FALSE;
    y_prev := 0.0;
    h_acc := 0.0;
    mean_e := 0.0;
    m2_e := 0.0;
    sum_e := 0.0;
    sum_h := 0.0;
    t := 0.0;
    c_ty := 0.0;
    m2_t := 0.0;
END_IF;
IF called THEN
    t := t + dt;
ELSE
    called := TRUE;
    t := 0.0;
END_IF;
IF y - y <> 0.0 THEN  (* NaN or inf: skip, break the chain *)
    skipped := skipped + 1;
    have_prev := FALSE;
    RETURN;
END_IF;
n := n + 1;
IF n = 1 THEN
    mean := y;
    t_mean := t;
ELSE
    d_t := t - t_mean;
    t_mean := t_mean + d_t / DINT_TO_LREAL(n);
    mean := mean + (y - mean) / DINT_TO_LREAL(n);
    c_ty := c_ty + d_t * (y - mean);  (* co-moment: old t mean, new y mean *)
    m2_t := m2_t + d_t * (t - t_mean);
    IF m2_t > 0.0 THEN
        drift_ls := c_ty / m2_t;
    END_IF;
END_IF;
IF have_prev THEN
    h := h_acc + dt;
    e := y - y_prev;
    n_e := n_e + 1;
    d := e - mean_e;
    mean_e := mean_e + d / DINT_TO_LREAL(n_e);
    m2_e := m2_e + d * (e - mean_e);
    sum_e := sum_e + e;
    sum_h := sum_h + h;
    IF sum_h > 0.0 THEN
        drift := sum_e / sum_h;
    END_IF;
    IF n_e >= 2 THEN
        sigma := SQRT(MAX(m2_e, 0.0) / DINT_TO_LREAL(n_e - 1) / 2.0);
        IF m2_t > 0.0 THEN
            drift_se := sigma / SQRT(m2_t);
        END_IF;
    END_IF;
END_IF;
y_prev := y;
h_acc := 0.0;
have_prev := TRUE;
ready := n >= n_ready AND n_e >= 2;
END_FUNCTION_BLOCK
