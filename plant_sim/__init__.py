"""Plant simulation: LTI processes with delay, the AMIGO batch, a nonlinear double tank.

Light on import: the public names are loaded on first use, so ``from plant_sim import lti``
(the identification's frequency responses) does not load the batch, the tank or the plant
drivers.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from plant_sim.batch import BatchEntry, amigo_batch, batch_entry, suggested_h
    from plant_sim.double_tank import DoubleTank, Levels
    from plant_sim.factory import LTIPlant, SimPlant, TankPlant, make_plant
    from plant_sim.lti import LTIProcess
    from plant_sim.noise import LoadSteps, MeasurementNoise

_EXPORTS = {
    "BatchEntry": "batch", "amigo_batch": "batch", "batch_entry": "batch",
    "suggested_h": "batch", "DoubleTank": "double_tank", "Levels": "double_tank",
    "LTIPlant": "factory", "SimPlant": "factory", "TankPlant": "factory",
    "make_plant": "factory", "LTIProcess": "lti", "LoadSteps": "noise",
    "MeasurementNoise": "noise",
}

__all__ = [
    "BatchEntry",
    "DoubleTank",
    "LTIPlant",
    "LTIProcess",
    "Levels",
    "LoadSteps",
    "MeasurementNoise",
    "SimPlant",
    "TankPlant",
    "amigo_batch",
    "batch_entry",
    "make_plant",
    "suggested_h",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
