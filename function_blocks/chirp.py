"""Linear chirp after the relay switches (Hansson et al., II-A.3)."""

from __future__ import annotations

import math

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output

TWO_PI = 2.0 * math.pi


class Chirp(FunctionBlock):
    """u = u0 + s·A·sin(t·ω(t)), the paper's formula (3), ω(t) rising linearly 0 → f_end.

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
            f        : REAL;  (* instantaneous frequency dφ/dt / 2π, Hz *)
            phi      : REAL;  (* phase φ(t) = t·ω(t), rad *)
            f_end    : REAL;  (* 1/(4·T_period), Hz: the end value of the paper's ω(t) *)
            duration : REAL;  (* T_c, s *)
            done     : BOOL;  (* t >= T_c (or invalid T_period / length) *)
        END_VAR
        VAR  started : BOOL;  END_VAR

    Reading of the paper: formula (3) is u_chirp(t) = A·sin(t·ω(t)), and "the chirp angular
    frequency varies linearly between 0 Hz and 1/(4T_period)". We take it literally:
    ω(t) = 2π·f_end·t/T_c with f_end = 1/(4·T_period) Hz, so the phase is
    φ(t) = t·ω(t) = 2π·f_end·t²/T_c and the instantaneous frequency f(t) = 2·f_end·t/T_c
    rises from 0 to 2·f_end = 1/(2·T_period) — about the relay oscillation's own frequency
    (T_period is roughly half its period), i.e. the chirp sweeps the band below the
    critical frequency, as the paper intends. Over the chirp the phase advances by
    2π·f_end·T_c = π·chirp_length/2: Ch2 is half a cycle and Ch4 a full one, so the chirp
    of the paper's designs ends exactly at u0 (a bumpless hand-back).

    Start: φ(0) = 0, so u starts exactly at u0 and is continuous from there (no phase or
    amplitude jump inside the chirp). Entered after a relay switch, the step from the relay
    level to u0 goes in the switch's direction (choose ``sign`` accordingly) and is smaller
    than a relay switch. Samples are produced for t in [0, T_c); in the scan where
    t >= T_c the block is done and holds the last output. An invalid T_period or length
    (NaN, <= 0) gives done at once with u = u0 (never an unbounded output).
    """

    # VAR_INPUT
    u0: float = var_input(0.0)
    amplitude: float = var_input(1.0)
    t_period: float = var_input(math.nan)
    chirp_length: float = var_input(2.0)
    sign: float = var_input(1.0)
    reset: bool = var_input(False)
    # VAR_OUTPUT
    u: float = var_output(0.0)
    t: float = var_output(0.0)
    f: float = var_output(0.0)
    phi: float = var_output(0.0)
    f_end: float = var_output(math.nan)
    duration: float = var_output(math.nan)
    done: bool = var_output(False)
    # VAR
    started: bool = var_internal(False)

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
        self.f = 2.0 * fe * t / tc
        self.phi = TWO_PI * fe * t * t / tc
        self.u = self.u0 + self.sign * self.amplitude * math.sin(self.phi)


__all__ = ["TWO_PI", "Chirp"]
