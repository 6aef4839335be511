"""A simulated plant as an I/O driver (driver type ``sim_plant``), stepped in lockstep.

Configuration (an ``io:`` entry)::

    - type: sim_plant
      plant: {type: tf, num: [1.0], den: [10.0, 1.0], delay: 2.0, noise_sigma: 0.01}
      h: 0.1                 # plant step (s); default the task interval; must divide it
      inputs: {y: y}         # image variable <- plant output
      outputs: {u: u}        # image variable -> plant input (the only input is u)
      load: d                # optional image variable added to the plant's load input
      u0: plant              # plant: start at the plant's operating point and write it
                             # into the u variable; image: start at the u variable's value

Timing (zero-order hold, docs/ARCHITECTURE.md): at ``latch_inputs`` of the scan at task
time ``now`` the plant is advanced with the last published u (held since the previous
scan) until its own time reaches ``now`` - one step when ``dt == h``, ``dt/h`` steps after
an overrun - and its measurements are written into the image.  The first scan resets
the plant (time 0) and latches the initial measurement.  In real time the same rule
follows the wall clock; at most ``max_steps`` (default 10000) steps are taken per scan and
steps beyond that are dropped (counted in ``steps_dropped``).

Bad values (policy): a NaN/infinite u or load is not sent; the last good value stays
applied (``bad_outputs`` counts it).  A non-finite measurement is not written; the image
keeps the last good value (``bad_measurements``).  The scan never sees an exception.
"""

from __future__ import annotations

import math
from typing import Any

from plc_runtime.config.schema import REQUIRED, ConfigError, Key, Section, declare, fail, key_path
from plc_runtime.core.image import ProcessImage
from plc_runtime.core.program import IODriver


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def steps_due(now: float, k: int, h_ns: int, max_steps: int) -> tuple[int, int, int]:
    """The timing rule of a simulated plant stepped in lockstep (module doc): the step
    index due at task time ``now``, the steps to take from step ``k`` (at most
    ``max_steps``) and the steps dropped beyond them."""
    target = (round(now * 1e9) + h_ns // 1000) // h_ns
    n = target - k
    return target, min(n, max_steps), max(0, n - max_steps)


class SimPlantDriver(IODriver):
    """Binds a SimPlant's outputs to image inputs and its input ``u`` to an image output."""

    def __init__(self, plant: Any, inputs: dict[str, str], u_var: str,
                 load_var: str | None = None, u0_mode: str = "plant",
                 max_steps: int = 10_000, name: str = "sim_plant") -> None:
        self.plant = plant
        self.name = name
        self.inputs = dict(inputs)
        self._pairs = tuple(self.inputs.items())
        self.u_var = u_var
        self.load_var = load_var
        self.u0_mode = u0_mode
        self.max_steps = max_steps
        self.h_ns = round(plant.h * 1e9)
        self._k = 0
        self._u = 0.0
        self._load = 0.0
        self._started = False
        self.counts = {"steps": 0, "steps_dropped": 0, "bad_outputs": 0,
                       "bad_measurements": 0}

    def open(self) -> None:
        self._started = False
        self._k = 0

    def _write(self, image: ProcessImage, measured: dict[str, float]) -> None:
        for var, out in self._pairs:
            v = measured[out]
            if _finite(v):
                image[var] = v
            else:
                self.counts["bad_measurements"] += 1

    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        plant = self.plant
        if not self._started:
            self._started = True
            if self.u0_mode == "plant":
                u0 = plant.u0
                image[self.u_var] = u0
            else:
                u0 = image[self.u_var]
                if not _finite(u0):
                    self.counts["bad_outputs"] += 1
                    u0 = plant.u0
            self._u = float(u0)
            measured = plant.reset(self._u)
            self._k = 0
            self._write(image, measured)
            return
        target, n, dropped = steps_due(now, self._k, self.h_ns, self.max_steps)
        if n <= 0:
            return
        self.counts["steps_dropped"] += dropped
        measured = None
        u, load = self._u, self._load
        for _ in range(n):
            measured = plant.step(u, load)
        self._k = target
        self.counts["steps"] += n
        self._write(image, measured)

    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        u = image[self.u_var]
        if _finite(u):
            self._u = float(u)
        else:
            self.counts["bad_outputs"] += 1
        if self.load_var is not None:
            load = image[self.load_var]
            if _finite(load):
                self._load = float(load)
            else:
                self.counts["bad_outputs"] += 1

    def diagnostics(self) -> dict[str, Any]:
        return dict(self.counts)

    def process_model(self, var: str) -> list[Any] | None:
        """The plant's true model for the output bound to ``var`` (linearised at the
        operating point for a nonlinear plant); None where ``var`` is not one of them."""
        if var not in self.inputs:
            return None
        num, den, delay = self.plant.true_model(self.inputs[var])
        return [list(map(float, num)), list(map(float, den)), float(delay)]


SIM_PLANT_PARAMS = declare("driver sim_plant", Section("sim_plant", (
    Key("plant", "mapping", REQUIRED, "the simulated plant (see the plant section below)"),
    Key("h", "number", None, "plant step; default the task interval, which it must divide",
        units="s", gt=0.0, max=86_400.0),
    Key("inputs", "mapping", REQUIRED, "image variable <- plant output, e.g. {y: y}"),
    Key("outputs", "mapping", REQUIRED, "image variable -> the plant input u: {u: u} (one "
        "REAL variable)"),
    Key("load", "var", None, "image variable added to the plant's load input"),
    Key("u0", "string", "plant", "plant: start at the plant's operating point and write it "
        "into the u variable; image: start at the u variable's value",
        choices=("plant", "image")),
    Key("max_steps", "integer", 10_000, "most plant steps per scan (real time: steps beyond "
        "are dropped, counted)", min=1, max=10**9),
), doc="A simulated plant stepped in lockstep with its task (zero-order hold)."))


def make_sim_plant(params: dict[str, Any], where: str, build: Any) -> SimPlantDriver:
    """Registry factory of driver type ``sim_plant`` (see the module docstring)."""
    image = build.image
    names = image.names()
    p = SIM_PLANT_PARAMS.check(params, where, image)
    plant_cfg = p["plant"]
    interval_ns = round(build.interval * 1e9)
    h = build.interval if p["h"] is None else p["h"]
    h_ns = round(float(h) * 1e9)
    if h_ns <= 0 or interval_ns % h_ns:
        raise fail(key_path(where, "h"), f"plant step {h} s must divide the task interval "
                                         f"{build.interval} s")
    try:
        from plant_sim.factory import make_plant
    except ImportError as exc:
        raise fail(key_path(where, "plant"), f"plant_sim is not available: {exc}") from exc
    pw = key_path(where, "plant")
    try:
        plant = make_plant(plant_cfg, float(h), build.seed, where=pw)
    except ValueError as exc:  # make_plant names the key under ``where`` itself
        msg = str(exc)
        raise (ConfigError(msg) if msg.startswith(pw) else fail(pw, msg)) from exc
    inputs_w = key_path(where, "inputs")
    inputs = p["inputs"]
    if not inputs:
        raise fail(inputs_w, "map at least one image variable to a plant output")
    for var, out in inputs.items():
        if var not in names:
            raise fail(key_path(inputs_w, var), f"no image variable {var!r} is declared")
        if image.declaration(var).direction == "output":
            raise fail(key_path(inputs_w, var), f"image variable {var!r} is an output")
        if out not in plant.outputs:
            raise fail(key_path(inputs_w, var), f"plant has no output {out!r} "
                                                f"(outputs: {', '.join(plant.outputs)})")
    outputs_w = key_path(where, "outputs")
    outputs = p["outputs"]
    if len(outputs) != 1 or list(outputs.values()) != ["u"]:
        raise fail(outputs_w, f"must map exactly one image variable to the plant input 'u', "
                              f"got {outputs!r}")
    (u_var,) = outputs
    if u_var not in names:
        raise fail(key_path(outputs_w, u_var), f"no image variable {u_var!r} is declared")
    if image.declaration(u_var).type not in ("REAL", "LREAL"):
        raise fail(key_path(outputs_w, u_var), f"image variable {u_var!r} must be REAL")
    return SimPlantDriver(plant, inputs, u_var, p["load"], u0_mode=p["u0"],
                          max_steps=p["max_steps"])


__all__ = ["SimPlantDriver", "SIM_PLANT_PARAMS", "make_sim_plant"]
