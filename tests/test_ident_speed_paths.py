"""Speed paths: the long-record search on a decimated copy, the batched exact ZOH,
the Levenberg-Marquardt refinement's bounds, and the sample limit's clear error."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from identification import fit
from identification.errors import LogError
from identification.experiment import Experiment, validate
from identification.identify import identify
from identification.models import zoh_batch, zoh_filters
from identification.synthetic import relay_experiment

identify_mod = importlib.import_module("identification.identify")
forms_mod = importlib.import_module("identification.forms")

SOTD = ([0.1], [1.0, 0.7, 0.1], 1.5)  # 1/((1+2s)(1+5s)) e^{-1.5s}


@pytest.mark.parametrize(("a", "delay"), [([0.5], 0.35), ([0.0], 0.2), ([3.0], 0.0),
                                          ([0.7, 0.1], 0.35), ([0.5, 0.0], 0.8),
                                          ([20.0, 100.0], 0.05), ([1e-3, 1e-7], 2.0)])
def test_batched_zoh_equals_the_single_discretisation(a, delay):
    h = 0.1
    nums, den, d = zoh_filters(np.array(a), delay, h)
    nb, db, dd = zoh_batch(np.array([a, a]), np.array([delay, delay]), h)
    assert dd[0] == dd[1] == d
    for k in range(2):
        np.testing.assert_allclose(nb[k], np.asarray(nums)[:, 1:], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(db[k], den, rtol=1e-12, atol=1e-15)


def test_decimate_keeps_the_block_integral_of_u():
    t = np.arange(10.0)
    u = np.array([0, 0, 1, 1, 1, 0, 0, 0, 1, 1.0])
    y = t * 2
    tc, uc, yc = fit.decimate(t, u, y, 3)
    np.testing.assert_array_equal(tc, [0, 3, 6])
    np.testing.assert_array_equal(yc, [0, 6, 12])
    np.testing.assert_allclose(uc * 3, [1, 2, 1])  # integral over each block of 3


def test_long_record_searched_decimated_and_polished_on_every_sample(monkeypatch):
    """A record above FIT_SAMPLES: the search runs on a decimated copy, the result is
    polished on the full record and is as accurate as a full fit (noise-free: 1 %)."""
    exp = relay_experiment(*SOTD, h=0.01, design="Rel2Ch2")
    n = len(exp["t"])
    monkeypatch.setattr(fit, "FIT_SAMPLES", n // 4)
    monkeypatch.setattr(identify_mod, "FIT_SAMPLES", n // 4)
    monkeypatch.setattr(forms_mod, "FIT_SAMPLES", n // 4)
    res = identify(exp, models=("sotd",), true_model=SOTD, with_bode=False)
    m = res["models"]["sotd"]
    assert res["experiment"]["search_decimation"] >= 4
    got = np.concatenate((m["num"], m["den"][1:], [m["delay"]]))
    np.testing.assert_allclose(got, [0.1, 0.7, 0.1, 1.5], rtol=0.01)
    assert m["nugap"] < 1e-3


def test_levenberg_marquardt_respects_the_bounds_and_never_ends_worse():
    exp = relay_experiment(*SOTD, h=0.05, design="Rel2Ch2", noise_sigma=0.01, seed=3)
    t, u, y = (np.asarray(exp[k], dtype=float) for k in ("t", "u", "y"))
    proj = fit.Projection("sotd", t, u, y, 0.05)
    duration = float(t[-1] - t[0])
    start = (np.array([0.3, 0.01]), 4.0)
    c0 = proj.cost(*start)
    a, L, c = fit._optimise(proj, *start, duration, 0.05, 200, l_range=(0.0, 2.0))
    assert c <= c0
    assert 0.0 <= L <= 2.0 and np.all(a >= 0)
    # an integrating start on the a0 = 0 bound stays feasible
    a, L, c = fit._optimise(proj, np.array([0.7, 0.0]), 1.5, duration, 0.05, 200)
    assert a[1] >= 0.0 and np.isfinite(c)


def test_a_search_started_at_a_known_residual_takes_the_same_steps_with_one_evaluation_less():
    exp = relay_experiment(*SOTD, h=0.05, design="Rel2Ch2", noise_sigma=0.01, seed=3)
    t, u, y = (np.asarray(exp[k], dtype=float) for k in ("t", "u", "y"))
    proj = fit.Projection("sotd", t, u, y, 0.05)
    a0, L0 = np.array([0.3, 0.01]), 4.0
    assert proj.known_residual(a0, L0) is None
    r0 = proj.residual(a0, L0)
    np.testing.assert_array_equal(proj.known_residual(a0, L0), r0)

    def res(X):
        return proj.residuals(X[:, :2], X[:, 2])

    x0, lb, ub = np.array([0.3, 0.01, L0]), np.zeros(3), np.array([10.0, 1.0, 20.0])
    before = proj.evaluations
    x1, c1 = fit.levenberg_marquardt(res, x0, lb, ub, 60)
    plain = proj.evaluations - before
    before = proj.evaluations
    x2, c2 = fit.levenberg_marquardt(res, x0, lb, ub, 60, r0=r0)
    np.testing.assert_array_equal(x1, x2)
    assert c1 == c2 and proj.evaluations - before == plain - 1


def test_the_search_stops_once_no_step_can_lower_the_cost_by_ftol():
    """Started at the optimum of a linear least-squares problem, the search ends after its
    Jacobian and at most one trial (the predicted reduction is below FTOL, or the step
    below xtol) instead of raising the damping to its limit one evaluation at a time."""
    rng = np.random.default_rng(5)
    A, b = rng.standard_normal((200, 2)), rng.standard_normal(200)
    x_opt = np.linalg.lstsq(A, b, rcond=None)[0]
    calls = []

    def res(X):
        calls.append(X.shape[0])
        return X @ A.T - b

    x, c = fit.levenberg_marquardt(res, x_opt, np.full(2, -10.0), np.full(2, 10.0), 400)
    assert c <= float(np.sum((A @ x_opt - b) ** 2))
    assert sum(calls) <= 1 + 2 + 1, calls  # the start, the Jacobian's two, one trial


def test_sample_limit_is_a_clear_error(monkeypatch):
    from identification import experiment

    monkeypatch.setattr(experiment, "MAX_SAMPLES", 1000)
    t = np.arange(1001) * 0.1
    exp = Experiment(t, np.sign(np.sin(t)), np.cos(t))
    with pytest.raises(LogError, match="too many samples: 1001 \\(at most 1000"):
        validate(exp)


def test_decimated_search_keeps_the_rest_input_when_the_first_block_mixes_phases(monkeypatch):
    """A noise phase shorter than one decimation block: the coarse copy's first input
    value mixes u0 and the relay's first level, yet the process rested at u0 before the
    start; the fit must stay as accurate as on the full record."""
    exp = relay_experiment(*SOTD, h=0.01, design="Rel2Ch2", noise_time=0.05)
    n = len(exp["t"])
    monkeypatch.setattr(fit, "FIT_SAMPLES", n // 20)
    monkeypatch.setattr(identify_mod, "FIT_SAMPLES", n // 20)
    monkeypatch.setattr(forms_mod, "FIT_SAMPLES", n // 20)
    res = identify(exp, models=("sotd",), true_model=SOTD, with_bode=False)
    assert res["experiment"]["search_decimation"] >= 20
    m = res["models"]["sotd"]
    got = np.concatenate((m["num"], m["den"][1:], [m["delay"]]))
    np.testing.assert_allclose(got, [0.1, 0.7, 0.1, 1.5], rtol=0.01)


def test_coarse_copy_is_exact_at_the_truth_only_with_the_rest_input():
    """What ``refine`` passes to the coarse search: with the full record's rest input the
    decimated copy of a noise-free record fits the true model closely; with its own
    (mixed) first block mean as the rest input it does not."""
    exp = relay_experiment(*SOTD, h=0.01, design="Rel2Ch2", noise_time=0.05)
    t, u, y = (np.asarray(exp[k], dtype=float) for k in ("t", "u", "y"))
    q = 21
    tc, uc, yc = fit.decimate(t, u, y, q)
    assert uc[0] != u[0]
    a, L = np.array([0.7, 0.1]), 1.5
    good = fit.Projection("sotd", tc, uc, yc, q * 0.01, False, False, u_rest=float(u[0]))
    bad = fit.Projection("sotd", tc, uc, yc, q * 0.01, False, False)
    var = float(np.var(y))
    assert good.cost(a, L) < 1e-3 * var
    assert bad.cost(a, L) > 10 * good.cost(a, L)
