"""The ST blocks (function_blocks/st/sources/*.st, compiled) equal the Python blocks scan by
scan: same inputs, same outputs, bit for bit (NaN where the Python block gives NaN)."""

from __future__ import annotations

import math
import random

import pytest

from function_blocks.chirp import Chirp
from function_blocks.lowpass import LowPass
from function_blocks.pid import PID
from function_blocks.relay import Relay
from function_blocks.st import library
from function_blocks.variance import VarianceEstimator

NAN, INF = math.nan, math.inf


@pytest.fixture(scope="module")
def st():
    return library()


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    if isinstance(a, str) and isinstance(b, str):  # a StrEnum mode equals its text
        return a == b
    return a == b and type(a) is type(b) or (
        isinstance(a, (int, float)) and isinstance(b, (int, float))
        and not isinstance(a, bool) and not isinstance(b, bool) and a == b)


def assert_same(py, stb, names, k):
    for n in names:
        a, b = getattr(py, n), getattr(stb, n)
        assert same(a, b), f"scan {k}: {n}: Python {a!r} != ST {b!r}"


def noisy(rng, k, bad=0.03):
    r = rng.random()
    if r < bad:
        return rng.choice([NAN, INF, -INF])
    return 0.3 * math.sin(0.01 * k) + rng.gauss(0.0, 0.05)


def test_lowpass_equals_python(st):
    rng = random.Random(1)
    py, sb = LowPass(), st["LowPass"]()
    for k in range(3000):
        ins = {"y": noisy(rng, k)}
        if k % 500 == 250:
            ins["reset"] = True
        elif k % 500 == 251:
            ins["reset"] = False
        if k == 1000:
            ins["sigma"] = 0.0
        if k == 1500:
            ins["sigma"] = NAN
            ins["x"] = NAN
        if k == 2000:
            ins["x"] = 5.0
        py(0.1, **ins)
        sb(0.1, **ins)
        assert_same(py, sb, ("yf", "c", "skipped"), k)


def test_variance_equals_python(st):
    rng = random.Random(2)
    py, sb = VarianceEstimator(), st["VarianceEstimator"]()
    names = ("sigma", "drift", "drift_ls", "drift_se", "mean", "t_mean", "n", "skipped",
             "ready")
    for k in range(3000):
        dt = 0.1 if k % 7 else 0.05 + 0.1 * rng.random()
        ins = {"y": 0.002 * k + noisy(rng, k), "n_ready": 50}
        ins["reset"] = k % 1000 == 700
        py(dt, **ins)
        sb(dt, **ins)
        assert_same(py, sb, names, k)


def plant_step(x, u, a=0.95):
    return a * x + (1 - a) * u


@pytest.mark.parametrize("direction,ramp", [("direct", 5.0), ("reverse", 0.0),
                                            ("direct", NAN)])
def test_relay_equals_python(st, direction, ramp):
    rng = random.Random(3)
    py, sb = Relay(), st["Relay"]()
    ins = dict(y0=0.0, drift=0.001, hysteresis=0.05, u0=0.5, amplitude=1.0, gamma=2.0,
               direction=direction, n_switches=9, ramp_time=ramp)
    x = 0.0
    gain = -1.0 if direction == "reverse" else 1.0
    for k in range(4000):
        y = x + rng.gauss(0.0, 0.005) if rng.random() > 0.02 else NAN
        reset = k == 2500
        if reset:
            assert py.switches >= 10  # the scenario exercises many switches
        py(0.1, y=y, reset=reset, **ins)
        sb(0.1, y=y, reset=reset, **ins)
        assert_same(py, sb, ("u", "level", "ramping", "amp_eff", "relay_high", "relay_low",
                             "switches", "t_period", "deviation", "t", "done"), k)
        stored = min(sb.switches, 64)  # RELAY_MAX_SWITCHES: later times are not stored
        assert sb.switch_times[:stored] == py.switch_times[:stored]
        assert sb.times_full == (py.switches > 64)
        x = plant_step(x, gain * (py.u - 0.5), 0.99)


def test_chirp_equals_python(st):
    py, sb = Chirp(), st["Chirp"]()
    cases = [dict(t_period=3.0, chirp_length=2.0, sign=-1.0, amplitude=0.7, u0=0.2),
             dict(t_period=NAN, chirp_length=2.0), dict(t_period=4.0, chirp_length=0.0),
             dict(t_period=INF), dict(t_period=1.3, chirp_length=4.0)]
    k = 0
    for ins in cases:
        for j in range(200):
            py(0.05, reset=j == 0, **ins)
            sb(0.05, reset=j == 0, **ins)
            assert_same(py, sb, ("u", "t", "f", "phi", "f_end", "duration", "done"), k)
            k += 1


PID_OUT = ("u", "mode", "e", "p", "i", "d", "saturated", "param_error", "param_reason",
           "input_error", "input_reason", "u_man", "u_track")


def pid_script():
    """(scan, inputs) events: mode changes, limits, parameter changes, bad inputs."""
    return {
        0: dict(K=2.0, Ti=4.0, Td=0.5, N=8.0, u_min=-5.0, u_max=5.0, r=1.0),
        150: dict(r=3.0),                                  # setpoint step (saturates)
        300: dict(K=3.0, Ti=2.0),                          # bumpless parameter change
        400: dict(mode_req="MANUAL"),
        420: dict(u_man=1.5),
        500: dict(mode_req="AUTO"),                        # bumpless back
        600: dict(rate_limit=2.0),
        650: dict(r=-2.0),
        700: dict(K=-1.0),                                 # rejected as a whole
        750: dict(K=1.0, Ti=INF, b=0.5, c=0.5),            # no I action
        800: dict(y=NAN),                                  # bad input: hold
        805: dict(sensor_fault=True, fault_action="safe", u_safe=0.25),
        815: dict(sensor_fault=False),
        820: dict(mode_req="TRACKING", u_track=-0.5),
        860: dict(mode_req="TUNING", u_track=4.0),
        900: dict(mode_req="bogus"),                       # unknown mode: kept, param_error
        910: dict(mode_req="AUTO", Ti=3.0, Tt=INF, reverse=True),
        1000: dict(reverse=False, u_min=NAN),              # invalid limits
        1010: dict(u_min=-1.0, u_max=1.0, Tt=0.0, rate_limit=INF),
        1100: dict(fault_action="panic"),
        1110: dict(fault_action="hold", Td=0.0),
        1200: dict(mode_req="MANUAL", u_man=NAN),
        1250: dict(u_man=0.3, u_min=-INF, u_max=INF),
        1300: dict(mode_req="AUTO"),
    }


def test_pid_equals_python_through_modes_limits_and_parameters(st):
    py, sb = PID(), st["PID"]()
    script = pid_script()
    rng = random.Random(4)
    x = 0.0
    for k in range(1500):
        ins = dict(script.get(k, {}))
        ins.setdefault("y", x + rng.gauss(0.0, 0.01))
        if k in (950, 951):
            dt = 0.0 if k == 950 else NAN
        else:
            dt = 0.05
        py(dt, **ins)
        sb(dt, **ins)
        assert_same(py, sb, PID_OUT, k)
        x = plant_step(x, py.u, 0.98)


def test_pid_set_params_is_bumpless_in_both(st):
    py, sb = PID(K=1.0, Ti=5.0), st["PID"](K=1.0, Ti=5.0)
    for k in range(300):
        if k == 100:
            py.set_params(K=4.0, Td=1.0)
            sb.K, sb.Td = 4.0, 1.0
        py(0.1, r=1.0, y=0.2)
        sb(0.1, r=1.0, y=0.2)
        assert_same(py, sb, PID_OUT, k)
