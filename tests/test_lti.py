"""LTIProcess: exact ZOH with fractional delay against closed-form responses."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from plant_sim import LTIProcess


def step_response(p: LTIProcess, n: int, u: float = 1.0) -> np.ndarray:
    return np.array([p.step(u) for _ in range(n)])


def test_fotd_step_against_closed_form():
    K, T, L, h = 2.0, 3.0, 0.7, 0.1  # L/h = 7 exactly in decimal, not in binary
    p = LTIProcess([K], [T, 1.0], delay=L, h=h)
    y = step_response(p, 100)
    t = h * np.arange(1, 101)
    expected = np.where(t > L, K * (1 - np.exp(-(t - L) / T)), 0.0)
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-13)
    assert p.static_gain == pytest.approx(K)


def test_fractional_delay_samples_around_the_delay():
    # L = 0.25 = 2h + 0.05: nothing through t = 0.2, at 0.3 exactly 0.05 s of response
    T = 1.5
    p = LTIProcess([1.0], [T, 1.0], delay=0.25, h=0.1)
    assert (p.delay_steps, p.delay_frac) == (2, pytest.approx(0.05))
    y = step_response(p, 5)
    assert y[0] == 0.0 and y[1] == 0.0  # t = 0.1, 0.2
    assert y[2] == pytest.approx(1 - math.exp(-0.05 / T), abs=1e-15)  # t = 0.3
    assert y[3] == pytest.approx(1 - math.exp(-0.15 / T), abs=1e-15)  # t = 0.4


def test_fractional_delay_pulse_response():
    # one-sample pulse: the response starts at L, rises for h, then decays
    T, L, h = 0.8, 0.33, 0.1
    p = LTIProcess([1.0], [T, 1.0], delay=L, h=h)
    y = np.array([p.step(1.0 if k == 0 else 0.0) for k in range(30)])
    t = h * np.arange(1, 31)
    rise = 1 - np.exp(-np.clip(t - L, 0, h) / T)
    expected = np.where(t <= L, 0.0, np.where(t < L + h, rise,
                        (1 - math.exp(-h / T)) * np.exp(-(t - L - h) / T)))
    np.testing.assert_allclose(y, expected, atol=1e-14)


def test_sotd_double_pole_closed_form():
    K, T, L, h = 1.5, 2.0, 1.23, 0.05
    p = LTIProcess([K], [T * T, 2 * T, 1.0], delay=L, h=h)
    y = step_response(p, 400)
    t = h * np.arange(1, 401)
    s = np.clip(t - L, 0, None)
    expected = K * (1 - (1 + s / T) * np.exp(-s / T))
    np.testing.assert_allclose(y, expected, atol=1e-12)


def test_integrator_ramp_and_p6():
    p = LTIProcess([1.0], [1.0, 0.0], delay=0.35, h=0.1)
    assert p.integrating and p.static_gain == math.inf
    y = step_response(p, 20)
    t = 0.1 * np.arange(1, 21)
    np.testing.assert_allclose(y, np.clip(t - 0.35, 0, None), atol=1e-13)
    # e^{-sL}/(s(1+sT)): (t-L) - T(1 - e^{-(t-L)/T})
    T, L = 0.7, 0.3
    q = LTIProcess([1.0], [T, 1.0, 0.0], delay=L, h=0.02)
    y = step_response(q, 200)
    t = 0.02 * np.arange(1, 201)
    s = np.clip(t - L, 0, None)
    np.testing.assert_allclose(y, s - T * (1 - np.exp(-s / T)), atol=1e-12)


def test_biproper_direct_term():
    # (s+2)/(s+1) = 1 + 1/(s+1): step response 2 - e^{-t}, delayed by 0.25
    p = LTIProcess([1.0, 2.0], [1.0, 1.0], delay=0.25, h=0.1)
    assert p.D == 1.0
    y = step_response(p, 30)
    t = 0.1 * np.arange(1, 31)
    s = t - 0.25
    np.testing.assert_allclose(y, np.where(s > 0, 2 - np.exp(-np.clip(s, 0, None)), 0.0),
                               atol=1e-13)
    assert p.static_gain == 2.0


def test_pure_gain_with_delay():
    p = LTIProcess([3.0], [1.0], delay=0.2, h=0.1)
    y = [p.step(float(k)) for k in range(6)]
    assert y == [0.0, 0.0, 0.0, 3.0, 6.0, 9.0]


@pytest.mark.parametrize("num,den,delay,h", [
    ([1.0], [10.0, 1.0], 1.25, 0.1),
    ([1.0], np.poly([-1.0] * 8), 0.0, 0.1),                   # P4 n = 8
    ([1.0], np.polymul(np.polymul([1, 1], [0.1, 1]), np.polymul([0.01, 1], [0.001, 1])), 0, 1e-3),
    ([-0.5, 1.0], [1.0, 3.0, 3.0, 1.0], 0.0, 0.05),           # P8
    ([1.0, 2.0], [1.0, 1.0], 0.37, 0.1),                      # biproper
    ([1.0], [0.7, 1.0, 0.0], 0.3, 0.02),                      # integrating
    ([1.0], [40000.0, 400.0, 1.0], 1.0, 0.5),                 # model 41
    ([3.0], [1.0], 0.25, 0.1),                                # pure gain with delay
    ([1.0], [1.0, 0.0, 1.0], 0.0, 0.1),                       # undamped oscillator
])
def test_simulate_equals_step_loop(num, den, delay, h):
    rng = np.random.default_rng(1)
    u = rng.normal(size=700)
    p = LTIProcess(num, den, delay, h)
    p.reset(0.3)
    for v in u[:17]:                     # a non-trivial starting state
        p.step(v)
    state = p.get_state()
    y_sim = p.simulate(u)
    assert p.get_state() == state        # simulate does not touch the state
    y_loop = np.array([p.output] + [p.step(v) for v in u[:-1]])
    scale = max(1.0, float(np.max(np.abs(y_loop))))
    np.testing.assert_allclose(y_sim, y_loop, rtol=0, atol=1e-12 * scale)


def test_freqresp_closed_form():
    K, T, L = 2.0, 3.0, 0.7
    p = LTIProcess([K], [T, 1.0], delay=L, h=0.1)
    w = np.array([0.01, 0.3, 1.0, 10.0])
    np.testing.assert_allclose(p.freqresp(w), K / (1 + 1j * w * T) * np.exp(-1j * w * L),
                               rtol=1e-14)
    assert isinstance(p.freqresp(1.0), complex)


def test_ultimate_fotd_and_model_41():
    T, L = 3.0, 0.7
    p = LTIProcess([1.0], [T, 1.0], delay=L, h=0.1)
    ku, wu = p.ultimate()
    w_ref = brentq(lambda w: math.atan(w * T) + w * L - math.pi, 1e-6, math.pi / L)
    assert wu == pytest.approx(w_ref, rel=1e-12)
    assert ku == pytest.approx(math.sqrt(1 + (w_ref * T) ** 2), rel=1e-12)
    m41 = LTIProcess([1.0], [40000.0, 400.0, 1.0], delay=1.0, h=0.5)
    ku, wu = m41.ultimate()
    assert 2 * math.atan(200 * wu) + wu == pytest.approx(math.pi, abs=1e-12)
    assert ku == pytest.approx(1 + (200 * wu) ** 2, rel=1e-12)
    # integrator e^{-s}/s: phase -pi/2 - w  ->  w_u = pi/2, K_u = pi/2
    ku, wu = LTIProcess([1.0], [1.0, 0.0], delay=1.0).ultimate()
    assert (ku, wu) == (pytest.approx(math.pi / 2), pytest.approx(math.pi / 2))
    # (s+1)^-3: K_u = 8, w_u = sqrt(3)
    ku, wu = LTIProcess([1.0], [1.0, 3.0, 3.0, 1.0]).ultimate()
    assert (ku, wu) == (pytest.approx(8.0), pytest.approx(math.sqrt(3)))


def test_ultimate_negative_gain_is_that_of_minus_p():
    assert LTIProcess([-2.0], [3.0, 1.0], delay=0.7).ultimate() == pytest.approx(
        LTIProcess([2.0], [3.0, 1.0], delay=0.7).ultimate())
    # P8-like RHP zero with positive gain: phase starts at 0, not flipped
    p8 = LTIProcess([-0.5, 1.0], [1.0, 3.0, 3.0, 1.0])
    ku, wu = p8.ultimate()
    g = p8.freqresp(wu)
    assert g.real == pytest.approx(-1 / ku, rel=1e-9) and abs(g.imag) < 1e-9


def test_ultimate_never_reached():
    assert LTIProcess([1.0], [2.0, 1.0]).ultimate() == (math.inf, math.inf)
    assert LTIProcess([1.0], [1.0, 2.0, 1.0]).ultimate() == (math.inf, math.inf)


def test_reset_steady_state_and_delay_line():
    p = LTIProcess([2.0], [5.0, 1.0], delay=0.35, h=0.1)
    p.reset(1.5)
    assert p.output == pytest.approx(3.0)
    y = step_response(p, 10, 1.5)
    np.testing.assert_allclose(y, 3.0, atol=1e-14)
    # the delay line holds u0: a new input shows only after the delay
    y = step_response(p, 4, 0.0)
    assert y[0] == pytest.approx(3.0) and y[2] == pytest.approx(3.0) and y[3] < 3.0
    q = LTIProcess([1.0], [1.0, 0.0], delay=0.2)
    q.reset(1.0)                           # integrating: zero state, ramps from 0
    assert q.output == 0.0


@pytest.mark.parametrize("num,den,delay,h,msg", [
    ([], [1, 1], 0, 0.1, "empty"),
    ([1], [0, 0], 0, 0.1, "zero"),
    ([1, 2, 3], [1, 1], 0, 0.1, "improper"),
    ([1], [1, float("nan")], 0, 0.1, "finite"),
    ([1], [1, float("inf")], 0, 0.1, "finite"),
    ([1], [1, 1], -0.1, 0.1, "delay"),
    ([1], [1, 1], float("nan"), 0.1, "delay"),
    ([1], [1, 1], 0, 0.0, "h"),
    ([1], [1, 1], 0, -1, "h"),
    (["a"], [1, 1], 0, 0.1, "real numbers"),
    ([[1, 2]], [1, 1], 0, 0.1, "flat"),
])
def test_malformed_rejected(num, den, delay, h, msg):
    with pytest.raises(ValueError, match=msg):
        LTIProcess(num, den, delay, h)


def test_leading_zeros_stripped_and_common_s_cancelled():
    p = LTIProcess([0.0, 0.0, 2.0], [0.0, 4.0, 2.0])
    assert p.num == (0.5,) and p.den == (1.0, 0.5) and p.order == 1
    q = LTIProcess([1.0, 0.0], [1.0, 1.0, 0.0])      # s/(s^2+s) = 1/(s+1)
    assert q.order == 1 and not q.integrating


def test_bad_input_rejected_state_unchanged():
    p = LTIProcess([1.0], [1.0, 1.0], delay=0.15, h=0.1)
    p.step(1.0)
    state, y = p.get_state(), p.output
    for bad in (float("nan"), float("inf"), -float("inf"), "1.0", None):
        with pytest.raises(ValueError, match="finite"):
            p.step(bad)
        assert p.get_state() == state and p.output == y
    with pytest.raises(ValueError):
        p.simulate([0.0, float("nan")])


def test_third_order_lag_closed_form():
    # (s+1)^-3 step: 1 - e^{-t}(1 + t + t^2/2), delay 0.45 = 4h + 0.05
    p = LTIProcess([1.0], [1.0, 3.0, 3.0, 1.0], delay=0.45, h=0.1)
    y = step_response(p, 150)
    s = np.clip(0.1 * np.arange(1, 151) - 0.45, 0, None)
    np.testing.assert_allclose(y, 1 - np.exp(-s) * (1 + s + s * s / 2), atol=1e-13)


def test_pickle_and_deepcopy_keep_the_state():
    import copy
    import pickle

    p = LTIProcess([1.0, 2.0], [1.0, 3.0, 1.0], delay=0.33, h=0.1)
    for k in range(7):
        p.step(float(k))
    for clone in (lambda x: pickle.loads(pickle.dumps(x)), copy.deepcopy):
        q = clone(p)
        assert q.get_state() == p.get_state() and q.output == p.output
        assert [q.step(1.0) for _ in range(5)] == [p.step(1.0) for _ in range(5)]
