"""A driver exposes the model of the process behind an image variable (the simulated
plant's true model), and the autotune session takes ``true_model: auto`` from it."""

from __future__ import annotations

from pathlib import Path

import pytest

from plant_sim.factory import make_plant
from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, load_config
from plc_runtime.io.sim_plant import SimPlantDriver

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _session_and_driver(cfg):
    executor = build_executor(cfg)
    session = next(p for t in executor.tasks for p in t.programs
                   if p.name == "autotune_session")
    driver = next(d for t in executor.tasks for d in t.drivers
                  if isinstance(d, SimPlantDriver))
    return session, driver


def test_the_sim_plant_driver_gives_its_plants_true_model_per_bound_output():
    cfg = load_config(CONFIGS / "double_tank.yaml")
    _, driver = _session_and_driver(cfg)
    plant_cfg = cfg.io[0].params["plant"]
    for var, out in driver.inputs.items():
        num, den, delay = make_plant(plant_cfg, 1.0, 0).true_model(out)
        assert driver.process_model(var) == [list(map(float, num)), list(map(float, den)),
                                             float(delay)]
    assert driver.process_model("pump") is None  # the plant's input, not an output


def test_true_model_auto_is_the_drivers_model_of_pv():
    cfg = load_config(CONFIGS / "double_tank.yaml")
    session, driver = _session_and_driver(cfg)
    assert session.true_model == driver.process_model(session.pv)
    num, den, delay = session.true_model
    assert den[0] != 0 and num[-1] / den[-1] > 0 and delay >= 0


def test_a_driver_that_cannot_give_the_model_is_a_config_error_naming_the_key(monkeypatch):
    def broken(self, var):
        raise ValueError("no operating point")

    monkeypatch.setattr(SimPlantDriver, "process_model", broken)
    with pytest.raises(ConfigError, match="true_model.*cannot derive the true model"):
        build_executor(load_config(CONFIGS / "double_tank.yaml"))
