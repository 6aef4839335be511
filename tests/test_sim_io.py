"""The sim_plant driver: lockstep stepping, dt multiples, bad-value policy, real plant_sim."""

import math

import pytest

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config
from plc_runtime.core.clock import SimClock
from plc_runtime.core.executor import Executor
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import Program
from plc_runtime.core.task import Task
from plc_runtime.io.sim_plant import SimPlantDriver


class FakePlant:
    """y_{k+1} = a*y_k + (1-a)*(u_k + load); records every step's input."""

    outputs = ("y", "z")

    def __init__(self, h=0.1, a=0.5, u0=2.0):
        self.h, self.a, self.u0 = h, a, u0
        self.y = 0.0
        self.steps: list[tuple[float, float]] = []
        self.nan_at: set[int] = set()

    def reset(self, u0=None):
        self.y = u0 if u0 is not None else self.u0
        return {"y": self.y, "z": -self.y}

    def step(self, u, load=0.0):
        self.steps.append((u, load))
        self.y = self.a * self.y + (1 - self.a) * (u + load)
        if len(self.steps) in self.nan_at:
            return {"y": math.nan, "z": -self.y}
        return {"y": self.y, "z": -self.y}


class Writer(Program):
    def __init__(self, values, log):
        self.values, self.log = values, log

    def run(self, ctx):
        self.log.append((ctx.cycle, ctx.image["y"]))
        ctx.image["u"] = self.values[min(ctx.cycle, len(self.values) - 1)]


def img():
    return ProcessImage([ImageVar("y", "REAL", 0.0, "input"), ImageVar("z", "REAL", 0.0, "input"),
                         ImageVar("u", "REAL", 0.0, "output", safe=0.0),
                         ImageVar("d", "REAL", 0.0, "memory")])


def run(plant, values, interval=0.1, duration=0.5, **kw):
    log: list = []
    drv = SimPlantDriver(plant, {"y": "y", "z": "z"}, "u", **kw)
    image = img()
    task = Task("t", interval, [Writer(values, log)], drivers=[drv])
    Executor(image, [task], SimClock(), duration=duration, safe_on_stop=False).run()
    return log, drv, image


def test_lockstep_zero_order_hold():
    plant = FakePlant()
    log, drv, image = run(plant, [4.0, 4.0, 0.0, 0.0, 0.0])
    # scan 0 latches the reset state at u0 = 2 (written into u too), then every scan steps
    # once with the u published by the previous scan
    assert [u for u, _ in plant.steps] == [4.0, 4.0, 0.0, 0.0]
    ys = [y for _, y in log]
    assert ys == [2.0, 3.0, 3.5, 1.75, 0.875]
    assert image["z"] == -0.875 and drv.diagnostics()["steps"] == 4


def test_interval_a_multiple_of_h_steps_several_times():
    plant = FakePlant(h=0.05)
    log, drv, _ = run(plant, [4.0], interval=0.1, duration=0.3)
    assert len(plant.steps) == 4  # two plant steps per 0.1 s scan, scans at 0.1 and 0.2


def test_bad_output_is_held_and_bad_measurement_not_written():
    plant = FakePlant()
    plant.nan_at = {2}
    log, drv, image = run(plant, [4.0, math.nan, 0.0, 0.0, 0.0])
    assert [u for u, _ in plant.steps] == [4.0, 4.0, 0.0, 0.0]  # NaN never reached the plant
    ys = [y for _, y in log]
    assert ys[2] == 3.0  # the NaN measurement of step 2 kept the last good y
    d = drv.diagnostics()
    assert d["bad_outputs"] == 1 and d["bad_measurements"] == 1


def test_u0_from_the_image_and_load():
    plant = FakePlant()

    class Load(Program):
        def run(self, ctx):
            ctx.image["d"] = 1.0

    drv = SimPlantDriver(plant, {"y": "y"}, "u", load_var="d", u0_mode="image")
    image = img()
    image["u"] = 1.0
    Executor(image, [Task("t", 0.1, [Load()], drivers=[drv])], SimClock(), duration=0.3,
             safe_on_stop=False).run()
    assert plant.steps == [(1.0, 1.0), (1.0, 1.0)]


YAML_DOC = {
    "runtime": {"duration": 3.0, "handoff": "none"},
    "image": [{"name": "y", "direction": "input"},
              {"name": "u", "direction": "output", "safe": 0.0}],
    "io": [{"type": "sim_plant", "plant": {"type": "tf", "num": [2.0], "den": [5.0, 1.0]},
            "inputs": {"y": "y"}, "outputs": {"u": "u"}}],
    "tasks": [{"name": "t", "interval": 0.1, "programs": [
        {"type": "setpoint", "out": "u", "steps": [[0, 1.0]]},
        {"type": "trace", "vars": ["y"]}]}],
}


def test_real_plant_sim_step_response_is_exact_zoh():
    ex = build_executor(parse_config(YAML_DOC, "inline"))
    ex.run()
    rows = next(p for p in ex.tasks[0].programs if p.name == "trace").rows
    assert len(rows) == 30
    for k, (t, y) in enumerate(rows):  # 2 (1 - e^{-t/5}) exactly on the samples
        assert t == pytest.approx(0.1 * k)
        assert y == pytest.approx(2.0 * (1.0 - math.exp(-0.1 * k / 5.0)), abs=1e-12)


@pytest.mark.parametrize("change,where,reason", [
    ({"plant": {"type": "tf", "num": [1.0], "den": [1.0, 1.0], "colour": 1}},
     "io[0].plant.colour", "unknown key"),
    ({"inputs": {"y": "q"}}, "io[0].inputs.y", "plant has no output 'q'"),
    ({"inputs": {"nope": "y"}}, "io[0].inputs.nope", "no image variable"),
    ({"outputs": {"u": "v"}}, "io[0].outputs", "plant input 'u'"),
    ({"h": 0.03}, "io[0].h", "must divide the task interval"),
    ({"speed": 1}, "io[0].speed", "unknown key"),
])
def test_driver_config_errors(change, where, reason):
    doc = {**YAML_DOC, "io": [{**YAML_DOC["io"][0], **change}]}
    with pytest.raises(ConfigError) as exc:
        build_executor(parse_config(doc, "inline"))
    assert str(exc.value).startswith(f"inline:{where}"), str(exc.value)
    assert reason in str(exc.value)
