"""make_plant / SimPlant: configuration, noise, loads, reproducibility, errors."""

import math

import numpy as np
import pytest

from plant_sim import SimPlant, make_plant


def run(plant: SimPlant, u, n):
    return [plant.step(u) for _ in range(n)]


def test_tf_plant_noise_free_matches_closed_form():
    p = make_plant({"type": "tf", "num": [2], "den": [3, 1], "delay": 0.7}, h=0.1)
    assert p.outputs == ("y",) and p.inputs == ("u",) and p.u0 == 0.0 and p.h == 0.1
    ys = [d["y"] for d in run(p, 1.0, 50)]
    t = 0.1 * np.arange(1, 51)
    np.testing.assert_allclose(ys, np.where(t > 0.7, 2 * (1 - np.exp(-(t - 0.7) / 3)), 0.0),
                               atol=1e-13)
    assert p.time == pytest.approx(5.0)
    num, den, delay = p.true_model()
    assert (num, den, delay) == ((2.0,), (3.0, 1.0), 0.7)


def test_batch_plant_and_operating_point():
    p = make_plant({"type": "batch", "index": 41, "u0": 2.0}, h=0.5)
    assert p.true_values()["y"] == pytest.approx(2.0)      # static gain 1, steady state
    assert p.true_model() == ((1.0,), (40000.0, 400.0, 1.0), 1.0)
    p.step(2.0)
    assert p.true_values()["y"] == pytest.approx(2.0)
    p.reset(u0=1.0)
    assert p.u0 == 1.0 and p.time == 0.0 and p.true_values()["y"] == pytest.approx(1.0)


def test_noise_seeded_reproducible_and_sigma():
    cfg = {"type": "tf", "num": [1], "den": [1, 1], "noise_sigma": 0.1}
    a = [d["y"] for d in run(make_plant(cfg, 0.1, seed=7), 0.0, 3000)]
    b = [d["y"] for d in run(make_plant(cfg, 0.1, seed=7), 0.0, 3000)]
    c = [d["y"] for d in run(make_plant(cfg, 0.1, seed=8), 0.0, 3000)]
    assert a == b and a != c
    assert np.std(a) == pytest.approx(0.1, rel=0.05) and abs(np.mean(a)) < 0.01
    p = make_plant(cfg, 0.1, seed=7)
    first = run(p, 0.0, 10)
    p.reset()
    assert run(p, 0.0, 10) == first                     # reset re-seeds


def test_drift_and_true_values():
    p = make_plant({"type": "tf", "num": [1], "den": [1, 1], "drift": 0.01}, h=0.5)
    for _ in range(20):
        m = p.step(0.0)
    assert m["y"] == pytest.approx(0.01 * 10.0)
    assert p.true_values()["y"] == 0.0


def test_load_steps_add_at_given_times():
    # pure gain 2, no delay: y_{k+1} = 2(u_k + load(t_k))
    p = make_plant({"type": "tf", "num": [2], "den": [1],
                    "load_steps": [{"t": 0.3, "value": 1.0}, {"t": 0.5, "value": -0.5}]}, 0.1)
    ys = [p.step(0.0)["y"] for _ in range(8)]
    assert ys == pytest.approx([0, 0, 0, 2, 2, 1, 1, 1])
    assert p.step(0.0, load=1.0)["y"] == pytest.approx(3.0)


def test_bad_input_rejected_plant_untouched():
    p = make_plant({"type": "tf", "num": [1], "den": [1, 1], "noise_sigma": 0.1}, 0.1)
    p.step(1.0)
    t, m, tv = p.time, p.measured(), p.true_values()
    for bad in (float("nan"), math.inf, "x", None):
        with pytest.raises(ValueError, match="finite"):
            p.step(bad)
    with pytest.raises(ValueError):
        p.step(1.0, load=float("nan"))
    assert p.time == t and p.measured() == m and p.true_values() == tv
    q = make_plant({"type": "tf", "num": [1], "den": [1, 1], "noise_sigma": 0.1}, 0.1)
    q.step(1.0)
    assert q.step(1.0) == p.step(1.0)                   # no noise sample was consumed


def test_double_tank_plant():
    p = make_plant({"type": "double_tank", "operating_level": 0.15, "noise_sigma": 0.0}, 0.2)
    assert p.outputs == ("level_lower", "level_upper")
    tv = p.true_values()
    assert tv["level_lower"] == pytest.approx(0.15) and tv["level_upper"] == pytest.approx(0.15)
    num, den, delay = p.true_model()
    assert len(den) == 3 and delay == 0.0
    assert len(p.true_model("level_upper")[1]) == 2
    m = p.step(p.u0)
    assert m["level_lower"] == pytest.approx(0.15, abs=1e-9)
    with pytest.raises(ValueError, match="unknown output"):
        p.true_model("y")


@pytest.mark.parametrize("cfg,msg", [
    ({"type": "tf", "num": [1], "den": [1, 1], "noise_sigma": "abc"},
     r"plant\.noise_sigma: must be a number ≥ 0 .*'abc'"),
    ({"type": "tf", "num": [1], "den": [1, 1], "noise_sigma": -1}, r"plant\.noise_sigma"),
    ({"type": "tf", "num": [1], "den": [1, 1], "noise_sigma": {"z": 1}},
     r"plant\.noise_sigma\.z: unknown output"),
    ({"type": "tf", "num": [1], "den": [1, 1], "foo": 1}, r"plant\.foo: unknown key"),
    ({"type": "tf", "den": [1, 1]}, r"plant\.num: required"),
    ({"type": "tf", "num": "1", "den": [1, 1]}, r"plant\.num: must be a non-empty list"),
    ({"type": "tf", "num": [1, 2, 3], "den": [1, 1]}, r"plant: improper"),
    ({"type": "tf", "num": [1], "den": [1, 1], "delay": -1}, r"plant\.delay: must be a number ≥ 0"),
    ({"type": "tf", "num": [1], "den": [1, 1], "delay": True}, r"plant\.delay"),
    ({"type": "batch", "index": 134}, r"plant\.index: must be an integer in 1\.\.133"),
    ({"type": "batch", "index": "41"}, r"plant\.index"),
    ({"type": "wave"}, r"plant\.type: must be one of"),
    ({"num": [1]}, r"plant\.type"),
    ({"type": "tf", "num": [1], "den": [1], "load_steps": [{"t": -1, "value": 1}]},
     r"plant\.load_steps\[0\]\.t: must be a number ≥ 0"),
    ({"type": "tf", "num": [1], "den": [1], "load_steps": [{"t": 1, "v": 1}]},
     r"plant\.load_steps\[0\]\.v: unknown key"),
    ({"type": "tf", "num": [1], "den": [1], "load_steps": 3}, r"plant\.load_steps: must be a list"),
    ({"type": "double_tank"}, r"operating_level .* or u0"),
    ({"type": "double_tank", "operating_level": 0.1, "u0": 5.0}, r"not both"),
    ({"type": "double_tank", "u0": 30.0}, r"plant\.u0: must be a pump voltage"),
    ({"type": "double_tank", "operating_level": 0.5}, r"plant\.operating_level"),
    ({"type": "double_tank", "u0": 5.0, "v_max": 0}, r"plant\.v_max: must be a number > 0"),
    ({"type": "double_tank", "u0": 5.0, "substeps": 0.5}, r"plant\.substeps"),
])
def test_config_errors(cfg, msg):
    with pytest.raises(ValueError, match=msg):
        make_plant(cfg, 0.1)


def test_bad_h_and_seed():
    with pytest.raises(ValueError, match="h"):
        make_plant({"type": "batch", "index": 1}, 0.0)
    with pytest.raises(ValueError, match="seed"):
        make_plant({"type": "batch", "index": 1}, 0.1, seed=1.5)
    with pytest.raises(ValueError, match=r"cfg\.index"):
        make_plant({"type": "batch", "index": 0}, 0.1, where="cfg")


def test_double_tank_load_is_a_flow_into_the_lower_tank():
    cfg = {"type": "double_tank", "u0": 8.0, "load_steps": [{"t": 0.0, "value": 4e-6}]}
    p = make_plant(cfg, 0.5)
    base = make_plant({"type": "double_tank", "u0": 8.0}, 0.5)
    assert p.true_values()["level_upper"] == pytest.approx(base.true_values()["level_upper"])
    assert p.true_values()["level_lower"] > base.true_values()["level_lower"]
    for _ in range(20):                                    # starts at its steady state
        p.step(8.0)
    assert p.true_values()["level_lower"] == pytest.approx(
        p.tank.steady_state(8.0, 4e-6).lower, rel=1e-9)
    # linearised at the loaded operating point: lower pole differs, upper does not
    assert p.true_model("level_upper") == base.true_model("level_upper")
    assert p.true_model()[1] != base.true_model()[1]
