"""A plant's loops as arrays: the LTI bank equals one LTIProcess per plant, and a
configuration of a pid_bank on a plant_bank runs exactly as the same loops written as
pid_loop programs on sim_plant drivers."""

import numpy as np
import pytest

from plant_sim.bank import LTIBank
from plant_sim.lti import LTIProcess
from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config

MODELS = [([1.0], [10.0, 1.0], 2.0), ([2.0], [4.0, 1.0], 0.35), ([0.5], [1.0, 0.0], 0.0),
          ([1.5, 1.0], [3.0, 1.0], 1.05)]


def test_the_bank_steps_each_process_as_its_own_lti_process():
    rng = np.random.default_rng(4)
    bank = LTIBank(MODELS, h=0.1)
    single = [LTIProcess(num, den, delay, 0.1) for num, den, delay in MODELS]
    u0 = rng.uniform(-1, 1, len(MODELS))
    y = bank.reset(u0)
    for j, p in enumerate(single):
        p.reset(u0[j])
        assert y[j] == pytest.approx(p.output, rel=1e-12, abs=1e-12)
    for _ in range(400):
        u = rng.uniform(-1, 1, len(MODELS))
        y = bank.step(u)
        ref = np.array([p.step(float(u[j])) for j, p in enumerate(single)])
        assert np.allclose(y, ref, rtol=1e-12, atol=1e-12)


def test_a_bad_input_leaves_the_bank_as_it_was():
    bank = LTIBank(MODELS, h=0.1)
    bank.step(np.ones(4))
    before = bank.output
    with pytest.raises(ValueError, match="finite"):
        bank.step(np.array([1.0, np.nan, 1.0, 1.0]))
    assert np.array_equal(bank.output, before)
    with pytest.raises(ValueError, match="one order"):
        LTIBank([([1.0], [1.0, 1.0], 0.0), ([1.0], [1.0, 2.0, 1.0], 0.0)], h=0.1)


def _image(n):
    return ([{"name": f"y{j}", "type": "REAL", "direction": "input"} for j in range(n)]
            + [{"name": f"u{j}", "type": "REAL", "direction": "output", "initial": 0.5}
               for j in range(n)]
            + [{"name": "sp1", "type": "REAL", "initial": 0.8}])


LOOPS = [{"kp": 1.2, "ti": 8.0, "sp": 1.0}, {"kp": 0.6, "ti": 3.0, "sp": "sp1"},
         {"kp": 0.3, "ti": 20.0, "sp": -0.5, "umin": -0.4, "umax": 0.4},
         {"kp": 2.0, "ti": 5.0, "sp": 0.2}]


def _run(config):
    executor = build_executor(parse_config(config))
    executor.run()
    return executor


def test_a_pid_bank_on_a_plant_bank_runs_as_pid_loops_on_sim_plants():
    n = len(LOOPS)
    runtime = {"clock": "sim", "duration": 60.0, "handoff": "none"}
    single = _run({
        "runtime": runtime, "image": _image(n),
        "io": [{"type": "sim_plant", "u0": "image",
                "plant": {"type": "tf", "num": MODELS[j][0], "den": MODELS[j][1],
                          "delay": MODELS[j][2]},
                "inputs": {f"y{j}": "y"}, "outputs": {f"u{j}": "u"}} for j in range(n)],
        "tasks": [{"name": "t", "interval": 0.1, "programs": [
            {"type": "pid_loop", "pv": f"y{j}", "out": f"u{j}", "sp": LOOPS[j]["sp"],
             "kp": LOOPS[j]["kp"], "ti": LOOPS[j]["ti"], "umin": LOOPS[j].get("umin", -1e9),
             "umax": LOOPS[j].get("umax", 1e9)} for j in range(n)]}]})
    banked = _run({
        "runtime": runtime, "image": _image(n),
        "io": [{"type": "plant_bank", "plants": [
            {"y": f"y{j}", "u": f"u{j}", "num": MODELS[j][0], "den": MODELS[j][1],
             "delay": MODELS[j][2]} for j in range(n)]}],
        "tasks": [{"name": "t", "interval": 0.1, "programs": [
            {"type": "pid_bank", "loops": [
                {"name": f"L{j}", "pv": f"y{j}", "out": f"u{j}", **LOOPS[j]}
                for j in range(n)]}]}]})
    a, b = single.image.snapshot(), banked.image.snapshot()
    for name in a:
        assert b[name] == pytest.approx(a[name], rel=1e-12, abs=1e-12), name
    bank = banked.tasks[0].programs[0]
    assert bank.loop("L2").mode == "AUTO"
    assert bank.loop("L2").saturated in (True, False)
    assert abs(a["y0"] - 1.0) < 0.05  # the loops did control their plants


def test_a_pid_bank_configuration_names_what_is_wrong():
    base = {"runtime": {"clock": "sim", "duration": 1.0, "handoff": "none"},
            "image": _image(2)}

    def error(loops, defaults=None):
        program = {"type": "pid_bank", "loops": loops}
        if defaults is not None:
            program["defaults"] = defaults
        with pytest.raises(ConfigError) as info:
            build_executor(parse_config({**base, "tasks": [
                {"name": "t", "interval": 0.1, "programs": [program]}]}))
        return str(info.value)

    ok = {"pv": "y0", "out": "u0", "sp": 1.0}
    assert "kp: missing required key" in error([ok])
    assert "no image variable 'nope'" in error([{**ok, "pv": "nope"}], {"kp": 1, "ti": 2})
    assert "loops[1].out: 'u0' is already loop 0's out" in error(
        [ok, {**ok, "pv": "y1"}], {"kp": 1, "ti": 2})
    assert "defaults.pv: not a default" in error([ok], {"kp": 1, "ti": 2, "pv": "y1"})
    assert "umax: must be > umin" in error([{**ok, "umin": 1, "umax": 0}], {"kp": 1, "ti": 2})
