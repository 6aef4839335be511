"""PID controller block with modes and bumpless transfer (reference.md §6)."""

from __future__ import annotations

import math
from numbers import Real
from typing import Any

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output
from function_blocks.modes import FaultAction, PIDMode

MANUAL = PIDMode.MANUAL
AUTO = PIDMode.AUTO
TRACKING = PIDMode.TRACKING
TUNING = PIDMode.TUNING
MODES = tuple(m.value for m in PIDMode)  # plain strings, as in messages

HOLD = FaultAction.HOLD
SAFE = FaultAction.SAFE

_INF = math.inf
_isfinite = math.isfinite

# Inputs that are parameters: validated together, applied bumplessly when they change.
PARAM_NAMES = (
    "K", "Ti", "Td", "N", "b", "c", "Tt", "u_min", "u_max", "rate_limit",
    "reverse", "fault_action", "u_safe",
)  # fmt: skip


class PID(FunctionBlock):
    """Two-degree-of-freedom PID in ISA form with modes and bumpless transfer.

    ::

        FUNCTION_BLOCK PID
        VAR_INPUT
            mode_req    : STRING := 'AUTO';  (* RETAIN; MANUAL | AUTO | TRACKING | TUNING *)
            r           : REAL;              (* setpoint *)
            y           : REAL;              (* process value *)
            u_man       : REAL;  (* RETAIN; operator output in MANUAL; tracks u otherwise *)
            u_track     : REAL;  (* external output in TRACKING/TUNING; tracks u otherwise *)
            K           : REAL := 1.0;  (* RETAIN; gain, >= 0 (sign through `reverse`) *)
            Ti          : REAL := 0.0;  (* RETAIN; integral time [s]; 0 or inf: no I action *)
            Td          : REAL := 0.0;  (* RETAIN; derivative time [s]; 0: no D action *)
            N           : REAL := 10.0; (* RETAIN; derivative filter: time constant Td/N *)
            b, c        : REAL := 1.0, 0.0;  (* RETAIN; setpoint weights of P and D *)
            Tt          : REAL := 0.0;  (* tracking time [s]; 0: default; inf: no anti-windup *)
            u_min, u_max: REAL := -inf, inf; (* output limits, every mode *)
            rate_limit  : REAL := 0.0;       (* |du/dt| [units/s] in AUTO; 0 or inf: none *)
            reverse     : BOOL := FALSE;     (* TRUE: error sign flipped, e = y - r *)
            sensor_fault: BOOL := FALSE;     (* y is not to be trusted *)
            fault_action: STRING := 'hold';  (* 'hold' last u | 'safe': go to u_safe *)
            u_safe      : REAL := 0.0;
        END_VAR
        VAR_OUTPUT
            u           : REAL;  (* RETAIN; control signal, always finite, within limits *)
            mode        : STRING;            (* active mode *)
            e           : REAL;              (* error as acted on: ±(r - y) *)
            p, i, d     : REAL;              (* the three parts of the unlimited output v *)
            saturated   : BOOL;              (* u <> v: limited by u_min/u_max or rate *)
            param_error : BOOL;  param_reason : STRING;
            input_error : BOOL;  input_reason : STRING;
        END_VAR
        VAR  (* xi RETAIN; the parameters in force end in _; seen: the raw ones *)
            xi, xd, r_prev, y_prev, e_prev, aw_prev : REAL;
            started, stale, mode_bad : BOOL;  preason : STRING;  seen : ARRAY[*] OF REAL;
            k_, ti_, td_, n_, b_, c_, tt_, umin_, umax_, rate_ : REAL;  rev_ : BOOL;
            faction_ : STRING;  usafe_, ks, ki, tt_eff, h_c, ad, bd, ar : REAL;
        END_VAR

    **Control law** (AUTO), with s = +1 (direct) or -1 (reverse)::

        v = p + i + d,   p = s·K·(b·r - y),
        Td/N · dd/dt + d = s·K·Td · d/dt(c·r - y),
        di/dt = s·K/Ti · (r - y) + (u - v)/Tt,          u = limits(rate(v)).

    "Direct" is the formula as written, for a process whose gain is positive (more u, more
    y; ISA calls this a "reverse-acting" controller); ``reverse = TRUE`` flips the sign of
    the error (e = y - r) for a process with negative gain. K itself must be >= 0.

    **Discretisation**, h = the scan's dt (seconds since the previous call):

    - I: forward Euler of the past interval, done at the start of the scan with the e and
      u - v of the previous scan: ``i += s·K·h/Ti · e_prev + h/(Tt+h) · (u_prev - v_prev)``.
      The tracking term is backward (implicit) Euler, so its gain h/(Tt+h) < 1 is stable
      for any h; with constant h and Tt >> h this is Åström's classic algorithm.
    - D: backward difference, ``d = Td/(Td+N·h) · d + s·K·Td·N/(Td+N·h) · Δ(c·r - y)``,
      stable (pole in [0, 1)) for any h > 0. Δ is formed from the previous r and y with the
      current c, so a change of c gives no derivative kick. c = 0 (default) is derivative on
      measurement: a setpoint step gives no kick.
    - Tt = 0 means the default sqrt(Ti·Td) when Td > 0, else Ti. Without integral action
      (Ti = 0 or inf) there is no back-calculation: i is then a constant bias (manual
      reset), changed only by bumpless transfers.
    - Rate limit: in AUTO, u may move at most rate_limit·h from the previous u.
    - h = 0 (or a NaN/negative/inf dt, which counts as 0): no integration, the D part and
      its memories are held, the rate limit holds u.

    **Modes.** AUTO: the law above. MANUAL: u = u_man. TRACKING: u = u_track (an external
    value, e.g. a backup controller). TUNING: the autotuner drives u through u_track; it is
    TRACKING internally but reported as its own mode. In every mode u is clamped to
    [u_min, u_max]; outside AUTO there is no rate limit (the external source owns the
    trajectory). Outside AUTO the integrator tracks exactly: i := u - p - d every scan.
    An unknown mode_req keeps the active mode and sets param_error.

    **Bumpless transfer** (the exact rule): in a scan where v would jump, the I state
    absorbs the jump of the P and D parts, i := v_target - p - d, and v := v_target.
    v_target is (1) the previous u on a change into AUTO, and on recovery from an input
    fault in AUTO; (2) the v the old parameters would have given in this scan, on any
    accepted change of K, Ti, Td, N, b, c, reverse (Ti alone is bumpless by itself since i
    is kept in output units). The scan of a transfer does no integration. Into MANUAL and
    TRACKING/TUNING: u_man and u_track are VAR_IN_OUT-like, they take the value of u at the
    end of every scan in which they are not the active source, so a switch is bumpless
    unless the caller writes a different value in that scan (which is then a deliberate
    step). Limit changes are not smoothed (limits are hard).

    **Start.** After a cold start i = 0 (no bias) and the first scan has no rate limit and
    no derivative history (Δ = 0). RETAIN: xi, u and u_man, so a warm restart resumes with
    the integral of before (v = p + i; the first scan is not forced to the old u), and the
    tuning parameters K, Ti, Td, N, b, c and mode_req, so it resumes with the parameters in
    force (a tuning applied before the restart); the limits, rate limit, direction and
    fault reaction are engineering data and come from the configuration.
    Parameters can also be written with ``set_params(K=..., Ti=...)``: the same inputs,
    applied and checked at the next scan.

    **Bad parameters** (never raised in the scan): K finite >= 0; Ti >= 0 (inf allowed);
    Td finite >= 0; N finite > 0; b, c finite >= 0; Tt >= 0 (inf allowed); u_min, u_max
    not NaN, u_min <= u_max, u_min < inf, u_max > -inf; rate_limit >= 0 (inf allowed);
    u_safe finite; fault_action in {'hold', 'safe'}. A changed parameter set with any
    invalid value is rejected as a whole: the previous valid set stays in force,
    param_error is TRUE and param_reason names the parameter, until a valid set arrives.

    **Bad inputs.** r or y NaN/inf/non-numeric, or sensor_fault TRUE, in AUTO: u holds its
    last value (fault_action 'hold') or goes to u_safe clamped to the limits ('safe'); the
    integrator and the D part are frozen; input_error is TRUE with input_reason. When the
    inputs are good again the controller resumes bumplessly from the held u. Outside AUTO
    the output follows its source; a NaN u_man/u_track holds the last u. A non-finite v
    (overflow) also holds u. u is therefore always finite and within the limits.
    """

    # VAR_INPUT
    mode_req: str = var_input(AUTO, retain=True)
    r: float = var_input(0.0)
    y: float = var_input(0.0)
    u_man: float = var_input(0.0, retain=True)
    u_track: float = var_input(0.0)
    K: float = var_input(1.0, retain=True)
    Ti: float = var_input(0.0, retain=True)
    Td: float = var_input(0.0, retain=True)
    N: float = var_input(10.0, retain=True)
    b: float = var_input(1.0, retain=True)
    c: float = var_input(0.0, retain=True)
    Tt: float = var_input(0.0)
    u_min: float = var_input(-_INF)
    u_max: float = var_input(_INF)
    rate_limit: float = var_input(0.0)
    reverse: bool = var_input(False)
    sensor_fault: bool = var_input(False)
    fault_action: str = var_input(HOLD)
    u_safe: float = var_input(0.0)
    # VAR_OUTPUT
    u: float = var_output(0.0, retain=True)
    mode: str = var_output(AUTO)
    e: float = var_output(0.0)
    p: float = var_output(0.0)
    i: float = var_output(0.0)
    d: float = var_output(0.0)
    saturated: bool = var_output(False)
    param_error: bool = var_output(False)
    param_reason: str = var_output("")
    input_error: bool = var_output(False)
    input_reason: str = var_output("")
    # VAR
    # dynamic state
    xi: float = var_internal(0.0, retain=True, doc="integrator (I part, output units)")
    xd: float = var_internal(0.0, doc="derivative filter state (D part)")
    r_prev: float = var_internal(0.0)
    y_prev: float = var_internal(0.0)
    e_prev: float = var_internal(0.0, doc="r - y of the previous good scan")
    aw_prev: float = var_internal(0.0, doc="u - v of the previous scan")
    started: bool = var_internal(False, doc="a good scan has set r_prev, y_prev")
    stale: bool = var_internal(False, doc="inputs were bad: re-base and transfer bumplessly")
    mode_bad: bool = var_internal(False)
    preason: str = var_internal("", doc="why the last parameter set was rejected")
    # the parameters in force (validated), and the raw inputs last seen
    seen: tuple = var_internal((), doc="raw parameter inputs at the last check")
    k_: float = var_internal(1.0)
    ti_: float = var_internal(0.0)
    td_: float = var_internal(0.0)
    n_: float = var_internal(10.0)
    b_: float = var_internal(1.0)
    c_: float = var_internal(0.0)
    tt_: float = var_internal(0.0)
    umin_: float = var_internal(-_INF)
    umax_: float = var_internal(_INF)
    rate_: float = var_internal(0.0)
    rev_: bool = var_internal(False)
    faction_: str = var_internal(HOLD)
    usafe_: float = var_internal(0.0)
    # derived from the parameters (and h): recomputed when they change
    ks: float = var_internal(1.0, doc="signed gain s·K")
    ki: float = var_internal(0.0, doc="s·K/Ti, 0 without I action")
    tt_eff: float = var_internal(_INF, doc="effective Tt, inf: no back-calculation")
    h_c: float = var_internal(-1.0, doc="h the coefficients below were computed for")
    ad: float = var_internal(0.0)
    bd: float = var_internal(0.0)
    ar: float = var_internal(0.0)

    def set_params(self, **params: Any) -> None:
        """Write parameter inputs; they are validated and applied bumplessly next scan."""
        bad = [n for n in params if n not in PARAM_NAMES]
        if bad:
            raise TypeError(f"PID.set_params: not a parameter: {', '.join(bad)}")
        self._apply(params, where="set_params")

    # --- the scan -------------------------------------------------------------------
    def execute(self, dt: float) -> None:
        """One scan: mode, parameters, measurement, then the active mode's output."""
        h = _step_of(dt)
        if h != self.h_c:
            self._coefficients(h)
        r = self.r
        y = self.y
        fault = bool(self.sensor_fault)
        ok = _finite_pair(r, y) and not fault
        prev_mode = self.mode
        mode = self._resolve_mode(prev_mode)
        auto = mode == AUTO
        continuing = auto and prev_mode == AUTO and ok and self.started and not self.stale
        # integrate the past interval with the parameters that were in force over it
        if continuing and h > 0.0:
            self.xi += self.ki * h * self.e_prev + self.ar * self.aw_prev
        target = self._parameter_change(r, y, h, continuing)
        u_prev = self.u
        first = not self.started
        p, d, rebased = self._measure(r, y, h, ok)
        if auto:
            if prev_mode != AUTO or rebased:
                target = u_prev  # into AUTO, or back from bad inputs: continue from u
            self._auto(mode, p, d, ok, fault, target, u_prev, h, first)
        else:
            self._follow_source(mode, p, d, ok, fault, u_prev)

    def _resolve_mode(self, prev_mode: str) -> str:
        """The requested mode if it is one, else the active one (and ``param_error``)."""
        req = self.mode_req
        if req == prev_mode or req in MODES:
            self.mode_bad = False
            return req
        self.mode_bad = True
        return prev_mode

    def _parameter_change(self, r: float, y: float, h: float, continuing: bool) -> float | None:
        """Check a changed parameter set; return the v to keep (bumpless) when a new set is
        accepted while the law runs on, else None.  Sets ``param_error``/``param_reason``."""
        target: float | None = None
        raw = (
            self.K, self.Ti, self.Td, self.N, self.b, self.c, self.Tt, self.u_min,
            self.u_max, self.rate_limit, self.reverse, self.fault_action, self.u_safe,
        )  # fmt: skip
        if raw != self.seen:
            self.seen = raw
            if continuing:
                p_old, d_old = self._pd(r, y, h)
                v_old = p_old + self.xi + d_old
                if self._accept(raw, h):
                    target = v_old
            else:
                self._accept(raw, h)
        if self.mode_bad:
            self.param_error = True
            self.param_reason = (self.preason
                                 or f"mode_req={self.mode_req!r}: not one of {MODES}")
        else:
            self.param_error = bool(self.preason)
            self.param_reason = self.preason
        return target

    def _measure(self, r: float, y: float, h: float, ok: bool) -> tuple[float, float, bool]:
        """P and D parts from good inputs (0, 0 and ``stale`` from bad ones); True as the
        third value when good inputs follow bad ones (or the first scan) and the memories
        were re-based, after bad inputs, which the AUTO mode continues bumplessly."""
        if not ok:
            self.stale = True
            return 0.0, 0.0, False
        rebased = False
        if not self.started or self.stale:
            self.r_prev = r
            self.y_prev = y
            self.started = True
            rebased = self.stale
            self.stale = False
        p, d = self._pd(r, y, h)
        if h > 0.0:
            self.xd = d
            self.r_prev = r
            self.y_prev = y
        self.p = p
        self.d = d
        e = r - y
        self.e_prev = e
        self.e = -e if self.rev_ else e
        return p, d, rebased

    def _auto(self, mode: str, p: float, d: float, ok: bool, fault: bool,
              target: float | None, u_prev: float, h: float, first: bool) -> None:
        """AUTO: the control law, limits and rate limit; bad inputs hold (or go safe)."""
        umin = self.umin_
        umax = self.umax_
        if not ok:
            # hold (or safe value), integrator and D frozen
            self.input_error = True
            self.input_reason = "sensor_fault" if fault else "r or y not finite"
            u = self.usafe_ if self.faction_ == SAFE else u_prev
            self.aw_prev = 0.0
            self.saturated = False
            self._finish(umin if u < umin else umax if u > umax else u, mode)
            return
        if target is not None:
            self.xi = target - p - d
            v = target
        else:
            v = p + self.xi + d
        if not _isfinite(v):
            self.input_error = True
            self.input_reason = "controller output not finite (overflow)"
            self.aw_prev = 0.0
            self.stale = True
            self.saturated = True
            self._finish(umin if u_prev < umin else umax if u_prev > umax else u_prev, mode)
            return
        self.input_error = False
        self.input_reason = ""
        u = umin if v < umin else umax if v > umax else v
        rate = self.rate_
        if 0.0 < rate < _INF and not first:
            step = rate * h
            if u > u_prev + step:
                u = u_prev + step
            elif u < u_prev - step:
                u = u_prev - step
        self.aw_prev = u - v
        self.saturated = u != v
        self.i = self.xi
        self._finish(u, mode)

    def _follow_source(self, mode: str, p: float, d: float, ok: bool, fault: bool,
                       u_prev: float) -> None:
        """MANUAL, TRACKING, TUNING: the output follows its source, the integrator tracks."""
        umin = self.umin_
        umax = self.umax_
        src = self.u_man if mode == MANUAL else self.u_track
        src_ok = _finite(src)
        if src_ok:
            u = umin if src < umin else umax if src > umax else src
            self.saturated = u != src
        else:
            u = umin if u_prev < umin else umax if u_prev > umax else u_prev
            self.saturated = False
        if ok:
            self.xi = u - p - d
            self.i = self.xi
        self.aw_prev = 0.0
        if not src_ok:
            self.input_error = True
            self.input_reason = ("u_man" if mode == MANUAL else "u_track") + " not finite"
        elif not ok:
            self.input_error = True
            self.input_reason = "sensor_fault" if fault else "r or y not finite"
        else:
            self.input_error = False
            self.input_reason = ""
        self._finish(u, mode)

    def _finish(self, u: float, mode: str) -> None:
        """Publish u and the mode; the inactive output sources track u (bumpless)."""
        self.u = u
        self.mode = mode
        if mode != MANUAL:
            self.u_man = u
        if mode != TRACKING and mode != TUNING:
            self.u_track = u

    def _pd(self, r: float, y: float, h: float) -> tuple[float, float]:
        """P part and the new D part for this scan with the parameters in force (pure)."""
        p = self.ks * (self.b_ * r - y)
        if self.td_ > 0.0:
            if h > 0.0:
                dw = self.c_ * (r - self.r_prev) - (y - self.y_prev)
                d = self.ad * self.xd + self.bd * dw
            else:
                d = self.xd
        else:
            d = 0.0
        return p, d

    def _coefficients(self, h: float) -> None:
        """Discretisation coefficients for step h and the parameters in force."""
        self.h_c = h
        td = self.td_
        if td > 0.0 and h > 0.0:
            self.ad = td / (td + self.n_ * h)
            self.bd = self.ks * self.n_ * self.ad
        else:
            self.ad = 0.0
            self.bd = 0.0
        tt = self.tt_eff
        self.ar = h / (tt + h) if tt < _INF and h > 0.0 else 0.0

    def _accept(self, raw: tuple, h: float) -> bool:
        """Validate a raw parameter set; apply it as a whole or keep the old one."""
        reason = _validate(*raw)
        self.preason = reason
        if reason:
            return False
        (K, Ti, Td, N, b, c, Tt, umin, umax, rate, rev, faction, usafe) = raw
        self.k_, self.ti_, self.td_, self.n_ = float(K), float(Ti), float(Td), float(N)
        self.b_, self.c_, self.tt_ = float(b), float(c), float(Tt)
        self.umin_, self.umax_, self.rate_ = float(umin), float(umax), float(rate)
        self.rev_, self.faction_, self.usafe_ = bool(rev), faction, float(usafe)
        ks = -self.k_ if self.rev_ else self.k_
        self.ks = ks
        integral = 0.0 < self.ti_ < _INF
        self.ki = ks / self.ti_ if integral else 0.0
        if not integral:
            self.tt_eff = _INF
        elif self.tt_ > 0.0:
            self.tt_eff = self.tt_
        else:
            self.tt_eff = math.sqrt(self.ti_ * self.td_) if self.td_ > 0.0 else self.ti_
        self._coefficients(h)
        return True


def _step_of(dt: Any) -> float:
    """The scan's h: dt when it is a finite positive number, else 0 (no integration)."""
    try:
        return dt if 0.0 < dt < _INF else 0.0
    except TypeError:
        return 0.0


def _finite(x: Any) -> bool:
    """A finite number (a non-number counts as not finite)."""
    try:
        return _isfinite(x)
    except TypeError:
        return False


def _finite_pair(r: Any, y: Any) -> bool:
    try:
        return _isfinite(r) and _isfinite(y)
    except TypeError:
        return False


def _validate(K, Ti, Td, N, b, c, Tt, umin, umax, rate, rev, faction, usafe) -> str:  # noqa: N803
    """'' if the parameter set is valid, else the reason naming the first bad parameter."""
    try:
        reason = _validate_law(K, Ti, Td, N, b, c, Tt) or _validate_output(umin, umax, rate,
                                                                          usafe)
    except TypeError as exc:
        return f"parameter of the wrong type: {exc}"
    if reason:
        return reason
    if faction not in (HOLD, SAFE):
        return f"fault_action={faction!r}: must be 'hold' or 'safe'"
    return ""


def _validate_law(K, Ti, Td, N, b, c, Tt) -> str:  # noqa: N803
    """The control law's parameters (TypeError for a non-number, caught by the caller)."""
    if not (_isfinite(K) and K >= 0.0):
        return f"K={K!r}: must be finite and >= 0 (use reverse for the sign)"
    if not Ti >= 0.0:
        return f"Ti={Ti!r}: must be >= 0 (0 or inf: no integral action)"
    if not (_isfinite(Td) and Td >= 0.0):
        return f"Td={Td!r}: must be finite and >= 0"
    if not (_isfinite(N) and N > 0.0):
        return f"N={N!r}: must be finite and > 0"
    if not (_isfinite(b) and b >= 0.0):
        return f"b={b!r}: must be finite and >= 0"
    if not (_isfinite(c) and c >= 0.0):
        return f"c={c!r}: must be finite and >= 0"
    if not Tt >= 0.0:
        return f"Tt={Tt!r}: must be >= 0 (0: default, inf: no anti-windup)"
    return ""


def _validate_output(umin, umax, rate, usafe) -> str:
    """The output's limits, rate limit and safe value."""
    if not (isinstance(umin, Real) and isinstance(umax, Real)):
        # checked first: two lists or two strings would pass the comparisons below
        return f"u_min={umin!r}, u_max={umax!r}: must be numbers"
    if umin != umin or umax != umax or umin == _INF or umax == -_INF:
        return f"u_min={umin!r}, u_max={umax!r}: must not be NaN or the wrong infinity"
    if umin > umax:
        return f"u_min={umin!r} > u_max={umax!r}"
    if not rate >= 0.0:
        return f"rate_limit={rate!r}: must be >= 0 (0 or inf: none)"
    if not _isfinite(usafe):
        return f"u_safe={usafe!r}: must be finite"
    return ""


__all__ = ["PID", "MANUAL", "AUTO", "TRACKING", "TUNING", "MODES", "HOLD", "SAFE", "PARAM_NAMES"]
