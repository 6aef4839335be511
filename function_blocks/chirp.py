"""Linear chirp after the relay switches (Hansson et al., II-A.3)."""

from __future__ import annotations

import math

from function_blocks.base import FunctionBlock, Var

TWO_PI = 2.0 * math.pi


class Chirp(FunctionBlock):
    """u = u0 + s·A·sin(φ(t)), instantaneous frequency rising linearly from 0 to f_end.

    ::

        FUNCTION_BLOCK Chirp
        VAR_INPUT
            u0           : REAL := 0;    (* operating point *)
            amplitude    : REAL := 1;    (* A (the relay's Δu_eff in the sequencer) *)
            t_period     : REAL := NaN;  (* T_period from the relay, s *)
            chirp_length : REAL := 2;    (* relative length: T_c = chirp_length·T_period *)
            sign         : REAL := 1;    (* +1 starts upwards, −1 downwards *)
            reset        : BOOL := FALSE;(* TRUE: restart at t = 0 *)
        END_VAR
        VAR_OUTPUT
            u        : REAL;  (* output *)
            t        : REAL;  (* s since chirp start *)
            f        : REAL;  (* instantaneous frequency, Hz *)
            phi      : REAL;  (* phase, rad *)
            f_end    : REAL;  (* 1/(4·T_period), Hz *)
            duration : REAL;  (* T_c, s *)
            done     : BOOL;  (* t >= T_c (or invalid T_period / length) *)
        END_VAR

    Reading of the paper: "the chirp angular frequency varies linearly between 0 Hz and
    1/(4T_period)" is read as the *instantaneous frequency in Hz*:
    f(t) = dφ/dt / 2π = f_end·t/T_c, f_end = 1/(4·T_period), hence
    φ(t) = 2π·f_end·t²/(2·T_c) = π·f_end·t²/T_c. Over the chirp the phase advances by
    π·f_end·T_c = π·chirp_length/4 (Ch2: a quarter cycle, Ch4: half a cycle), i.e. the
    chirp excites frequencies below half the relay's oscillation frequency, as intended.

    Start: φ(0) = 0, so u starts exactly at u0 and is continuous from there (no phase or
    amplitude jump inside the chirp). Entered after a relay switch, the step from the relay
    level to u0 goes in the switch's direction (choose ``sign`` accordingly) and is smaller
    than a relay switch. Samples are produced for t in [0, T_c); in the scan where
    t >= T_c the block is done and holds the last output. An invalid T_period or length
    (NaN, <= 0) gives done at once with u = u0 (never an unbounded output).
    """

    VAR_INPUT = {
        "u0": Var(float, 0.0),
        "amplitude": Var(float, 1.0),
        "t_period": Var(float, math.nan),
        "chirp_length": Var(float, 2.0),
        "sign": Var(float, 1.0),
        "reset": Var(bool, False),
    }
    VAR_OUTPUT = {
        "u": Var(float, 0.0),
        "t": Var(float, 0.0),
        "f": Var(float, 0.0),
        "phi": Var(float, 0.0),
        "f_end": Var(float, math.nan),
        "duration": Var(float, math.nan),
        "done": Var(bool, False),
    }
    VAR = {"started": Var(bool, False)}

    def execute(self, dt: float) -> None:
        if self.reset or not self.started:
            self.started = True
            self.t = 0.0
            self.done = False
            tp, x = self.t_period, self.chirp_length
            ok = tp == tp and 0.0 < tp < math.inf and x == x and 0.0 < x < math.inf
            self.f_end = 0.25 / tp if ok else math.nan
            self.duration = x * tp if ok else 0.0
            self.phi = 0.0
            self.f = 0.0
            if not ok:
                self.done = True
                self.u = self.u0
                return
        else:
            if self.done:
                return
            self.t += dt
        t, tc = self.t, self.duration
        if t >= tc * (1.0 - 1e-9):  # tolerate the rounding of a sum of dt
            self.done = True
            return
        fe = self.f_end
        self.f = fe * t / tc
        self.phi = math.pi * fe * t * t / tc
        self.u = self.u0 + self.sign * self.amplitude * math.sin(self.phi)
