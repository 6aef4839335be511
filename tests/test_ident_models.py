"""Exact ZOH discretisation with fractional delay, checked against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim, tf2ss

from identification.models import Model, simulate, zoh_filters


def test_fotd_step_response_closed_form_with_fractional_delay():
    # b0/(s + a0) e^{-Ls}, unit step at t=0: y(t) = (b0/a0)(1 - e^{-a0 (t - L)}) for t > L
    a0, b0, L, h = 0.5, 2.0, 0.37, 0.1
    m = Model((b0,), (1.0, a0), L)
    y = simulate(m, np.ones(60), h)
    t = h * np.arange(60)
    want = np.where(t > L, b0 / a0 * (1 - np.exp(-a0 * (t - L))), 0.0)
    np.testing.assert_allclose(y, want, atol=1e-12)


def test_double_integrator_ramp_is_exact():
    # 1/s^2, unit step delayed by 0.25 s: y = (t - 0.25)^2 / 2
    m = Model((1.0,), (1.0, 0.0, 0.0), 0.25)
    t = 0.1 * np.arange(40)
    y = simulate(m, np.ones(40), 0.1)
    np.testing.assert_allclose(y, np.where(t > 0.25, (t - 0.25) ** 2 / 2, 0.0), atol=1e-12)


@pytest.mark.parametrize("num", [(1.0,), (2.0, 1.0), (-1.5, 0.3)])
def test_soztd_matches_scipy_zoh_when_delay_is_whole_samples(num):
    den = (1.0, 0.7, 0.1)
    h, d = 0.2, 7
    rng = np.random.default_rng(3)
    u = rng.standard_normal(120)
    y = simulate(Model(num, den, d * h), u, h)
    sys_d = cont2discrete(tf2ss(num, den) + (), h, method="zoh")
    _, yd, _ = dlsim(sys_d[:4] + (h,), np.concatenate((np.zeros(d), u[:-d])))
    np.testing.assert_allclose(y, yd[:, 0], atol=1e-10)


def test_filters_split_whole_and_fractional_delay():
    nums, den, d = zoh_filters(np.array([1.0]), 0.35, 0.1)
    assert d == 3
    # the fractional part 0.05: y_{k+1} = e^{-h} y_k + (1 - e^{-0.05}) e^{-0.05} u_{k-d-1}
    #                                   + (1 - e^{-0.05}) u_{k-d}
    np.testing.assert_allclose(den, [1.0, -np.exp(-0.1)])
    g0 = 1 - np.exp(-0.05)
    np.testing.assert_allclose(nums[0], [0.0, g0, np.exp(-0.05) * g0], atol=1e-15)


def test_model_freqresp_static_gain_and_dict():
    m = Model((2.0,), (1.0, 3.0, 4.0), 0.5)
    assert m.static_gain == pytest.approx(0.5)
    w = 2.0
    want = 2.0 / ((1j * w) ** 2 + 3j * w + 4.0) * np.exp(-0.5j * w)
    assert m.freqresp(w) == pytest.approx(want)
    assert Model((1.0,), (1.0, 0.0)).static_gain == float("inf")
    assert m.as_dict() == {"num": [2.0], "den": [1.0, 3.0, 4.0], "delay": 0.5}


@pytest.mark.parametrize(("num", "den", "delay", "h"), [
    ((0.3, 0.1), (1.0, 0.7, 0.1), 0.83, 0.1),          # SOZTD, fractional delay
    ((2.0,), (1.0, 0.5), 0.37, 0.1),                   # FOTD
    ((1.0,), (1.0, 0.4, 0.0), 1.234, 0.05),            # integrating SOTD
    ((-1.5, 0.3), (1.0, 0.2, 2.0), 0.0, 0.2),          # RHP zero, resonant, no delay
    ((1.0,), (40000.0, 400.0, 1.0), 1.0 + 1 / 3, 1.0),  # batch model 41, fractional delay
])
def test_simulate_agrees_with_plant_sim_lti(num, den, delay, h):
    # two independent exact ZOH discretisations (plant_sim's is tested on its own)
    lti = pytest.importorskip("plant_sim.lti")
    u = np.random.default_rng(1).standard_normal(400)
    want = lti.LTIProcess(num, den, delay, h).simulate(u)
    got = simulate(Model(num, den, delay), u, h)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * np.max(np.abs(want)))
