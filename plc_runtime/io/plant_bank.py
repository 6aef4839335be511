"""Driver type ``plant_bank``: many simulated processes stepped together as arrays.

Configuration (an ``io:`` entry)::

    - type: plant_bank
      h: 0.1                       # plant step (s); default the task interval; divides it
      noise_sigma: 0.0             # measurement noise on every y (one seeded draw a step)
      defaults: {num: [1.0], den: [20.0, 1.0], delay: 2.0}
      plants:
        - {y: T101, u: V101}                       # the defaults' process
        - {y: T102, u: V102, den: [5.0, 1.0], delay: 0.5}

Every plant is an LTI process with delay (:class:`plant_sim.bank.LTIBank`; all of one
order), from its ``u`` image variable (an output) to its ``y`` variable. Timing and the
bad-value policy are the ``sim_plant`` driver's: at ``latch_inputs`` the bank is advanced
with the u published in the previous scan until its time reaches the task's (one step when
dt = h), and the measurements are written; the first scan resets every plant to the
steady state of its u variable's current value. A non-finite u is not applied: that plant
keeps its last good input (``bad_outputs`` counts it). The scan never sees an exception.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from plc_runtime.config.schema import REQUIRED, Key, Section, declare, fail, key_path, show
from plc_runtime.core.image import ProcessImage, RealBlock
from plc_runtime.core.program import IODriver
from plc_runtime.io.sim_plant import steps_due

_REAL = ("REAL", "LREAL")

PLANT = Section("plant_bank plant", (
    Key("y", "var", None, "image variable the process output goes to (REAL)", types=_REAL,
        allow_none=True),
    Key("u", "var", None, "image variable the process input comes from (REAL)",
        types=_REAL, allow_none=True),
    Key("num", "list", None, "numerator, descending powers of s", item="number",
        min_items=1, allow_none=True),
    Key("den", "list", None, "denominator, descending powers of s", item="number",
        min_items=1, allow_none=True),
    Key("delay", "number", None, "dead time", units="s", min=0.0, max=1e6,
        allow_none=True),
), doc="One process of a plant_bank; num, den and delay may come from defaults.")

DEFAULTS = Section("plant_bank defaults", tuple(PLANT.key(k) for k in ("num", "den", "delay")),
                   doc="num, den and delay for every plant of the bank that does not set them.")

PLANT_BANK_PARAMS = declare("driver plant_bank", Section("plant_bank", (
    Key("plants", "list", REQUIRED, "one mapping per process (see plant_bank plant)",
        min_items=1),
    Key("defaults", "mapping", None, "num, den, delay for every plant that does not set them "
        "(see plant_bank plant)", section=DEFAULTS, allow_none=True),
    Key("h", "number", None, "plant step; default the task interval", units="s", gt=0.0,
        allow_none=True),
    Key("noise_sigma", "number", 0.0, "measurement noise standard deviation", min=0.0),
    Key("max_steps", "integer", 10_000, "steps at most per scan (more are dropped)", min=1),
), doc="Many LTI processes with delay stepped together as arrays."))
declare("driver plant_bank plant", PLANT)


class PlantBankDriver(IODriver):
    """Binds an LTIBank's outputs to image inputs and its inputs to image outputs."""

    def __init__(self, bank: Any, y_block: RealBlock, u_block: RealBlock,
                 max_steps: int = 10_000, name: str = "plant_bank") -> None:
        self.bank = bank
        self.name = name
        self._y, self._u_block = y_block, u_block
        self.max_steps = max_steps
        self.h_ns = round(bank.h * 1e9)
        self._k = 0
        self._u = np.zeros(bank.n)
        self._started = False
        self.counts = {"steps": 0, "steps_dropped": 0, "bad_outputs": 0}

    def open(self) -> None:
        self._started = False
        self._k = 0

    def latch_inputs(self, image: ProcessImage, now: float, dt: float) -> None:
        if not self._started:
            self._started = True
            u0 = self._u_block.read()
            bad = ~np.isfinite(u0)
            self.counts["bad_outputs"] += int(bad.sum())
            self._u = np.where(bad, 0.0, u0)
            self._k = 0
            self._y.write(self.bank.reset(self._u))
            return
        target, n, dropped = steps_due(now, self._k, self.h_ns, self.max_steps)
        if n <= 0:
            return
        self.counts["steps_dropped"] += dropped
        for _ in range(n):
            y = self.bank.step(self._u)
        self._k = target
        self.counts["steps"] += n
        self._y.write(y)

    def publish_outputs(self, image: ProcessImage, now: float) -> None:
        u = self._u_block.read()
        good = np.isfinite(u)
        if good.all():
            self._u = u
        else:
            self.counts["bad_outputs"] += int((~good).sum())
            self._u = np.where(good, u, self._u)

    def diagnostics(self) -> dict[str, Any]:
        return dict(self.counts, plants=self.bank.n)


def _plants(p: dict[str, Any], where: str, image: Any) -> list[dict[str, Any]]:
    defaults = {k: v for k, v in (p["defaults"] or {}).items() if v is not None}
    plants = []
    pw = key_path(where, "plants")
    for i, entry in enumerate(p["plants"]):
        at = key_path(pw, i)
        if not isinstance(entry, dict):
            raise fail(at, f"must be a mapping (y, u, num, den, delay), got {show(entry)}")
        plant = PLANT.check({**defaults, **entry}, at, image)
        for key in ("y", "u", "num", "den"):
            if plant[key] is None:
                raise fail(key_path(at, key), "missing required key (here or in defaults)")
        plant["delay"] = plant["delay"] or 0.0
        plants.append(plant)
    return plants


def make_plant_bank(params: dict[str, Any], where: str, build: Any) -> PlantBankDriver:
    """Registry factory of driver type ``plant_bank`` (see the module docstring)."""
    p = PLANT_BANK_PARAMS.check(params, where, build.image)
    plants = _plants(p, where, build.image)
    h = p["h"] if p["h"] is not None else build.interval
    interval_ns, h_ns = round(build.interval * 1e9), round(float(h) * 1e9)
    if h_ns <= 0 or interval_ns % h_ns:
        raise fail(key_path(where, "h"), f"plant step {h} s must divide the task interval "
                                         f"{build.interval} s")
    from plant_sim.bank import LTIBank

    try:
        bank = LTIBank([(q["num"], q["den"], q["delay"]) for q in plants], float(h),
                       p["noise_sigma"], seed=build.seed)
    except ValueError as exc:
        raise fail(key_path(where, "plants"), str(exc)) from exc
    image = build.image
    return PlantBankDriver(bank, image.real_block([q["y"] for q in plants]),
                           image.real_block([q["u"] for q in plants]),
                           max_steps=p["max_steps"])


__all__ = ["PlantBankDriver", "make_plant_bank"]
