"""The PID bank equals a lone PID block per loop, scan for scan, through everything a loop
lives through: modes, parameter changes (valid and rejected), limits and rate limits, bad
inputs and sensor faults, a change of dt, operator writes through a loop's view."""

import math

import numpy as np
import pytest

from function_blocks.pid import PID
from function_blocks.pid_bank import PIDBank

OUTPUTS = ("u", "mode", "e", "p", "i", "d", "saturated", "param_error", "input_error", "xi")


def _random_params(rng, n):
    K = rng.uniform(0.1, 5.0, n)
    Ti = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0.5, 50.0, n))
    Td = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.0, 5.0, n))
    u_max = rng.uniform(0.5, 3.0, n)
    u_min = -rng.uniform(0.5, 3.0, n)
    rate = np.where(rng.random(n) < 0.3, rng.uniform(0.5, 5.0, n), 0.0)
    return {"K": K.tolist(), "Ti": Ti.tolist(), "Td": Td.tolist(),
            "N": rng.uniform(5.0, 20.0, n).tolist(), "b": rng.uniform(0.0, 1.0, n).tolist(),
            "c": rng.uniform(0.0, 1.0, n).tolist(), "u_min": u_min.tolist(),
            "u_max": u_max.tolist(), "rate_limit": rate.tolist(),
            "reverse": (rng.random(n) < 0.2).tolist()}


def _event(rng, j, bank, ref):
    """One random operator or engineer action on loop j, on both sides."""
    kind = rng.integers(0, 6)
    if kind == 0:
        mode = ["MANUAL", "AUTO", "TRACKING", "TUNING", "BOGUS"][rng.integers(0, 5)]
        bank.loop(j).mode_req = mode
        ref[j].mode_req = mode
    elif kind == 1:
        value = float(rng.uniform(-1, 1))
        bank.loop(j).u_man = value
        ref[j].u_man = value
    elif kind == 2:
        params = {"K": float(rng.uniform(0.1, 5)), "Ti": float(rng.uniform(1, 30))}
        bank.loop(j).set_params(**params)
        ref[j].set_params(**params)
    elif kind == 3:  # a rejected set: the old one stays in force
        bank.loop(j).set_params(K=-1.0)
        ref[j].set_params(K=-1.0)
    elif kind == 4:
        value = float(rng.uniform(-1, 1))
        bank.loop(j).u_track = value
        ref[j].u_track = value
    else:
        bank.loop(j).set_params(K=float(rng.uniform(0.1, 5)))
        ref[j].set_params(K=bank.loop(j).K)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_loop_of_the_bank_equals_its_own_pid_block_scan_for_scan(seed):
    rng = np.random.default_rng(seed)
    n, scans = 40, 600
    params = _random_params(rng, n)
    bank = PIDBank(n, **params)
    ref = [PID(**{k: v[j] for k, v in params.items()}) for j in range(n)]
    x = np.zeros(n)  # a first-order plant per loop, fed the same u on both sides
    r = np.zeros(n)
    for k in range(scans):
        # the real-time clock's dt: jitter every scan, and one step change
        dt = (0.1 if k < 300 else 0.05) * (1.0 + 0.01 * rng.standard_normal())
        if k % 97 == 0:
            r = rng.uniform(-1, 1, n)
        y = x + 0.001 * rng.standard_normal(n)
        fault = rng.random(n) < 0.01
        y[rng.random(n) < 0.01] = math.nan
        if k % 13 == 0:
            for j in rng.choice(n, 3, replace=False).tolist():
                _event(rng, j, bank, ref)
        if k % 150 == 149:  # back to AUTO, where the bank runs as arrays
            for j in range(n):
                bank.loop(j).mode_req = "AUTO"
                ref[j].mode_req = "AUTO"
        u = bank.execute(dt, r, y, fault)
        for j in range(n):
            ref[j](dt, r=float(r[j]), y=float(y[j]), sensor_fault=bool(fault[j]))
        for j in range(n):
            view = bank.loop(j)
            for name in OUTPUTS:
                a, b = getattr(view, name), getattr(ref[j], name)
                if isinstance(b, float):
                    assert abs(a - b) <= 1e-12 * max(1.0, abs(b)), (k, j, name, a, b)
                else:
                    assert a == b, (k, j, name, a, b)
        x = x + 0.1 * (np.array([p.u for p in ref]) - x)
        assert np.array_equal(u, np.array([p.u for p in ref]))


def test_most_scans_of_a_settled_bank_run_as_arrays():
    """The point of the bank: loops in steady AUTO do not call their block."""
    bank = PIDBank(100, K=1.0, Ti=10.0)
    calls = []
    original = bank._block_scan
    bank._block_scan = lambda j, dt: (calls.append(j), original(j, dt))
    for _ in range(50):
        bank.execute(0.1, np.ones(100), np.zeros(100))
    assert len(calls) == 100  # the first scan only: then every loop is in steady AUTO
    bank.loop(7).set_params(K=2.0)
    calls.clear()
    bank.execute(0.1, np.ones(100), np.zeros(100))
    assert calls == [7]


def test_a_loop_view_refuses_what_the_block_does_not_have():
    bank = PIDBank(3, K=1.0, Ti=5.0)
    with pytest.raises(AttributeError):
        bank.loop(0).Kp = 2.0
    with pytest.raises(AttributeError):
        bank.loop(0).u = 2.0  # an output, not an input
    with pytest.raises(TypeError):
        bank.loop(0).set_params(gain=2.0)
    with pytest.raises(IndexError):
        bank.loop(3)
    with pytest.raises(ValueError):
        PIDBank(2, K=[1.0, 2.0, 3.0])
