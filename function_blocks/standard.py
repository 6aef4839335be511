"""IEC 61131-3 standard function blocks: timers, edge triggers, counters, bistables.

Semantics follow IEC 61131-3 (reference.md §5). Python specifics, common to all blocks:

- **Time** is in seconds (float) at the interface (``PT``, ``ET``) and is kept internally as
  integer nanoseconds, so a timer driven with ``dt = 0.1`` and ``PT = 1.0`` fires after
  exactly ten scans (summing floats would give 0.9999999999999999 and fire one scan late).
  The timers integrate the scan's ``dt``; they never read a clock, so they run in real and
  simulated time alike.
- **dt** that is NaN, negative, infinite or not a number counts as 0: time never runs
  backwards and a broken clock reading never fires a timer.
- **PT** that is NaN, negative or not a number is treated as ``T#0s`` (a TIME cannot be
  negative) and the extra output ``ERR`` is TRUE while it lasts; with PT = 0 TON and TOF
  pass IN straight through and TP gives no pulse. PT = +inf means "never elapses".
- **BOOL inputs** are coerced with ``bool()`` (REAL_TO_BOOL: any non-zero value, NaN
  included, is TRUE).
- **INT inputs** (``PV``) are rounded to the nearest integer (REAL_TO_INT) and clamped to the
  INT range [-32768, 32767]; a NaN or non-numeric PV counts as 0 and sets ``ERR``. CV
  saturates at the INT limits instead of overflowing.
- **First scan**: every edge memory starts as "the signal was FALSE before the first scan"
  (the standard's initial values: R_TRIG.M := FALSE, F_TRIG.M := TRUE). A CLK that is TRUE
  on the first scan is therefore a rising edge; a CLK that is FALSE on the first scan is
  *not* a falling edge (F_TRIG.Q stays FALSE).
- **RETAIN**: the edge memories and the counters' CV are RETAIN, as in the standard's
  declarations; timer and bistable states are not (a warm restart restarts them).
"""

from __future__ import annotations

import math

from function_blocks.base import FunctionBlock, var_input, var_internal, var_output

INT_MIN = -32768
INT_MAX = 32767
LTIME_MAX_NS = 2**63 - 1  # +inf PT saturates here: ~292 years, i.e. never


def _dt_ns(dt: object) -> int:
    """Scan time in integer nanoseconds; NaN, negative, infinite or junk → 0."""
    try:
        if 0.0 < dt < math.inf:  # type: ignore[operator]
            ns = dt * 1e9  # type: ignore[operator]
            return round(ns) if ns < LTIME_MAX_NS else LTIME_MAX_NS
    except TypeError:
        pass
    return 0


def _pt_ns(pt: object) -> int:
    """Preset time in integer nanoseconds; -1 marks an invalid PT (NaN, negative, junk)."""
    try:
        if pt >= 0.0:  # type: ignore[operator]  # False for NaN
            if pt * 1e9 >= LTIME_MAX_NS:  # type: ignore[operator]
                return LTIME_MAX_NS
            return round(pt * 1e9)  # type: ignore[operator]
    except TypeError:
        pass
    return -1


def _to_int(pv: object) -> tuple[int, bool]:
    """INT input: (value rounded and clamped to the INT range, valid flag)."""
    if type(pv) is int:
        return (INT_MIN if pv < INT_MIN else INT_MAX if pv > INT_MAX else pv), True
    try:
        f = float(pv)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return 0, False
    if f != f:
        return 0, False
    if f <= INT_MIN:
        return INT_MIN, True
    if f >= INT_MAX:
        return INT_MAX, True
    return round(f), True


# --- timers ---------------------------------------------------------------------------


class TON(FunctionBlock):
    """On-delay timer.

    ::

        FUNCTION_BLOCK TON
        VAR_INPUT
            IN  : BOOL;          (* start; FALSE resets at once *)
            PT  : TIME := 0.0;   (* preset [s] *)
        END_VAR
        VAR_OUTPUT
            Q   : BOOL;          (* TRUE once ET has reached PT while IN stayed TRUE *)
            ET  : TIME;          (* elapsed [s], 0 .. PT *)
            ERR : BOOL;          (* PT invalid (NaN/negative): treated as 0 *)
        END_VAR
        VAR  running : BOOL; elapsed_ns : LINT;  END_VAR

    Behaviour: the scan in which IN rises is time 0 (ET = 0); every further scan with IN
    TRUE adds dt to ET, which stops at PT; Q := ET >= PT. IN FALSE resets Q and ET in that
    same scan. A PT lowered below ET while running gives Q at once and ET := PT.
    """

    # VAR_INPUT
    IN: bool = var_input(False)
    PT: float = var_input(0.0, iec="TIME")
    # VAR_OUTPUT
    Q: bool = var_output(False)
    ET: float = var_output(0.0, iec="TIME")
    ERR: bool = var_output(False)
    # VAR
    running: bool = var_internal(False)
    elapsed_ns: int = var_internal(0, iec="LINT")

    def execute(self, dt: float) -> None:
        pt = _pt_ns(self.PT)
        self.ERR = pt < 0
        if pt < 0:
            pt = 0
        if not bool(self.IN):
            self.running = False
            self.elapsed_ns = 0
            self.Q = False
            self.ET = 0.0
            return
        if self.running:
            el = self.elapsed_ns + _dt_ns(dt)
        else:
            self.running = True
            el = 0
        if el >= pt:
            el = pt
        self.elapsed_ns = el
        self.Q = el >= pt
        self.ET = el / 1e9


class TOF(FunctionBlock):
    """Off-delay timer.

    ::

        FUNCTION_BLOCK TOF
        VAR_INPUT
            IN  : BOOL;
            PT  : TIME := 0.0;   (* off delay [s] *)
        END_VAR
        VAR_OUTPUT
            Q   : BOOL;          (* TRUE with IN, stays TRUE for PT after IN falls *)
            ET  : TIME;          (* elapsed since the falling edge [s], 0 .. PT *)
            ERR : BOOL;          (* PT invalid (NaN/negative): treated as 0 *)
        END_VAR
        VAR  M : BOOL;  running : BOOL; elapsed_ns : LINT;  END_VAR

    Behaviour: IN TRUE gives Q TRUE and ET := 0 at once (a retrigger while the off delay
    runs restarts it from scratch at the next falling edge). The scan in which IN falls is
    time 0; each further scan with IN FALSE adds dt; when ET reaches PT, Q goes FALSE and ET
    stays at PT until IN rises again. IN FALSE on the first scan is no falling edge: Q stays
    FALSE.
    """

    # VAR_INPUT
    IN: bool = var_input(False)
    PT: float = var_input(0.0, iec="TIME")
    # VAR_OUTPUT
    Q: bool = var_output(False)
    ET: float = var_output(0.0, iec="TIME")
    ERR: bool = var_output(False)
    # VAR
    M: bool = var_internal(False)
    running: bool = var_internal(False)
    elapsed_ns: int = var_internal(0, iec="LINT")

    def execute(self, dt: float) -> None:
        pt = _pt_ns(self.PT)
        self.ERR = pt < 0
        if pt < 0:
            pt = 0
        if bool(self.IN):
            self.M = True
            self.running = False
            self.elapsed_ns = 0
            self.Q = True
            self.ET = 0.0
            return
        if self.M:  # falling edge: the off delay starts now
            self.M = False
            self.running = True
            el = 0
        elif self.running:
            el = self.elapsed_ns + _dt_ns(dt)
        else:
            self.Q = False
            return
        if el >= pt:
            el = pt
            self.running = False
        self.elapsed_ns = el
        self.Q = self.running
        self.ET = el / 1e9


class TP(FunctionBlock):
    """Pulse timer (not retriggerable).

    ::

        FUNCTION_BLOCK TP
        VAR_INPUT
            IN  : BOOL;          (* rising edge starts a pulse *)
            PT  : TIME := 0.0;   (* pulse length [s] *)
        END_VAR
        VAR_OUTPUT
            Q   : BOOL;          (* TRUE for exactly PT from the rising edge *)
            ET  : TIME;          (* elapsed in the pulse [s], 0 .. PT *)
            ERR : BOOL;          (* PT invalid (NaN/negative): treated as 0 *)
        END_VAR
        VAR  M : BOOL;  running : BOOL; elapsed_ns : LINT;  END_VAR

    Behaviour: the scan with the rising edge of IN is time 0 (Q TRUE, ET = 0); each further
    scan adds dt whatever IN does; Q goes FALSE in the scan where ET reaches PT, so Q is
    TRUE for PT/dt scans, i.e. exactly PT. Edges during a running pulse are ignored (not
    retriggerable); the block is free again in the scan the pulse ends, so an edge in that
    very scan starts a new pulse. After the pulse ET stays at PT while IN is TRUE and
    returns to 0 when IN is FALSE. PT = 0 gives no pulse.
    """

    # VAR_INPUT
    IN: bool = var_input(False)
    PT: float = var_input(0.0, iec="TIME")
    # VAR_OUTPUT
    Q: bool = var_output(False)
    ET: float = var_output(0.0, iec="TIME")
    ERR: bool = var_output(False)
    # VAR
    M: bool = var_internal(False)
    running: bool = var_internal(False)
    elapsed_ns: int = var_internal(0, iec="LINT")

    def execute(self, dt: float) -> None:
        pt = _pt_ns(self.PT)
        self.ERR = pt < 0
        if pt < 0:
            pt = 0
        inp = bool(self.IN)
        rising = inp and not self.M
        self.M = inp
        el = self.elapsed_ns
        if self.running:
            el += _dt_ns(dt)
            if el >= pt:
                el = pt
                self.running = False
        if rising and not self.running:
            el = 0
            self.running = pt > 0
        if not self.running and not inp:
            el = 0
        self.elapsed_ns = el
        self.Q = self.running
        self.ET = el / 1e9


# --- edge detection ---------------------------------------------------------------------


class R_TRIG(FunctionBlock):  # noqa: N801 - IEC name
    """Rising-edge detector.

    ::

        FUNCTION_BLOCK R_TRIG
        VAR_INPUT   CLK : BOOL;  END_VAR
        VAR_OUTPUT  Q   : BOOL;  END_VAR    (* TRUE for one scan on FALSE -> TRUE *)
        VAR RETAIN  M   : BOOL := FALSE;  END_VAR
        Q := CLK AND NOT M;  M := CLK;

    First scan: CLK TRUE counts as a rising edge (M starts FALSE).
    """

    # VAR_INPUT
    CLK: bool = var_input(False)
    # VAR_OUTPUT
    Q: bool = var_output(False)
    # VAR
    M: bool = var_internal(False, retain=True)

    def execute(self, dt: float) -> None:
        clk = bool(self.CLK)
        self.Q = clk and not self.M
        self.M = clk


class F_TRIG(FunctionBlock):  # noqa: N801 - IEC name
    """Falling-edge detector.

    ::

        FUNCTION_BLOCK F_TRIG
        VAR_INPUT   CLK : BOOL;  END_VAR
        VAR_OUTPUT  Q   : BOOL;  END_VAR    (* TRUE for one scan on TRUE -> FALSE *)
        VAR RETAIN  M   : BOOL := TRUE;  END_VAR   (* M = NOT CLK of the previous scan *)
        Q := NOT CLK AND NOT M;  M := NOT CLK;

    First scan: M is initialised TRUE as in the standard's declaration, i.e. "CLK was FALSE
    before", so CLK FALSE on the first scan gives Q = FALSE (no falling edge out of nothing).
    """

    # VAR_INPUT
    CLK: bool = var_input(False)
    # VAR_OUTPUT
    Q: bool = var_output(False)
    # VAR
    M: bool = var_internal(True, retain=True)

    def execute(self, dt: float) -> None:
        nclk = not bool(self.CLK)
        self.Q = nclk and not self.M
        self.M = nclk


# --- counters -------------------------------------------------------------------------


class CTU(FunctionBlock):
    """Up counter.

    ::

        FUNCTION_BLOCK CTU
        VAR_INPUT   CU : BOOL R_EDGE;  R : BOOL;  PV : INT;  END_VAR
        VAR_OUTPUT  Q  : BOOL;  CV : INT (* RETAIN *);  ERR : BOOL;  END_VAR
        VAR RETAIN  M_CU : BOOL;  END_VAR
        IF R THEN CV := 0;
        ELSIF CU (rising edge) AND CV < PVmax THEN CV := CV + 1; END_IF;
        Q := CV >= PV;

    The edge memory of CU is updated every scan, also while R is TRUE (an edge during reset
    is consumed, not counted later). CV stops at PVmax = 32767. ERR: PV invalid (NaN).
    """

    # VAR_INPUT
    CU: bool = var_input(False)
    R: bool = var_input(False)
    PV: int = var_input(0)
    # VAR_OUTPUT
    Q: bool = var_output(False)
    CV: int = var_output(0, retain=True)
    ERR: bool = var_output(False)
    # VAR
    M_CU: bool = var_internal(False, retain=True)

    def execute(self, dt: float) -> None:
        pv, ok = _to_int(self.PV)
        self.ERR = not ok
        cu = bool(self.CU)
        edge = cu and not self.M_CU
        self.M_CU = cu
        if bool(self.R):
            self.CV = 0
        elif edge and self.CV < INT_MAX:
            self.CV += 1
        self.Q = self.CV >= pv


class CTD(FunctionBlock):
    """Down counter.

    ::

        FUNCTION_BLOCK CTD
        VAR_INPUT   CD : BOOL R_EDGE;  LD : BOOL;  PV : INT;  END_VAR
        VAR_OUTPUT  Q  : BOOL;  CV : INT (* RETAIN *);  ERR : BOOL;  END_VAR
        VAR RETAIN  M_CD : BOOL;  END_VAR
        IF LD THEN CV := PV;
        ELSIF CD (rising edge) AND CV > PVmin THEN CV := CV - 1; END_IF;
        Q := CV <= 0;

    No reset input (LD loads PV). CV stops at PVmin = -32768. ERR: PV invalid (NaN → 0).
    """

    # VAR_INPUT
    CD: bool = var_input(False)
    LD: bool = var_input(False)
    PV: int = var_input(0)
    # VAR_OUTPUT
    Q: bool = var_output(False)
    CV: int = var_output(0, retain=True)
    ERR: bool = var_output(False)
    # VAR
    M_CD: bool = var_internal(False, retain=True)

    def execute(self, dt: float) -> None:
        pv, ok = _to_int(self.PV)
        self.ERR = not ok
        cd = bool(self.CD)
        edge = cd and not self.M_CD
        self.M_CD = cd
        if bool(self.LD):
            self.CV = pv
        elif edge and self.CV > INT_MIN:
            self.CV -= 1
        self.Q = self.CV <= 0


class CTUD(FunctionBlock):
    """Up-down counter.

    ::

        FUNCTION_BLOCK CTUD
        VAR_INPUT   CU, CD : BOOL R_EDGE;  R, LD : BOOL;  PV : INT;  END_VAR
        VAR_OUTPUT  QU, QD : BOOL;  CV : INT (* RETAIN *);  ERR : BOOL;  END_VAR
        VAR RETAIN  M_CU, M_CD : BOOL;  END_VAR
        IF R THEN CV := 0;
        ELSIF LD THEN CV := PV;
        ELSIF NOT (CU AND CD) THEN
            IF CU AND CV < PVmax THEN CV := CV + 1;
            ELSIF CD AND CV > PVmin THEN CV := CV - 1; END_IF;
        END_IF;
        QU := CV >= PV;  QD := CV <= 0;

    Priority R > LD > count; rising edges of CU and CD in the same scan cancel (no count).
    Edge memories are updated every scan. ERR: PV invalid (NaN → 0).
    """

    # VAR_INPUT
    CU: bool = var_input(False)
    CD: bool = var_input(False)
    R: bool = var_input(False)
    LD: bool = var_input(False)
    PV: int = var_input(0)
    # VAR_OUTPUT
    QU: bool = var_output(False)
    QD: bool = var_output(False)
    CV: int = var_output(0, retain=True)
    ERR: bool = var_output(False)
    # VAR
    M_CU: bool = var_internal(False, retain=True)
    M_CD: bool = var_internal(False, retain=True)

    def execute(self, dt: float) -> None:
        pv, ok = _to_int(self.PV)
        self.ERR = not ok
        cu = bool(self.CU)
        cd = bool(self.CD)
        up = cu and not self.M_CU
        down = cd and not self.M_CD
        self.M_CU = cu
        self.M_CD = cd
        if bool(self.R):
            self.CV = 0
        elif bool(self.LD):
            self.CV = pv
        elif up and not down:
            if self.CV < INT_MAX:
                self.CV += 1
        elif down and not up:
            if self.CV > INT_MIN:
                self.CV -= 1
        self.QU = self.CV >= pv
        self.QD = self.CV <= 0


# --- bistables ------------------------------------------------------------------------


class SR(FunctionBlock):
    """Set-dominant bistable.

    ::

        FUNCTION_BLOCK SR
        VAR_INPUT   S1, R : BOOL;  END_VAR
        VAR_OUTPUT  Q1 : BOOL;  END_VAR
        Q1 := S1 OR (NOT R AND Q1);
    """

    # VAR_INPUT
    S1: bool = var_input(False)
    R: bool = var_input(False)
    # VAR_OUTPUT
    Q1: bool = var_output(False)

    def execute(self, dt: float) -> None:
        self.Q1 = bool(self.S1) or (not bool(self.R) and self.Q1)


class RS(FunctionBlock):
    """Reset-dominant bistable.

    ::

        FUNCTION_BLOCK RS
        VAR_INPUT   S, R1 : BOOL;  END_VAR
        VAR_OUTPUT  Q1 : BOOL;  END_VAR
        Q1 := NOT R1 AND (S OR Q1);
    """

    # VAR_INPUT
    S: bool = var_input(False)
    R1: bool = var_input(False)
    # VAR_OUTPUT
    Q1: bool = var_output(False)

    def execute(self, dt: float) -> None:
        self.Q1 = not bool(self.R1) and (bool(self.S) or self.Q1)


__all__ = ["TON", "TOF", "TP", "R_TRIG", "F_TRIG", "CTU", "CTD", "CTUD", "SR", "RS"]
