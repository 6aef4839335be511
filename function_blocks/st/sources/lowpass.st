(* LowPass: first-order low-pass filter for the timing of relay switches
   (Hansson et al., eq. 1-2).  yf(t) = c*yf(t - h) + (1 - c)*y(t),  c = (1 - x)/(1 + x).
   Same behaviour as function_blocks/lowpass.py (see its docstring):
   the first finite sample initialises yf = y; sigma finite and <= 0 (noise free) makes
   the filter a pass-through (c = 0); a non-finite y holds yf and is counted in skipped;
   x is clamped to [1e-6, 1], a NaN x counts as the default 0.01.
   Before the first finite sample yf is NaN (from the first call on). *)

FUNCTION_BLOCK LowPass
VAR_INPUT
    y     : LREAL;          (* measurement *)
    x     : LREAL := 0.01;  (* sigma_des^2/sigma_eta^2, clamped to [1e-6, 1] *)
    sigma : LREAL := 1.0;   (* sigma_eta if known (> 0 or NaN: noisy); finite <= 0: noise free *)
    reset : BOOL := FALSE;  (* TRUE: re-initialise on this scan's y *)
END_VAR
VAR_OUTPUT
    yf      : LREAL;        (* filtered value *)
    c       : LREAL := 0.9801980198019802;  (* coefficient in use (x = 0.01) *)
    skipped : DINT;         (* NaN/inf samples (yf held) *)
END_VAR
VAR
    initialised : BOOL := FALSE;
END_VAR
VAR_TEMP
    xc : LREAL;
END_VAR

IF sigma = sigma AND sigma <= 0.0 THEN
    c := 0.0;
ELSE
    xc := x;
    IF xc <> xc THEN
        xc := 0.01;
    END_IF;
    xc := MIN(1.0, MAX(1.0E-6, xc));
    c := (1.0 - xc) / (1.0 + xc);
END_IF;
IF y - y <> 0.0 THEN  (* NaN or inf *)
    skipped := skipped + 1;
    IF NOT initialised THEN
        yf := NAN_LREAL();
    END_IF;
    RETURN;
END_IF;
IF reset OR NOT initialised THEN
    yf := y;
    initialised := TRUE;
ELSE
    yf := c * yf + (1.0 - c) * y;
END_IF;
END_FUNCTION_BLOCK
