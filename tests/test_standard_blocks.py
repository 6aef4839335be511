"""IEC 61131-3 standard blocks against their timing diagrams (reference.md §5).

Each diagram is a table of scans: the inputs of the scan, then the expected outputs after it.
Times are in seconds; dt = 0.1 s unless a row says otherwise.
"""

from __future__ import annotations

import math

import pytest

from function_blocks.standard import (
    CTD,
    CTU,
    CTUD,
    F_TRIG,
    INT_MAX,
    INT_MIN,
    R_TRIG,
    RS,
    SR,
    TOF,
    TON,
    TP,
)

DT = 0.1


def run(block, rows, dt=DT):
    """Drive ``block`` through ``rows`` of (inputs, expected outputs); report the failing scan."""
    for k, (inputs, expected) in enumerate(rows):
        block(dt, **inputs)
        got = {name: getattr(block, name) for name in expected}
        for name, want in expected.items():
            if isinstance(want, float):
                assert got[name] == pytest.approx(want, abs=1e-12), f"scan {k}: {name} {got}"
            else:
                assert got[name] == want, f"scan {k}: {name}={got[name]!r}, want {want!r}"


T, F = True, False


# --- TON ------------------------------------------------------------------------------


def test_ton_timing_diagram():
    rows = [
        ({"IN": F, "PT": 0.3}, {"Q": F, "ET": 0.0}),
        ({"IN": T}, {"Q": F, "ET": 0.0}),  # rising edge: time 0
        ({"IN": T}, {"Q": F, "ET": 0.1}),
        ({"IN": T}, {"Q": F, "ET": 0.2}),
        ({"IN": T}, {"Q": T, "ET": 0.3}),  # ET reached PT
        ({"IN": T}, {"Q": T, "ET": 0.3}),  # ET stops at PT
        ({"IN": F}, {"Q": F, "ET": 0.0}),  # IN FALSE resets at once
        ({"IN": T}, {"Q": F, "ET": 0.0}),
        ({"IN": T}, {"Q": F, "ET": 0.1}),
        ({"IN": F}, {"Q": F, "ET": 0.0}),  # short pulse: no output
        ({"IN": T}, {"Q": F, "ET": 0.0}),  # restarts from zero
        ({"IN": T}, {"Q": F, "ET": 0.1}),
    ]
    run(TON(), rows)


def test_ton_integer_time_fires_on_the_exact_scan():
    """Ten scans of 0.1 s make exactly 1 s (a float sum would be 0.9999999999999999)."""
    ton = TON(PT=1.0)
    ton(DT, IN=True)
    for _ in range(9):
        ton(DT)
        assert not ton.Q
    ton(DT)
    assert ton.Q and ton.ET == 1.0


def test_ton_pt_lowered_below_et_fires_at_once():
    ton = TON(PT=1.0)
    run(ton, [({"IN": T}, {"Q": F}), ({}, {"ET": 0.1}), ({}, {"ET": 0.2})])
    run(ton, [({"PT": 0.15}, {"Q": T, "ET": 0.15})])


def test_ton_variable_dt():
    ton = TON(PT=0.5)
    ton(0.1, IN=True)
    ton(0.25)
    assert not ton.Q and ton.ET == 0.25
    ton(0.3)
    assert ton.Q and ton.ET == 0.5


# --- TOF ------------------------------------------------------------------------------


def test_tof_timing_diagram_with_retrigger():
    rows = [
        ({"IN": F, "PT": 0.3}, {"Q": F, "ET": 0.0}),  # first scan FALSE: no falling edge
        ({"IN": T}, {"Q": T, "ET": 0.0}),  # Q follows IN up at once
        ({"IN": F}, {"Q": T, "ET": 0.0}),  # falling edge: time 0
        ({"IN": F}, {"Q": T, "ET": 0.1}),
        ({"IN": T}, {"Q": T, "ET": 0.0}),  # retrigger: ET reset, Q stays TRUE
        ({"IN": F}, {"Q": T, "ET": 0.0}),  # new falling edge: full PT again
        ({"IN": F}, {"Q": T, "ET": 0.1}),
        ({"IN": F}, {"Q": T, "ET": 0.2}),
        ({"IN": F}, {"Q": F, "ET": 0.3}),  # PT elapsed
        ({"IN": F}, {"Q": F, "ET": 0.3}),  # ET stays at PT
        ({"IN": T}, {"Q": T, "ET": 0.0}),
    ]
    run(TOF(), rows)


# --- TP -------------------------------------------------------------------------------


def test_tp_timing_diagram_not_retriggerable():
    rows = [
        ({"IN": F, "PT": 0.3}, {"Q": F, "ET": 0.0}),
        ({"IN": T}, {"Q": T, "ET": 0.0}),  # rising edge: pulse starts
        ({"IN": F}, {"Q": T, "ET": 0.1}),  # pulse runs on whatever IN does
        ({"IN": T}, {"Q": T, "ET": 0.2}),  # edge during the pulse: ignored
        ({"IN": T}, {"Q": F, "ET": 0.3}),  # exactly PT = 3 scans of TRUE; ET holds at PT
        ({"IN": T}, {"Q": F, "ET": 0.3}),  # IN still TRUE: no new pulse
        ({"IN": F}, {"Q": F, "ET": 0.0}),  # ET back to 0 with IN FALSE
        ({"IN": T}, {"Q": T, "ET": 0.0}),  # a fresh edge: new pulse
    ]
    run(TP(), rows)


def test_tp_long_input_gives_pulse_of_pt_only():
    tp = TP(PT=0.2)
    qs = [tp(DT, IN=True).Q for _ in range(6)]
    assert qs == [T, T, F, F, F, F]


def test_tp_free_again_in_the_scan_the_pulse_ends():
    tp = TP(PT=0.2)
    run(tp, [({"IN": T}, {"Q": T}), ({"IN": F}, {"Q": T}), ({"IN": T}, {"Q": T, "ET": 0.0})])


# --- edge triggers --------------------------------------------------------------------


def test_r_trig_diagram_and_first_scan_true_is_an_edge():
    rows = [({"CLK": c}, {"Q": q}) for c, q in [(T, T), (T, F), (F, F), (T, T), (F, F)]]
    run(R_TRIG(), rows)


def test_f_trig_first_scan_false_is_not_an_edge():
    """The standard initialises M := TRUE ("CLK was FALSE"): no edge out of nothing."""
    rows = [({"CLK": c}, {"Q": q}) for c, q in [(F, F), (F, F), (T, F), (F, T), (F, F), (T, F)]]
    run(F_TRIG(), rows)


def test_f_trig_first_scan_true_then_false_is_an_edge():
    run(F_TRIG(), [({"CLK": T}, {"Q": F}), ({"CLK": F}, {"Q": T})])


# --- counters -------------------------------------------------------------------------


def test_ctu_diagram():
    rows = [
        ({"CU": F, "PV": 2}, {"CV": 0, "Q": F}),
        ({"CU": T}, {"CV": 1, "Q": F}),
        ({"CU": T}, {"CV": 1, "Q": F}),  # level, not edge: no count
        ({"CU": F}, {"CV": 1}),
        ({"CU": T}, {"CV": 2, "Q": T}),
        ({"CU": F, "R": T}, {"CV": 0, "Q": F}),
        ({"CU": T, "R": T}, {"CV": 0}),  # edge during reset is consumed
        ({"CU": T, "R": F}, {"CV": 0}),  # ... and not counted later
        ({"CU": F}, {"CV": 0}),
        ({"CU": T}, {"CV": 1}),
    ]
    run(CTU(), rows)


def test_ctd_diagram():
    rows = [
        ({"CD": F, "LD": T, "PV": 2}, {"CV": 2, "Q": F}),
        ({"CD": T, "LD": F}, {"CV": 1, "Q": F}),
        ({"CD": F}, {"CV": 1}),
        ({"CD": T}, {"CV": 0, "Q": T}),
        ({"CD": F}, {"CV": 0}),
        ({"CD": T}, {"CV": -1, "Q": T}),  # counts on below zero
        ({"CD": F, "LD": T}, {"CV": 2, "Q": F}),
    ]
    run(CTD(), rows)


def test_ctud_priority_and_simultaneous_edges():
    rows = [
        ({"PV": 2}, {"CV": 0, "QU": F, "QD": T}),
        ({"CU": T}, {"CV": 1, "QU": F, "QD": F}),
        ({"CU": F}, {"CV": 1}),
        ({"CU": T, "CD": T}, {"CV": 1}),  # simultaneous rising edges: no count
        ({"CU": F, "CD": F}, {"CV": 1}),
        ({"CU": T, "CD": T, "LD": T}, {"CV": 2, "QU": T}),  # LD beats counting
        ({"CU": F, "CD": F, "LD": T, "R": T}, {"CV": 0, "QD": T}),  # R beats LD
        ({"R": F, "LD": F, "CU": T}, {"CV": 1}),
        ({"CU": T, "CD": T}, {"CV": 0}),  # only CD has an edge: counts down
        ({"CU": F, "CD": F}, {"CV": 0}),
    ]
    run(CTUD(), rows)


def test_counters_clamp_at_int_limits():
    ctu = CTU(PV=5)
    ctu.CV = INT_MAX
    ctu(CU=True)
    assert ctu.CV == INT_MAX
    ctd = CTD()
    ctd.CV = INT_MIN
    ctd(CD=True)
    assert ctd.CV == INT_MIN
    ctud = CTUD(PV=1e9)  # PV clamped to INT_MAX
    ctud.CV = INT_MAX
    ctud(CU=True)
    assert ctud.CV == INT_MAX and ctud.QU and not ctud.ERR
    ctud(LD=True, PV=-1e9)
    assert ctud.CV == INT_MIN


# --- bistables ------------------------------------------------------------------------


def test_sr_set_dominant():
    rows = [
        ({"S1": T, "R": T}, {"Q1": T}),  # both: set wins
        ({"S1": F, "R": F}, {"Q1": T}),  # holds
        ({"S1": F, "R": T}, {"Q1": F}),
        ({"S1": F, "R": F}, {"Q1": F}),
        ({"S1": T, "R": F}, {"Q1": T}),
    ]
    run(SR(), rows)


def test_rs_reset_dominant():
    rows = [
        ({"S": T, "R1": T}, {"Q1": F}),  # both: reset wins
        ({"S": T, "R1": F}, {"Q1": T}),
        ({"S": F, "R1": F}, {"Q1": T}),  # holds
        ({"S": T, "R1": T}, {"Q1": F}),
    ]
    run(RS(), rows)


# --- lifecycle: snapshot / restore / warm start ---------------------------------------


def test_timer_snapshot_restore_continues_exactly():
    ton = TON(PT=0.5)
    for _ in range(3):
        ton(DT, IN=True)
    state = ton.snapshot()
    twin = TON()
    twin.restore(state)
    for _ in range(3):
        ton(DT)
        twin(DT)
        assert (twin.Q, twin.ET) == (ton.Q, ton.ET)
    assert twin.Q


def test_timer_warm_start_restarts_the_timer():
    """Timer state is not RETAIN: after a warm restart the delay runs from scratch."""
    ton = TON(PT=0.2)
    for _ in range(3):
        ton(DT, IN=True)
    assert ton.Q
    retained = ton.snapshot(retain_only=True)
    assert retained == {}
    ton.warm_start(retained)
    assert ton.PT == 0.2  # constructor values are initial values
    run(ton, [({"IN": T}, {"Q": F, "ET": 0.0}), ({}, {"Q": F}), ({}, {"Q": T})])


def test_counter_warm_start_keeps_cv_retain():
    ctu = CTU(PV=3)
    for cu in (T, F, T, F):
        ctu(CU=cu)
    assert ctu.CV == 2
    retained = ctu.snapshot(retain_only=True)
    assert retained == {"CV": 2, "M_CU": False}
    fresh = CTU(PV=3)
    fresh.warm_start(retained)
    run(fresh, [({"CU": T}, {"CV": 3, "Q": T})])
    # cold start forgets CV
    fresh.cold_start()
    assert fresh.CV == 0


def test_counter_retained_edge_memory_prevents_a_count_after_restart():
    ctu = CTU()
    ctu(CU=True)
    retained = ctu.snapshot(retain_only=True)
    ctu.warm_start(retained)
    ctu(CU=True)  # CU stayed TRUE across the restart: not a new edge
    assert ctu.CV == 1


# --- bad input: NaN, inf, junk --------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, -1.0, -math.inf, "junk", None])
def test_invalid_pt_is_zero_and_flags_err(bad):
    ton = TON()
    ton(DT, IN=True, PT=bad)
    assert ton.ERR and ton.Q and ton.ET == 0.0  # PT = 0: IN passes straight through
    ton(DT, IN=False)
    assert not ton.Q
    tof = TOF(PT=bad)
    run(tof, [({"IN": T}, {"Q": T, "ERR": T}), ({"IN": F}, {"Q": F, "ET": 0.0})])
    tp = TP(PT=bad)
    run(tp, [({"IN": T}, {"Q": F, "ERR": T})])  # pulse of zero length
    ton(DT, IN=True, PT=0.1)
    assert not ton.ERR


def test_infinite_pt_never_elapses():
    ton, tof, tp = TON(PT=math.inf), TOF(PT=math.inf), TP(PT=math.inf)
    tof(DT, IN=True)
    for _ in range(50):
        ton(1e6, IN=True)
        tof(1e6, IN=False)
        tp(1e6, IN=True)
    assert not ton.Q and tof.Q and tp.Q
    assert not (ton.ERR or tof.ERR or tp.ERR)


@pytest.mark.parametrize("bad_dt", [math.nan, -0.1, math.inf, -math.inf, None, "x"])
def test_invalid_dt_counts_as_zero(bad_dt):
    ton = TON(PT=0.2)
    ton(DT, IN=True)
    ton(DT)
    for _ in range(5):
        ton(bad_dt)
    assert not ton.Q and ton.ET == pytest.approx(0.1)
    ton(DT)
    assert ton.Q
    tp = TP(PT=0.2)
    tp(DT, IN=True)
    tp(bad_dt)
    assert tp.Q and tp.ET == 0.0


def test_huge_dt_saturates_instead_of_overflowing():
    ton = TON(PT=1.0)
    ton(DT, IN=True)
    ton(1e300)
    assert ton.Q and ton.ET == 1.0


def test_non_bool_inputs_are_coerced():
    r = R_TRIG()
    assert r(CLK=0.0).Q is False
    assert r(CLK=2.5).Q is True
    assert r(CLK="yes").Q is False  # still TRUE: no edge
    assert r(CLK=0).Q is False
    assert r(CLK=math.nan).Q is True  # REAL_TO_BOOL: NaN is non-zero, so TRUE
    sr = SR()
    assert sr(S1=1, R=0).Q1 is True
    ton = TON(PT=0.0)
    assert ton(DT, IN=1).Q is True


@pytest.mark.parametrize("bad_pv", [math.nan, "junk", None])
def test_invalid_pv_is_zero_and_flags_err(bad_pv):
    ctu = CTU(PV=bad_pv)
    ctu(CU=True)
    assert ctu.ERR and ctu.CV == 1 and ctu.Q  # PV = 0
    ctd = CTD()
    ctd(LD=True, PV=bad_pv)
    assert ctd.ERR and ctd.CV == 0 and ctd.Q
    ctud = CTUD(PV=bad_pv)
    ctud()
    assert ctud.ERR and ctud.QU and ctud.QD
    ctu(PV=2)
    assert not ctu.ERR


def test_real_pv_rounds_like_real_to_int():
    ctd = CTD()
    ctd(LD=True, PV=2.6)
    assert ctd.CV == 3 and not ctd.ERR
