"""Plant simulation: LTI processes with delay, the AMIGO batch, a nonlinear double tank."""

from plant_sim.batch import BatchEntry, amigo_batch, batch_entry, suggested_h
from plant_sim.double_tank import DoubleTank, Levels
from plant_sim.factory import LTIPlant, SimPlant, TankPlant, make_plant
from plant_sim.lti import LTIProcess
from plant_sim.noise import LoadSteps, MeasurementNoise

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
