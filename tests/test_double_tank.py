"""DoubleTank: Torricelli balance, draining closed form, linearisation, saturation, overflow."""

import math

import numpy as np
import pytest

from plant_sim import DoubleTank, LTIProcess


def simulate(tank: DoubleTank, u: float, seconds: float, load: float = 0.0) -> np.ndarray:
    n = round(seconds / tank.h)
    return np.array([tank.step(u, load) for _ in range(n)])   # rows: (upper, lower)


def test_defaults_in_si():
    t = DoubleTank()
    assert t.area == pytest.approx(math.pi * 0.022225 ** 2)
    assert t.a1 == pytest.approx(math.pi * 0.00238125 ** 2)
    assert (t.pump_gain, t.v_max, t.height, t.g) == (3.3e-6, 22.0, 0.30, 9.81)
    assert t.substeps == 2


def test_steady_state_is_the_torricelli_balance():
    t = DoubleTank(h=0.5, outlet_diameter_lower=0.004)
    u = 8.0
    lv = t.steady_state(u)
    q = t.pump_gain * u
    assert t.a1 * math.sqrt(2 * t.g * lv.upper) == pytest.approx(q, rel=1e-12)
    assert t.a2 * math.sqrt(2 * t.g * lv.lower) == pytest.approx(q, rel=1e-12)
    # the nonlinear simulation converges to it from empty tanks
    t.set_levels(0.0, 0.0)
    simulate(t, u, 600.0)
    assert t.levels.upper == pytest.approx(lv.upper, rel=1e-6)
    assert t.levels.lower == pytest.approx(lv.lower, rel=1e-6)
    # and stays there exactly enough when started there
    t.reset(u)
    simulate(t, u, 50.0)
    assert t.levels.lower == pytest.approx(lv.lower, rel=1e-9)


def test_load_flow_into_lower_tank():
    t = DoubleTank(h=0.5)
    u, q_load = 6.0, 5e-6
    lv = t.steady_state(u, q_load)
    assert t.a2 * math.sqrt(2 * t.g * lv.lower) == pytest.approx(t.pump_gain * u + q_load)
    t.reset(u)
    simulate(t, u, 600.0, load=q_load)
    assert t.levels.lower == pytest.approx(lv.lower, rel=1e-6)
    assert t.levels.lower > t.steady_state(u).lower
    # an outflow larger than the supply empties the lower tank, never below zero
    assert t.steady_state(u, -1e-4).lower == 0.0
    rows = simulate(t, u, 300.0, load=-1e-4)
    assert rows[:, 1].min() >= 0.0 and rows[-1, 1] == 0.0


def test_upper_tank_draining_closed_form():
    # u = 0: sqrt(h1(t)) = sqrt(h0) - (a1/A) sqrt(g/2) t until empty
    t = DoubleTank(h=0.1)
    h0 = 0.2
    t.set_levels(h0, 0.1)
    c = t.a1 / t.area * math.sqrt(t.g / 2)
    t_empty = math.sqrt(h0) / c
    n = int(0.9 * t_empty / t.h)
    rows = simulate(t, 0.0, n * t.h)
    times = t.h * np.arange(1, n + 1)
    np.testing.assert_allclose(rows[:, 0], (math.sqrt(h0) - c * times) ** 2, atol=1e-7)
    simulate(t, 0.0, 200.0)
    assert t.levels == (0.0, 0.0)          # drains completely, clamped at zero


@pytest.mark.parametrize("output", ["level_upper", "level_lower"])
def test_linearisation_matches_small_step(output):
    tank = DoubleTank(h=0.2)
    u0 = tank.voltage_for_level(0.15)
    num, den, delay = tank.linearise(u0)[output]
    col = 0 if output == "level_upper" else 1
    errs = []
    for du in (0.1, 0.2):
        tank.reset(u0)
        y0 = tank.levels[col]
        dev = simulate(tank, u0 + du, 150.0)[:, col] - y0
        lin = LTIProcess(num, den, delay, h=0.2)
        ylin = np.array([lin.step(du) for _ in range(len(dev))])
        errs.append(np.max(np.abs(dev - ylin)) / np.max(np.abs(ylin)))
    assert errs[0] < 0.01                     # within 1 % for a 1 % step in u
    assert errs[1] / errs[0] == pytest.approx(2.0, rel=0.1)   # second-order error: ∝ du


def test_linearisation_analytic_values():
    tank = DoubleTank()
    u0 = tank.voltage_for_level(0.15)
    lv = tank.steady_state(u0)
    assert lv.lower == pytest.approx(0.15) and lv.upper == pytest.approx(0.15)
    (nu, du, _), (nl, dl, _) = (tank.linearise(u0)["level_upper"],
                                tank.linearise(u0)["level_lower"])
    T = tank.area / tank.a1 * math.sqrt(2 * 0.15 / tank.g)    # A/a·sqrt(2h/g)
    assert du == (1.0, pytest.approx(1 / T))
    assert nu[0] / du[1] == pytest.approx(tank.pump_gain * 2 * 0.15 / (tank.pump_gain * u0))
    assert dl == pytest.approx((1.0, 2 / T, 1 / T ** 2))
    assert nl[0] / dl[2] == pytest.approx(2 * 0.15 / u0)     # dh2/dV = 2·h2/V (h ∝ V²)
    assert 10.0 < T < 30.0                   # tens of seconds, like the lab tank
    with pytest.raises(ValueError):
        tank.linearise(0.0)
    with pytest.raises(ValueError):
        tank.linearise(21.0)                 # upper tank at the rim: not interior


def test_pump_saturation():
    t = DoubleTank()
    assert t.pump_flow(-3.0) == 0.0
    assert t.pump_flow(30.0) == t.pump_flow(22.0) == 22.0 * 3.3e-6
    a, b = DoubleTank(h=0.5), DoubleTank(h=0.5)
    a.reset(5.0)
    b.reset(5.0)
    assert np.array_equal(simulate(a, 40.0, 20.0), simulate(b, 22.0, 20.0))


def test_overflow_levels_limited_and_water_lost():
    t = DoubleTank(h=0.5, outlet_diameter_lower=0.006)   # larger lower outlet
    t.reset(5.0)
    rows = simulate(t, 22.0, 400.0)
    assert rows.max() <= t.height
    assert t.levels.upper == t.height                    # upper tank overflowing
    # lower tank gets only the outflow at the rim, not the pump flow
    q_rim = t.a1 * math.sqrt(2 * t.g * t.height)
    assert t.a2 * math.sqrt(2 * t.g * t.levels.lower) == pytest.approx(q_rim, rel=1e-6)
    assert t.steady_state(22.0) == (t.height, pytest.approx(t.levels.lower, rel=1e-6))


def test_bad_input_and_parameters():
    t = DoubleTank()
    t.reset(8.0)
    before = t.levels
    for bad in (float("nan"), math.inf, None):
        with pytest.raises(ValueError, match="finite"):
            t.step(bad)
    with pytest.raises(ValueError):
        t.step(8.0, load=float("nan"))
    assert t.levels == before
    with pytest.raises(ValueError, match="height"):
        DoubleTank(height=-1)
    with pytest.raises(ValueError, match="substeps"):
        DoubleTank(substeps=0)
    with pytest.raises(ValueError, match="operating_level"):
        t.voltage_for_level(0.0)
    with pytest.raises(ValueError, match="v_max"):
        DoubleTank(v_max=5.0).voltage_for_level(0.2)


def test_reproducible():
    a, b = DoubleTank(h=0.3), DoubleTank(h=0.3)
    u = np.random.default_rng(2).uniform(0, 15, size=300)
    a.reset(7.0)
    b.reset(7.0)
    assert [a.step(v) for v in u] == [b.step(v) for v in u]
