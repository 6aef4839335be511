"""Classic Åström–Hägglund relay autotuner: K_u, T_u on FOTDs, tunings, bad input."""

from __future__ import annotations

import math
import random

import pytest
from scipy.optimize import fsolve

from function_blocks.classic_relay import (
    ClassicRelayAutotuner,
    amigo_ultimate,
    ziegler_nichols,
)
from plant_sim.lti import LTIProcess


def exact_fotd_oscillation(K, T, L, d, eps):
    """The exact limit cycle of K e^{-sL}/(1+sT) under a relay ±d with hysteresis ε.

    Switching at y = −ε (to +d): after the delay y(L) = −a = −Kd + (Kd − ε)e^{−L/T}, then y
    rises to +ε at t1 with ε = Kd − (Kd + a)e^{−(t1−L)/T}; the half period is t1.
    """
    a = K * d - (K * d - eps) * math.exp(-L / T)
    half = L + T * math.log((K * d + a) / (K * d - eps))
    return a, 2.0 * half


def df_prediction(K, T, L, d, eps):
    """Describing-function prediction: G(jω) = −1/N(a), N = (4d/πa)(√(1−(ε/a)²) − jε/a)."""
    a0, p0 = exact_fotd_oscillation(K, T, L, d, eps)

    def f(v):
        a, w = v
        return [K / math.hypot(1.0, w * T) - math.pi * a / (4 * d),
                math.atan(w * T) + w * L - math.pi + math.asin(min(eps / a, 1.0))]

    a, w = fsolve(f, [a0, 2 * math.pi / p0])
    return 4 * d / (math.pi * a), 2 * math.pi / w


def run_classic(K, T, L, h, d=1.0, noise=0.0, seed=0, n_max=200000, **kw):
    p = LTIProcess([K], [T, 1.0], delay=L, h=h)
    p.reset(0.0)
    at = ClassicRelayAutotuner(relay_amplitude=d, noise_samples=50, **kw)
    rng = random.Random(seed)
    y = p.output
    for _ in range(n_max):
        at(h, start=True, y=y + noise * rng.gauss(0.0, 1.0), u0=0.0)
        assert math.isfinite(at.u)
        if not at.active:
            break
        y = p.step(at.u)
    return at


def test_ku_tu_against_describing_function_and_exact_cycle():
    K, T, L, d, h = 1.0, 1.0, 2.0, 1.0, 0.005
    at = run_classic(K, T, L, h, d=d, min_hysteresis=0.05)
    r = at.result()
    eps = at.hysteresis
    assert eps == 0.05 and at.done and r["stationary"] and 4 <= r["switches"] <= 12
    ku_df, tu_df = df_prediction(K, T, L, d, eps)
    # L/T = 2: the first-harmonic approximation itself is within 3 % (K_u) / 4.5 % (T_u)
    assert r["Ku"] == pytest.approx(ku_df, rel=0.05)
    assert r["Tu"] == pytest.approx(tu_df, rel=0.06)
    a, period = exact_fotd_oscillation(K, T, L, d, eps)
    assert r["amplitude"] == pytest.approx(a, rel=0.01)
    assert r["Tu"] == pytest.approx(period, rel=0.01)
    assert r["phase_rad"] == pytest.approx(-math.pi + math.asin(eps / r["amplitude"]))
    assert r["duration_s"] == at.elapsed_s and r["switches"] == at.switches


def test_lag_dominated_fotd_matches_exact_cycle_not_df():
    # L/T = 0.5: y is near-triangular, the describing function is ~18 % off in K_u
    K, T, L, d, h = 2.0, 1.0, 0.5, 0.5, 0.002
    at = run_classic(K, T, L, h, d=d, noise=0.002, seed=3)
    r = at.result()
    eps = at.hysteresis
    assert eps == pytest.approx(0.006, rel=0.2) and r["stationary"]
    a, period = exact_fotd_oscillation(K, T, L, d, eps)
    # the measured peak-to-peak includes the noise (±~2σ on each extreme)
    assert r["amplitude"] == pytest.approx(a, rel=0.03)
    assert r["Tu"] == pytest.approx(period, rel=0.02)
    ku_df, _ = df_prediction(K, T, L, d, eps)
    assert r["Ku"] / ku_df == pytest.approx(1 / 1.18, rel=0.04)


def test_tuning_rules():
    zn = ziegler_nichols(2.0, 4.0)
    assert zn == {"pi": {"K": 0.9, "Ti": 4.0 / 1.2}, "pid": {"K": 1.2, "Ti": 2.0, "Td": 0.5}}
    am = amigo_ultimate(2.0, 4.0, 0.5)
    assert am["pi"] == pytest.approx({"K": 0.32, "Ti": 4.0 / 3.25})
    assert am["pid"]["K"] == pytest.approx((0.3 - 0.1 * 0.0625) * 2.0)
    assert am["pid"]["Ti"] == pytest.approx(1.2) and am["pid"]["Td"] == pytest.approx(
        0.15 * 0.5 * 4.0 / (1 - 0.475))


def test_result_rules_with_and_without_process_gain():
    at = run_classic(1.0, 1.0, 2.0, 0.01, min_hysteresis=0.05)
    r = at.result()
    # a symmetric relay keeps mean(u) ≈ u0: K_p not identifiable → Ziegler–Nichols
    assert math.isnan(r["Kp"]) and r["rule"] == "ziegler-nichols" and r["amigo"] is None
    assert r["pi"] == pytest.approx({"K": 0.45 * r["Ku"], "Ti": r["Tu"] / 1.2})
    at = run_classic(1.0, 1.0, 2.0, 0.01, min_hysteresis=0.05, process_gain=1.0)
    r = at.result()
    kappa = 1.0 / r["Ku"]
    assert r["rule"] == "amigo" and r["kappa"] == pytest.approx(kappa)
    assert r["pid"] == pytest.approx(amigo_ultimate(r["Ku"], r["Tu"], kappa)["pid"])


def test_max_switches_without_stationarity():
    at = run_classic(1.0, 1.0, 2.0, 0.01, noise=0.01, seed=2, tolerance=1e-9,
                     max_switches=7)
    r = at.result()
    assert at.done and not r["stationary"] and r["switches"] == 7 and math.isfinite(r["Ku"])


def test_bad_input_and_timeout():
    at = run_classic(1e-9, 1.0, 0.1, 0.01, noise=0.01, timeout=5.0)
    r = at.result()
    assert at.aborted and at.abort_reason.startswith("timeout") and math.isnan(r["Ku"])
    assert r["pi"] is None and r["rule"] == ""
    at = ClassicRelayAutotuner(noise_samples=5)
    for k in range(20):
        at(0.1, start=True, y=math.nan if k > 8 else 0.0, u0=0.0)
    assert at.aborted and "not finite" in at.abort_reason and math.isfinite(at.u)
    at = ClassicRelayAutotuner(min_switches=2)
    at(0.1, start=True, y=0.0)
    assert at.aborted and "min_switches" in at.abort_reason
    at = ClassicRelayAutotuner()
    at(0.1, start=True, y=0.0, sensor_fault=True)
    assert at.aborted and "sensor fault" in at.abort_reason
    assert at.experiment()["meta"]["design"] == "classic"


def test_a_start_rejected_on_its_parameters_forgets_the_previous_result():
    at = run_classic(1.0, 1.0, 2.0, 0.01, min_hysteresis=0.05)
    assert at.done and math.isfinite(at.Ku) and at.result()["pi"] is not None
    at(0.01, start=False, y=0.0)
    at.min_switches = 2  # invalid: the next start aborts at once
    at(0.01, start=True, y=0.0)
    r = at.result()
    assert at.aborted and "min_switches" in at.abort_reason
    assert math.isnan(r["Ku"]) and math.isnan(r["Tu"]) and not r["stationary"]
    assert r["pi"] is None and r["rule"] == ""


def test_process_gain_of_the_wrong_type_aborts_at_start():
    at = ClassicRelayAutotuner(process_gain="1.0")
    at(0.1, start=True, y=0.0)
    assert at.aborted and "process_gain" in at.abort_reason
    assert at.result()["rule"] == ""
