"""First-order low-pass filter for the timing of relay switches (Hansson et al., eq. 1–2)."""

from __future__ import annotations

import math

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output

X_DEFAULT = 0.01  # the paper's x = σ_des²/σ_η²


def lowpass_coefficient(x: float) -> float:
    """c = (1 − x)/(1 + x), with x clamped to [1e-6, 1] (NaN → the default 0.01).

    For white noise of variance σ_η², the output variance is (1 − c)/(1 + c)·σ_η² = x·σ_η².
    """
    if not x == x:  # NaN
        x = X_DEFAULT
    x = min(1.0, max(1e-6, x))
    return (1.0 - x) / (1.0 + x)


class LowPass(FunctionBlock):
    """ỹ(t) = c·ỹ(t − h) + (1 − c)·y(t), c = (1 − x)/(1 + x).

    ::

        FUNCTION_BLOCK LowPass
        VAR_INPUT
            y     : REAL;           (* measurement *)
            x     : REAL := 0.01;   (* σ_des²/σ_η², clamped to [1e-6, 1]; 1 = pass-through *)
            sigma : REAL := NaN;    (* σ_η if known; finite and <= 0 = noise free *)
            reset : BOOL := FALSE;  (* TRUE: re-initialise on this scan's y *)
        END_VAR
        VAR_OUTPUT
            yf      : REAL;  (* filtered value; NaN until the first finite sample *)
            c       : REAL;  (* coefficient in use *)
            skipped : INT;   (* NaN/inf samples (yf held) *)
        END_VAR
        VAR  initialised : BOOL  END_VAR

    Behaviour: the first finite sample initialises ỹ = y (no start transient). A noise-free
    process (``sigma`` finite and <= 0) makes the filter a pass-through (c = 0): there is no
    noise to suppress, and the filter would only add lag. A non-finite y holds ỹ and is
    counted. The coefficient does not depend on dt (the paper's per-sample form).
    """

    # VAR_INPUT
    y: float = var_input(math.nan)
    x: float = var_input(X_DEFAULT)
    sigma: float = var_input(math.nan)
    reset: bool = var_input(False)
    # VAR_OUTPUT
    yf: float = var_output(math.nan)
    c: float = var_output(lowpass_coefficient(X_DEFAULT))
    skipped: int = var_output(0)
    # VAR
    initialised: bool = var_internal(False)

    def execute(self, dt: float) -> None:
        s = self.sigma
        c = 0.0 if (s == s and s <= 0.0) else lowpass_coefficient(self.x)
        self.c = c
        y = self.y
        if y != y or y in (math.inf, -math.inf):
            self.skipped += 1
            return
        if self.reset or not self.initialised:
            self.yf = y
            self.initialised = True
        else:
            self.yf = c * self.yf + (1.0 - c) * y


__all__ = ["X_DEFAULT", "lowpass_coefficient", "LowPass"]
