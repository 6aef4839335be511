"""Asymmetric hysteresis relay with exponential start (Hansson et al., II-A.2)."""

from __future__ import annotations

import math

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output

RAMP_START = 1.0 / 64.0  # A0/Δu: the ramp starts at 1/64 of the relay amplitude


class Relay(FunctionBlock):
    """Relay u ∈ {u0 − γ·Δu_eff, u0 + Δu_eff} switching on a filtered measurement.

    ::

        FUNCTION_BLOCK Relay
        VAR_INPUT
            y          : REAL;            (* filtered measurement ỹ (switch timing) *)
            y0         : REAL := 0;       (* reference at relay time t = 0 *)
            drift      : REAL := 0;       (* a: y_ref(t) = y0 + a·t *)
            hysteresis : REAL := 0;       (* ε >= 0, absolute (y units) *)
            u0         : REAL := 0;       (* operating point *)
            amplitude  : REAL := 1;       (* Δu > 0 *)
            gamma      : REAL := 2;       (* asymmetry: low level u0 − γ·Δu *)
            direction  : STRING := 'direct';  (* 'direct' (K > 0) or 'reverse' (K < 0) *)
            n_switches : INT := 2;        (* done after this many switches *)
            ramp_time  : REAL := 0;       (* T_r: time from A0 to Δu; 0 = no ramp *)
            ramp_start : REAL := 1/64;    (* A0/Δu *)
            start_level: INT := 1;        (* +1: the ramp goes to the high level first,
                                             −1: to the low level u0 − γ·Δu first *)
            y_raw      : REAL := NaN;     (* unfiltered measurement (the ramp's hit) *)
            hit_samples: INT := 0;        (* m >= 1: the ramp's hit is y_raw beyond ε for
                                             m consecutive valid samples; <= 0: the hit
                                             is the switching condition on y *)
            reset      : BOOL := FALSE;   (* TRUE: restart at t = 0 with the ramp *)
        END_VAR
        VAR_OUTPUT
            u           : REAL;   (* relay output *)
            level       : INT;    (* +1 high, −1 low (the ramp has start_level's) *)
            ramping     : BOOL;   (* still on the exponential start *)
            ramp_held   : BOOL;   (* the ramp's hit holds the amplitude (hit_samples >= 1) *)
            t_hit       : REAL;   (* s from relay start of the first hit; NaN: none *)
            amp_eff     : REAL;   (* Δu_eff (= Δu unless the ramp was cut short) *)
            relay_high  : REAL;   (* u0 + Δu_eff *)
            relay_low   : REAL;   (* u0 − γ·Δu_eff *)
            switches    : INT;    (* level changes so far *)
            switch_times: ARRAY[*] OF REAL;  (* t of each switch, s from relay start *)
            t_period    : REAL;   (* longest interval between subsequent switches; NaN < 2 *)
            deviation   : REAL;   (* s·(y − y_ref(t)), s = +1 direct, −1 reverse *)
            t           : REAL;   (* s since relay start *)
            done        : BOOL;   (* switches >= n_switches *)
        END_VAR
        VAR
            started : BOOL;  amp_applied : REAL;  (* Δu of the level applied now *)
            t_ramp : REAL;  (* the ramp's clock: stands still while the ramp is held *)
            hit_count : INT;  (* consecutive valid y_raw on the other side of ramp_held *)
        END_VAR

    Exponential start: while ramping the output is u0 + A(t) (``start_level`` = +1) or
    u0 − γ·A(t) (``start_level`` = −1: the ramp goes to the low level first) with
    A(t) = Δu·r0^(1 − t/T_r) for t < T_r (r0 = ``ramp_start`` = 1/64, so A(0) = Δu/64 and the
    amplitude doubles every T_r/6), A(t) = Δu afterwards; time constant T_r/ln(1/r0).
    ``ramp_time`` <= 0 or NaN starts at the full level. If the switching condition is met
    while ramping, the amplitude applied so far (the previous scan's A) becomes Δu_eff and
    both levels use it: [u0 − γ·Δu_eff, u0 + Δu_eff] (the paper: "If the hysteresis is hit
    before the exponential ramp has reached its maximum allowed value, the control signal
    is adjusted to have a lower amplitude").

    The ramp's hit on the raw measurement (``hit_samples`` = m >= 1): the switches stay on
    y (the low-passed signal), but while ramping, m consecutive valid samples of
    lvl·s·(y_raw − y0 − a·t) > ε (lvl = the ramp's level, ±1) hold the ramp — its clock
    stops, the amplitude stays at the value applied — and m consecutive valid samples back
    inside (<= ε) release it (a noise-made hit, or a response that settles inside the
    band: the ramp goes on from the held amplitude, so the relay cannot stall below ε).
    Switch 1 while ramping (held or not) makes the amplitude applied Δu_eff, as above.
    The hit then comes when the response leaves the noise band, not one low-pass lag later
    (see the Autotuner header for why and for m). A non-finite y_raw neither counts nor
    resets the count.

    Switching (every scan with a finite y): with dev = s·(y − y0 − a·t), the high level
    (and the ramp) switches to low when dev > ε, the low level to high when dev < −ε. So a
    direct-acting process starts upwards; a reverse-acting one (s = −1) also starts with the
    high output level, and its y moves down. A drift a·t of the reference is followed, so
    the relay switches on deviations from the drift, not on the drift. With
    ``start_level`` = −1 a direct-acting process starts downwards (the low level first).

    Counting: every change of the output level after the ramp start is one switch; the
    first is the end of the ramp/high level. ``t_period`` is the longest interval between
    two subsequent switches, counted from switch 1 (t2 − t1, t3 − t2, ...). After
    ``n_switches`` switches ``done`` goes TRUE; the block goes on switching if still called.
    A non-finite y makes no switching decision (the output and the ramp continue).
    """

    # VAR_INPUT
    y: float = var_input(math.nan)
    y0: float = var_input(0.0)
    drift: float = var_input(0.0)
    hysteresis: float = var_input(0.0)
    u0: float = var_input(0.0)
    amplitude: float = var_input(1.0)
    gamma: float = var_input(2.0)
    direction: str = var_input("direct")
    n_switches: int = var_input(2)
    ramp_time: float = var_input(0.0)
    ramp_start: float = var_input(RAMP_START)
    start_level: int = var_input(1)
    y_raw: float = var_input(math.nan)
    hit_samples: int = var_input(0)
    reset: bool = var_input(False)
    # VAR_OUTPUT
    u: float = var_output(0.0)
    level: int = var_output(1)
    ramping: bool = var_output(False)
    ramp_held: bool = var_output(False)
    t_hit: float = var_output(math.nan)
    amp_eff: float = var_output(math.nan)
    relay_high: float = var_output(math.nan)
    relay_low: float = var_output(math.nan)
    switches: int = var_output(0)
    switch_times: list = var_output(None)
    t_period: float = var_output(math.nan)
    deviation: float = var_output(math.nan)
    t: float = var_output(0.0)
    done: bool = var_output(False)
    # VAR
    started: bool = var_internal(False)
    amp_applied: float = var_internal(0.0)
    t_ramp: float = var_internal(0.0)
    hit_count: int = var_internal(0)

    def ramp_amplitude(self, t: float) -> float:
        """A(t) of the exponential start (Δu once t >= ramp_time)."""
        du, tr, r0 = self.amplitude, self.ramp_time, self.ramp_start
        if not (tr > 0.0) or t >= tr or not (0.0 < r0 < 1.0):
            return du
        return du * r0 ** (1.0 - t / tr)

    def _levels(self) -> None:
        a = self.amp_eff
        self.relay_high = self.u0 + a
        self.relay_low = self.u0 - self.gamma * a

    def execute(self, dt: float) -> None:
        if self.reset or not self.started:
            self._restart()
            dt = 0.0
        self.t += dt
        t = self.t
        s = -1.0 if self.direction == "reverse" else 1.0
        if self.ramping and self.hit_samples >= 1:
            self._ramp_hit(s * (self.y_raw - self.y0 - self.drift * t), t)
        if self.ramping and not self.ramp_held:
            self.t_ramp += dt
        y = self.y
        if y == y and y not in (math.inf, -math.inf):
            self._decide(s * (y - self.y0 - self.drift * t), t)
        if self.ramping:
            self._ramp_output()
        self._levels()
        if not self.ramping:
            self.u = self.relay_high if self.level > 0 else self.relay_low

    def _restart(self) -> None:
        """A new experiment: time, switches and the ramp from the start."""
        self.started = True
        self.t = 0.0
        self.switches = 0
        self.switch_times = []
        self.t_period = math.nan
        self.done = False
        self.level = -1 if self.start_level < 0 else 1
        self.amp_eff = self.amplitude
        self.ramping = self.ramp_time > 0.0 and self.ramp_start < 1.0
        self.amp_applied = 0.0
        self.t_ramp = 0.0
        self.ramp_held = False
        self.t_hit = math.nan
        self.hit_count = 0

    def _decide(self, dev: float, t: float) -> None:
        """Switch when the valid deviation crosses the hysteresis against the level; a
        switch during the ramp ends it at the amplitude applied so far."""
        self.deviation = dev
        eps = self.hysteresis
        new_level = 0
        if self.level > 0 and dev > eps:
            new_level = -1
        elif self.level < 0 and dev < -eps:
            new_level = 1
        if new_level:
            if self.ramping:
                self.ramping = self.ramp_held = False
                # the amplitude applied so far; A(0) if the very first scan triggers
                a = self.amp_applied if self.amp_applied > 0.0 else self.ramp_amplitude(0.0)
                self.amp_eff = min(self.amplitude, a)
            self._switch(new_level, t)

    def _ramp_output(self) -> None:
        """The exponential start's output at the ramp's own time (held while hit)."""
        a = self.ramp_amplitude(self.t_ramp)
        if a >= self.amplitude:
            self.ramping = False
            self.ramp_held = False
        self.amp_applied = a
        self.u = self.u0 + (a if self.level > 0 else -self.gamma * a)
        self.amp_eff = self.amplitude

    def _ramp_hit(self, dev_raw: float, t: float) -> None:
        """Hold or release the ramp on m consecutive valid raw samples (see above)."""
        if not (dev_raw == dev_raw and dev_raw not in (math.inf, -math.inf)):
            return
        beyond = self.level * dev_raw > self.hysteresis
        if beyond != self.ramp_held:
            self.hit_count += 1
            if self.hit_count >= self.hit_samples:
                self.ramp_held = beyond
                self.hit_count = 0
                if beyond and not self.t_hit == self.t_hit:
                    self.t_hit = t
        else:
            self.hit_count = 0

    def _switch(self, level: int, t: float) -> None:
        self.level = level
        times = self.switch_times
        times.append(t)
        n = len(times)
        self.switches = n
        if n >= 2:
            gap = times[-1] - times[-2]
            tp = self.t_period
            self.t_period = gap if not tp == tp or gap > tp else tp
        if n >= self.n_switches:
            self.done = True


__all__ = ["RAMP_START", "Relay"]
