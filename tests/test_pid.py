"""PID block: hand-computed outputs, bumpless transfer, anti-windup, bad input."""

from __future__ import annotations

import math

import pytest

from function_blocks.pid import AUTO, MANUAL, PID, TRACKING, TUNING


def lag_plant(T: float = 2.0, gain: float = 1.0):
    """First-order lag y' = (gain·u − y)/T, exact ZOH step; returns step(u, h) -> y."""
    state = {"y": 0.0}

    def step(u: float, h: float) -> float:
        a = math.exp(-h / T)
        state["y"] = a * state["y"] + (1.0 - a) * gain * u
        return state["y"]

    return step


def closed_loop(pid: PID, scans: int, r: float = 1.0, h: float = 0.1, plant=None):
    """Run ``pid`` against a lag plant; return the plant (to go on) and the last y."""
    plant = plant or lag_plant()
    y = 0.0
    for _ in range(scans):
        pid(h, r=r, y=y)
        y = plant(pid.u, h)
    return plant, y


# --- hand-computed outputs -------------------------------------------------------------


def test_p_controller():
    pid = PID(K=2.0, b=0.5)
    assert pid(0.1, r=1.0, y=0.25).u == pytest.approx(2.0 * (0.5 - 0.25))
    assert pid(0.1, r=1.0, y=1.0).u == pytest.approx(-1.0)
    assert pid.i == 0.0 and pid.d == 0.0 and pid.e == pytest.approx(0.0)


def test_pi_controller():
    """K=2, Ti=4, h=0.5: i += K/Ti·h·e_prev = 0.25·e_prev (forward Euler)."""
    pid = PID(K=2.0, Ti=4.0)
    us = [pid(0.5, r=1.0, y=y).u for y in (0.0, 0.5, 0.5)]
    assert us == pytest.approx([2.0, 1.0 + 0.25, 1.0 + 0.25 + 0.125])


def test_pid_controller():
    """K=2, Ti=4, Td=1, N=10, h=0.1, c=0: ad = 1/(1+1) = 0.5, bd = K·N·ad = 10."""
    pid = PID(K=2.0, Ti=4.0, Td=1.0, N=10.0)
    rows = [  # y -> (p, i, d, u)
        (0.0, (2.0, 0.0, 0.0, 2.0)),
        (0.1, (1.8, 0.05, -1.0, 0.85)),
        (0.3, (1.4, 0.095, -2.5, -1.005)),
    ]
    for y, want in rows:
        pid(0.1, r=1.0, y=y)
        assert (pid.p, pid.i, pid.d, pid.u) == pytest.approx(want)


def test_derivative_filter_stable_for_large_dt():
    """Backward difference: d decays monotonically even with h >> Td/N."""
    pid = PID(K=1.0, Td=1.0, N=20.0)
    pid(10.0, r=0.0, y=0.0)
    pid(10.0, y=1.0)  # kick
    ds = [abs(pid(10.0, y=1.0).d) for _ in range(5)]
    assert all(b < a for a, b in zip(ds, ds[1:], strict=False)) and ds[0] < 1.0


def test_reverse_action_flips_the_error_sign():
    direct = PID(K=2.0, Ti=4.0)
    reverse = PID(K=2.0, Ti=4.0, reverse=True)
    for y in (0.0, 0.5, 0.7):
        direct(0.5, r=1.0, y=y)
        reverse(0.5, r=1.0, y=y)
        assert reverse.u == pytest.approx(-direct.u)
        assert reverse.e == pytest.approx(y - 1.0)


def test_no_integral_action_for_ti_zero_or_inf():
    for ti in (0.0, math.inf):
        pid = PID(K=1.0, Ti=ti)
        for _ in range(10):
            pid(0.1, r=1.0, y=0.0)
        assert pid.u == 1.0 and pid.i == 0.0


# --- derivative on measurement ---------------------------------------------------------


def test_setpoint_step_gives_no_derivative_kick_with_c_zero():
    pid = PID(K=1.0, Td=1.0, N=10.0, c=0.0)
    pid(0.1, r=0.0, y=0.0)
    pid(0.1, r=1.0, y=0.0)
    assert pid.d == 0.0 and pid.u == pytest.approx(1.0)
    pid(0.1, y=0.1)  # a measurement change does act
    assert pid.d == pytest.approx(-1.0 * 10.0 * 0.5 * 0.1)  # −K·N·Td/(Td+N·h)·Δy


def test_setpoint_step_kicks_with_c_one():
    pid = PID(K=1.0, Td=1.0, N=10.0, c=1.0)
    pid(0.1, r=0.0, y=0.0)
    pid(0.1, r=1.0, y=0.0)
    assert pid.d == pytest.approx(1.0 * 10.0 * 0.5 * 1.0)  # K·N·Td/(Td+N·h)·Δr


# --- output limits and rate limit --------------------------------------------------------


def test_output_limits_and_saturated_flag():
    pid = PID(K=10.0, u_min=-1.0, u_max=2.0)
    assert pid(0.1, r=1.0, y=0.0).u == 2.0 and pid.saturated
    assert pid(0.1, r=-1.0, y=0.0).u == -1.0 and pid.saturated
    assert pid(0.1, r=0.05, y=0.0).u == pytest.approx(0.5) and not pid.saturated


def test_rate_limit():
    pid = PID(K=1.0, rate_limit=2.0)  # 2 units/s -> 0.2 per 0.1 s scan
    pid(0.1, r=0.0, y=0.0)
    us = [pid(0.1, r=1.0, y=0.0).u for _ in range(7)]
    assert us == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0])
    assert pid.saturated is False
    pid(0.05, r=-1.0)
    assert pid.u == pytest.approx(0.9) and pid.saturated


@pytest.mark.parametrize("rate", [0.0, math.inf])
def test_rate_limit_zero_or_inf_is_none(rate):
    pid = PID(K=1.0, rate_limit=rate)
    pid(0.1, r=0.0, y=0.0)
    assert pid(0.1, r=5.0).u == 5.0


# --- anti-windup -----------------------------------------------------------------------


def integrator_step_response(Tt: float, h: float = 0.05, T: float = 80.0):
    """PI on y' = u − 0.5 (integrating, load 0.5), u in [0, 1], setpoint step 0 → 2."""
    pid = PID(K=1.0, Ti=4.0, Tt=Tt, u_min=0.0, u_max=1.0, mode_req=MANUAL, u_man=0.5)
    y = 0.0
    pid(h, r=0.0, y=y)
    pid(h, r=0.0, y=y, mode_req=AUTO)  # steady state: integrator holds the load
    ys = []
    saturated_time = 0.0
    for _ in range(int(T / h)):
        pid(h, r=2.0, y=y)
        y += h * (pid.u - 0.5)
        ys.append(y)
        saturated_time += h if pid.saturated else 0.0
    overshoot = max(ys) - 2.0
    last_out = max(k for k, v in enumerate(ys) if abs(v - 2.0) > 0.04)
    return overshoot, (last_out + 1) * h, saturated_time, ys[-1]


def test_back_calculation_recovers_faster_with_less_overshoot():
    aw_over, aw_settle, aw_sat, aw_end = integrator_step_response(Tt=0.0)  # default Tt = Ti
    no_over, no_settle, no_sat, no_end = integrator_step_response(Tt=math.inf)  # none
    assert aw_end == pytest.approx(2.0, abs=1e-6) and no_end == pytest.approx(2.0, abs=1e-6)
    assert aw_over < 0.5 * no_over
    assert aw_settle < no_settle
    assert aw_sat < no_sat  # less time stuck at the limit
    fast_over, fast_settle, _, _ = integrator_step_response(Tt=1.0)
    assert fast_over < aw_over and fast_settle < aw_settle


def test_default_tracking_time_rule():
    assert PID(Ti=4.0)(0.1).tt_eff == 4.0
    assert PID(Ti=4.0, Td=1.0)(0.1).tt_eff == 2.0
    assert PID(Ti=4.0, Tt=0.5)(0.1).tt_eff == 0.5
    assert PID(Ti=0.0, Tt=0.5)(0.1).tt_eff == math.inf  # no integrator, no back-calculation


# --- bumpless transfer -------------------------------------------------------------------


def settled_pid(**params) -> tuple[PID, callable, float]:
    pid = PID(K=1.5, Ti=3.0, Td=0.5, N=10.0, b=0.8, **params)
    plant, y = closed_loop(pid, 300)
    return pid, plant, y


@pytest.mark.parametrize("other", [MANUAL, TRACKING, TUNING])
def test_mode_round_trip_is_bumpless_with_constant_inputs(other):
    pid = PID(K=2.0, Ti=5.0, Td=1.0, b=0.7, c=0.3)
    for _ in range(20):
        pid(0.1, r=1.0, y=0.4)
    u0 = pid.u
    pid(0.1, mode_req=other)  # u_man / u_track tracked u: no step
    assert pid.u == u0 and pid.mode == other
    for _ in range(5):
        pid(0.1)
    assert pid.u == u0
    pid(0.1, mode_req=AUTO)
    assert pid.u == u0 and pid.mode == AUTO


def test_switches_between_external_modes_are_bumpless():
    pid = PID(K=2.0, Ti=5.0, mode_req=MANUAL, u_man=0.6)
    pid(0.1, r=1.0, y=0.2)
    for mode in (TUNING, TRACKING, MANUAL, TRACKING, AUTO):
        pid(0.1, mode_req=mode)
        assert pid.u == 0.6 and pid.mode == mode


def test_auto_to_manual_in_closed_loop_holds_then_operator_steps():
    pid, plant, y = settled_pid()
    y = plant(pid.u, 0.1)
    pid(0.1, r=1.0, y=y)
    u0 = pid.u
    assert pid.u_man == u0  # u_man tracks u outside MANUAL
    y = plant(pid.u, 0.1)
    pid(0.1, r=1.0, y=y, mode_req=MANUAL)
    assert pid.u == u0 and pid.mode == MANUAL
    pid(0.1, r=1.0, y=y, u_man=u0 + 0.5)  # a deliberate operator step
    assert pid.u == u0 + 0.5
    assert pid.xi == pytest.approx(pid.u - pid.p - pid.d)  # the integrator tracks


def test_manual_to_auto_bumpless_in_closed_loop():
    pid = PID(K=2.0, Ti=2.0, Td=0.5, mode_req=MANUAL, u_man=0.3)
    plant = lag_plant()
    y = 0.0
    for _ in range(30):
        pid(0.1, r=1.0, y=y)
        y = plant(pid.u, 0.1)
    assert pid.u == 0.3
    pid(0.1, r=1.0, y=y, mode_req=AUTO)
    assert pid.u == 0.3  # exactly continuous at the switch
    e0, d0 = pid.e, pid.d
    y_new = plant(pid.u, 0.1)
    u1 = pid(0.1, r=1.0, y=y_new).u
    # the next scan moves by one integration step, the D filter's decay and what y did in
    # one scan, no more
    dy = abs(y_new - y)
    bound = 2.0 * dy + 2.0 / 2.0 * 0.1 * abs(e0) + pid.bd * dy + (1.0 - pid.ad) * abs(d0)
    assert 0.0 < abs(u1 - 0.3) <= bound + 1e-12


def test_tuning_hand_back_is_bumpless():
    """The autotuner drives u through u_track, then hands back to AUTO (with new params)."""
    pid, plant, y = settled_pid()
    u_start = pid.u
    for k in range(40):  # relay-like experiment around the operating point
        pid(0.1, r=1.0, y=y, mode_req=TUNING, u_track=u_start + (0.2 if k % 10 < 5 else -0.2))
        y = plant(pid.u, 0.1)
    assert pid.mode == TUNING
    last = pid.u
    pid(0.1, r=1.0, y=y, mode_req=AUTO, K=2.5, Ti=2.0, Td=0.3)
    assert pid.u == last and not pid.param_error and pid.k_ == 2.5


PARAM_CHANGES = [
    {"K": 3.0},
    {"Ti": 1.0},
    {"b": 0.2},
    {"c": 1.0},
    {"Td": 2.0},
    {"Td": 0.0},
    {"N": 3.0},
    {"reverse": True},
    {"K": 0.7, "Ti": 9.0, "b": 1.0, "c": 0.5},
]


@pytest.mark.parametrize("change", PARAM_CHANGES)
def test_parameter_change_is_bumpless(change):
    """At the change scan u equals what the old parameters would have given (a twin)."""
    pid, plant, y = settled_pid()
    twin = PID()
    twin.restore(pid.snapshot())
    y = plant(pid.u, 0.1)
    pid(0.1, r=1.2, y=y, **change)  # a setpoint step in the same scan, for good measure
    twin(0.1, r=1.2, y=y)
    assert pid.u == twin.u
    assert not pid.param_error
    for name, value in change.items():
        assert getattr(pid, {"reverse": "rev_"}.get(name, name.lower() + "_")) == value


def test_parameter_change_with_constant_inputs_keeps_u_exactly():
    pid = PID(K=2.0, Ti=5.0, Td=1.0, c=0.5, b=0.5)
    for _ in range(50):
        pid(0.1, r=1.0, y=1.0)  # e = 0: the integral stands still
    u0 = pid.u
    for change in PARAM_CHANGES[:-1]:
        pid(0.1, **change)
        assert pid.u == pytest.approx(u0, abs=1e-12)


def test_set_params_method_is_bumpless_and_checks_names():
    pid, plant, y = settled_pid()
    twin = PID()
    twin.restore(pid.snapshot())
    pid.set_params(K=4.0, b=0.1)
    assert pid(0.1, r=1.0, y=y).u == twin(0.1, r=1.0, y=y).u
    assert pid.k_ == 4.0
    with pytest.raises(TypeError, match="not a parameter"):
        pid.set_params(y=3.0)


# --- bad parameters ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, word",
    [
        ({"K": math.nan}, "K="),
        ({"K": -1.0}, "K="),
        ({"K": math.inf}, "K="),
        ({"Ti": -2.0}, "Ti="),
        ({"Ti": math.nan}, "Ti="),
        ({"Td": math.inf}, "Td="),
        ({"N": 0.0}, "N="),
        ({"b": math.nan}, "b="),
        ({"c": -0.5}, "c="),
        ({"Tt": -1.0}, "Tt="),
        ({"u_min": 2.0, "u_max": 1.0}, "u_min"),
        ({"u_max": math.nan}, "u_max"),
        ({"rate_limit": -1.0}, "rate_limit"),
        ({"fault_action": "explode"}, "fault_action"),
        ({"u_safe": math.inf}, "u_safe"),
        ({"K": "two"}, "type"),
        # both limits of the same non-numeric type pass u_min <= u_max: must still be
        # rejected, not raise in float() inside the scan
        ({"u_min": "low", "u_max": "high"}, "must be numbers"),
        ({"u_min": [0.0], "u_max": [1.0]}, "must be numbers"),
    ],
)
def test_invalid_parameter_keeps_previous_and_flags(bad, word):
    pid, plant, y = settled_pid()
    twin = PID()
    twin.restore(pid.snapshot())
    mixed = {"Ti": 9.0} if "Ti" not in bad else {"N": 7.0}  # a good change with the bad one
    for _ in range(5):
        y = plant(pid.u, 0.1)
        pid(0.1, r=1.0, y=y, **mixed, **bad)  # ... is rejected with it: all or nothing
        twin(0.1, r=1.0, y=y)
        assert pid.u == twin.u
        assert pid.param_error and word in pid.param_reason
    assert (pid.ti_, pid.n_) == (3.0, 10.0)
    good = {name: PID.inputs()[name].initial() for name in bad}
    pid(0.1, r=1.0, y=y, **good)
    assert not pid.param_error and pid.param_reason == ""
    assert (pid.ti_ == 9.0) if "Ti" not in bad else (pid.n_ == 7.0)


def test_unknown_mode_keeps_mode_and_flags():
    pid = PID(K=1.0)
    pid(0.1, r=1.0, y=0.0, mode_req="TURBO")
    assert pid.mode == AUTO and pid.param_error and "mode_req" in pid.param_reason
    assert pid.u == 1.0
    pid(0.1, mode_req=MANUAL, u_man=0.2)
    assert pid.mode == MANUAL and not pid.param_error and pid.u == 0.2


# --- bad inputs --------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None, "x"])
def test_bad_measurement_holds_output_and_recovers_bumplessly(bad):
    pid, plant, y = settled_pid()
    u0 = pid.u
    xi0 = pid.xi
    for _ in range(20):
        pid(0.1, r=1.0, y=bad)
        assert pid.u == u0 and pid.input_error and "not finite" in pid.input_reason
    assert pid.xi == xi0  # integrator frozen
    pid(0.1, r=1.0, y=y - 0.1)  # good again, process moved meanwhile
    assert pid.u == u0 and not pid.input_error
    pid(0.1, r=1.0, y=y - 0.1)
    assert math.isfinite(pid.u) and abs(pid.u - u0) < 0.1


def test_bad_setpoint_holds_output():
    pid, plant, y = settled_pid()
    u0 = pid.u
    pid(0.1, r=math.nan, y=y)
    assert pid.u == u0 and pid.input_error


def test_sensor_fault_hold_and_safe():
    pid, plant, y = settled_pid(u_min=-1.0, u_max=1.5)
    u0 = pid.u
    pid(0.1, r=1.0, y=y, sensor_fault=True)
    assert pid.u == u0 and pid.input_error and pid.input_reason == "sensor_fault"
    pid(0.1, fault_action="safe", u_safe=5.0)
    assert pid.u == 1.5  # u_safe clamped to the limits
    pid(0.1, sensor_fault=False)
    assert pid.u == 1.5 and not pid.input_error  # bumpless from the safe value


def test_bad_manual_value_holds_output():
    pid = PID(mode_req=MANUAL, u_man=0.4)
    pid(0.1)
    pid(0.1, u_man=math.nan)
    assert pid.u == 0.4 and pid.input_error and "u_man" in pid.input_reason


@pytest.mark.parametrize("bad_dt", [math.nan, -0.1, math.inf, None])
def test_bad_dt_counts_as_zero(bad_dt):
    pid = PID(K=1.0, Ti=1.0, Td=1.0, rate_limit=1.0)
    pid(0.1, r=1.0, y=0.0)
    u0, xi0, d0 = pid.u, pid.xi, pid.d
    pid(bad_dt, r=1.0, y=0.5)
    assert pid.xi == xi0 and pid.d == d0 and pid.u == u0  # no time passed: rate limit holds u
    assert not pid.input_error


def test_overflowing_output_is_held_not_unbounded():
    pid = PID(K=1e300)
    pid(0.1, r=1.0, y=0.0)
    u0 = pid.u
    pid(0.1, r=1e300, y=-1e300)
    assert pid.u == u0 and math.isfinite(pid.u) and pid.input_error


def test_random_garbage_never_raises_and_stays_bounded():
    import random

    rng = random.Random(1)
    pid = PID(K=2.0, Ti=1.0, Td=0.5, u_min=-10.0, u_max=10.0)
    junk = [math.nan, math.inf, -math.inf, None, "x", 1e308, -1e308, 0.0, 1.0]
    for _ in range(2000):
        pid(
            rng.choice([0.1, 0.1, math.nan, -1.0, 0.0]),
            r=rng.choice(junk),
            y=rng.choice(junk),
            mode_req=rng.choice([AUTO, MANUAL, TRACKING, TUNING, "bogus"]),
            u_man=rng.choice(junk),
            u_track=rng.choice(junk),
            K=rng.choice([2.0, math.nan, -1.0]),
            sensor_fault=rng.random() < 0.1,
        )
        assert math.isfinite(pid.u) and -10.0 <= pid.u <= 10.0


# --- lifecycle ---------------------------------------------------------------------------


def test_snapshot_restore_continues_identically():
    pid, plant, y = settled_pid()
    twin = PID()
    twin.restore(pid.snapshot())
    for _ in range(20):
        pid(0.1, r=1.0, y=y)
        twin(0.1, r=1.0, y=y)
        assert twin.u == pid.u
        y = plant(pid.u, 0.1)


def test_warm_start_keeps_integrator_and_output():
    pid, plant, y = settled_pid()
    retained = pid.snapshot(retain_only=True)
    assert set(retained) == {"xi", "u", "u_man", "K", "Ti", "Td", "N", "b", "c", "mode_req"}
    fresh = PID(K=1.5, Ti=3.0, Td=0.5, N=10.0, b=0.8)
    fresh.warm_start(retained)
    fresh(0.1, r=1.0, y=y)
    assert fresh.u == pytest.approx(pid.u, abs=0.05)  # restarts near the operating point
    cold = PID(K=1.5, Ti=3.0, Td=0.5, N=10.0, b=0.8)
    cold(0.1, r=1.0, y=y)
    assert abs(cold.u - pid.u) > 0.5  # without RETAIN the integral is lost
