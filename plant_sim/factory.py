"""Simulated plants built from configuration: ``make_plant(config, h, seed) -> SimPlant``.

Configuration (the ``plant:`` section of a YAML file, already loaded into a dict)::

    {type: tf, num: [1], den: [10, 1], delay: 1.5}
    {type: batch, index: 41}
    {type: double_tank, operating_level: 0.15}         # or u0: 9.0 (pump volts)
         # optional tank keys: tank_diameter, outlet_diameter_upper, outlet_diameter_lower,
         # pump_gain, v_max, height, g, substeps  (SI units, see plant_sim.double_tank)

Common keys: ``u0`` (operating-point input; default 0, or from ``operating_level``),
``noise_sigma`` (σ of white measurement noise, a number or ``{output: σ}``), ``drift``
(units per second, number or per output), ``load_steps: [{t: s, value: v}, ...]`` (steps
that add up; see ``plant_sim.noise``).  An unknown key or a wrong type raises ``ValueError``
naming the key and the reason, e.g. ``plant.noise_sigma: must be a number ≥ 0, got 'abc'``.

Load units: for ``tf``/``batch`` the load is an input disturbance added to u (input units);
for ``double_tank`` it is a flow into the lower tank in m³/s (negative = out).

Bad input policy: ``SimPlant.step`` with a NaN/infinite u or load raises ``ValueError``
and leaves the plant untouched (no state change, no time advance, no noise drawn); the
driver decides (count it, hold the last good input).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from plant_sim.batch import batch_entry
from plant_sim.double_tank import DoubleTank
from plant_sim.lti import LTIProcess
from plant_sim.noise import LoadSteps, MeasurementNoise

TFModel = tuple[tuple[float, ...], tuple[float, ...], float]

_COMMON = {"type", "u0", "noise_sigma", "drift", "load_steps"}
_TYPE_KEYS = {
    "tf": {"num", "den", "delay"},
    "batch": {"index"},
    "double_tank": {"operating_level", "tank_diameter", "outlet_diameter_upper",
                    "outlet_diameter_lower", "pump_gain", "v_max", "height", "g", "substeps"},
}


class SimPlant:
    """A simulated plant as the PLC sees it: inputs in, measured outputs out, stepped by h.

    ``outputs``: names, the first is the controlled one; ``inputs``: ``("u",)``;
    ``u0``: the operating point's input; ``time``: seconds since the last reset.
    """

    inputs: tuple[str, ...] = ("u",)
    outputs: tuple[str, ...] = ("y",)

    def __init__(self, h: float, u0: float, noise: MeasurementNoise, loads: LoadSteps) -> None:
        self.h = float(h)
        self.u0 = float(u0)
        self.noise = noise
        self.loads = loads
        self._k = 0
        self._measured: dict[str, float] = {}

    @property
    def time(self) -> float:
        return self._k * self.h

    # subclasses: _core_reset(u0), _core_step(u, load), true_values(), true_model()
    def _core_reset(self, u0: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _core_step(self, u: float, load: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def true_values(self) -> dict[str, float]:  # pragma: no cover - abstract
        """The noise-free outputs now."""
        raise NotImplementedError

    def true_model(self, output: str | None = None) -> TFModel:  # pragma: no cover
        """(num, den, delay) from u to ``output`` (default: the controlled one)."""
        raise NotImplementedError

    def _check_output(self, output: str | None) -> str:
        if output is None:
            return self.outputs[0]
        if output not in self.outputs:
            raise ValueError(f"unknown output {output!r} (outputs: {list(self.outputs)})")
        return output

    def reset(self, u0: float | None = None) -> dict[str, float]:
        """Back to time 0 at the steady state of u0 (default: the operating point ``u0``).

        A given u0 becomes the new operating point.  The noise is re-seeded.  Returns the
        measured outputs at time 0.
        """
        if u0 is not None:
            if not _finite(u0):
                raise ValueError(f"reset: u0 must be a finite number, got {u0!r}")
            self.u0 = float(u0)
        self._core_reset(self.u0)
        self._k = 0
        self.noise.reset()
        self._measured = self.noise.apply(self.true_values(), 0.0)
        return dict(self._measured)

    def step(self, u: float, load: float = 0.0) -> dict[str, float]:
        """Hold u over [t, t+h) (plus the configured load steps and ``load``); measure at t+h."""
        if not (_finite(u) and _finite(load)):
            raise ValueError(f"SimPlant.step: u and load must be finite numbers, got {u!r}, "
                             f"{load!r} (plant left unchanged)")
        total = self.loads.value_at(self.time, self.h) + load
        self._core_step(float(u), total)
        self._k += 1
        self._measured = self.noise.apply(self.true_values(), self.time)
        return dict(self._measured)

    def measured(self) -> dict[str, float]:
        """The latest measured outputs (from the last step or reset)."""
        return dict(self._measured)


class LTIPlant(SimPlant):
    """An ``LTIProcess`` with an input load disturbance: y = P·(u + load)."""

    outputs: tuple[str, ...] = ("y",)

    def __init__(self, process: LTIProcess, u0: float, noise: MeasurementNoise,
                 loads: LoadSteps, model: TFModel | None = None) -> None:
        super().__init__(process.h, u0, noise, loads)
        self.process = process
        self._model = model or (process.num, process.den, process.delay)
        self.reset()

    def _core_reset(self, u0: float) -> None:
        self.process.reset(u0 + self.loads.value_at(0.0, self.h))

    def _core_step(self, u: float, load: float) -> None:
        self.process.step(u + load)

    def true_values(self) -> dict[str, float]:
        return {"y": self.process.output}

    def true_model(self, output: str | None = None) -> TFModel:
        """The model as configured (coefficients as given, e.g. the batch entry's)."""
        self._check_output(output)
        return self._model


class TankPlant(SimPlant):
    """The nonlinear ``DoubleTank``; the lower tank's level is the controlled output."""

    outputs = ("level_lower", "level_upper")

    def __init__(self, tank: DoubleTank, u0: float, noise: MeasurementNoise,
                 loads: LoadSteps) -> None:
        super().__init__(tank.h, u0, noise, loads)
        self.tank = tank
        self.reset()

    def _core_reset(self, u0: float) -> None:
        self.tank.reset(u0, self.loads.value_at(0.0, self.h))

    def _core_step(self, u: float, load: float) -> None:
        self.tank.step(u, load)

    def true_values(self) -> dict[str, float]:
        lv = self.tank.levels
        return {"level_lower": lv.lower, "level_upper": lv.upper}

    def true_model(self, output: str | None = None) -> TFModel:
        """Linearised at the operating point u0 (exact for small deviations)."""
        load0 = self.loads.value_at(0.0, self.h)
        return self.tank.linearise(self.u0, load0)[self._check_output(output)]


# --------------------------------------------------------------------- validation helpers
def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


MAX_MAGNITUDE = 1e12
"""Largest |σ| or |drift| accepted: beyond it no measurement means anything (and 1e308
overflowed the I/O node's frame encoder at run time)."""


def _finite(v: Any, limit: float = math.inf) -> bool:
    """A finite number of magnitude <= ``limit`` (a 400-digit int is refused, not an
    OverflowError)."""
    if not _is_number(v):
        return False
    try:
        x = float(v)
    except OverflowError:
        return False
    return math.isfinite(x) and abs(x) <= limit


def _number(cfg: Mapping[str, Any], key: str, where: str, default: Any = None, *,
            minimum: float | None = None, strict: bool = False) -> Any:
    if key not in cfg:
        if default is ...:
            raise ValueError(f"{where}.{key}: required")
        return default
    v = cfg[key]
    bound = "" if minimum is None else f" {'>' if strict else '≥'} {minimum:g}"
    if not _finite(v) or (
            minimum is not None and (v <= minimum if strict else v < minimum)):
        raise ValueError(f"{where}.{key}: must be a number{bound}, got {v!r}")
    return float(v)


def _per_output(cfg: Mapping[str, Any], key: str, where: str, outputs: tuple[str, ...],
                nonneg: bool) -> float | dict[str, float]:
    v = cfg.get(key, 0.0)
    bound = " ≥ 0" if nonneg else ""
    if isinstance(v, Mapping):
        out = {}
        for name, x in v.items():
            if name not in outputs:
                raise ValueError(f"{where}.{key}.{name}: unknown output (outputs: "
                                 f"{', '.join(outputs)})")
            if not _finite(x, MAX_MAGNITUDE) or (nonneg and x < 0):
                raise ValueError(f"{where}.{key}.{name}: must be a number{bound}, at most "
                                 f"{MAX_MAGNITUDE:g} in size, got {_short(x)}")
            out[name] = float(x)
        return out
    if not _finite(v, MAX_MAGNITUDE) or (nonneg and v < 0):
        raise ValueError(f"{where}.{key}: must be a number{bound} (or a mapping output → "
                         f"number), at most {MAX_MAGNITUDE:g} in size, got {_short(v)}")
    return float(v)


def _load_steps(cfg: Mapping[str, Any], where: str) -> LoadSteps:
    raw = cfg.get("load_steps", [])
    if not isinstance(raw, list | tuple):
        raise ValueError(f"{where}.load_steps: must be a list of {{t, value}}, got {raw!r}")
    steps = []
    for i, item in enumerate(raw):
        w = f"{where}.load_steps[{i}]"
        if not isinstance(item, Mapping):
            raise ValueError(f"{w}: must be a mapping {{t, value}}, got {item!r}")
        extra = set(item) - {"t", "value"}
        if extra:
            raise ValueError(f"{w}.{sorted(extra)[0]}: unknown key (allowed: t, value)")
        steps.append((_number(item, "t", w, ..., minimum=0.0), _number(item, "value", w, ...)))
    return LoadSteps(steps)


def _coeffs(cfg: Mapping[str, Any], key: str, where: str) -> list[float]:
    if key not in cfg:
        raise ValueError(f"{where}.{key}: required (a list of coefficients, descending powers "
                         f"of s)")
    v = cfg[key]
    if _is_number(v):
        v = [v]
    if not isinstance(v, list | tuple) or not v or not all(
            _finite(c) for c in v):
        raise ValueError(f"{where}.{key}: must be a non-empty list of finite numbers, got {v!r}")
    return [float(c) for c in v]


@dataclass(frozen=True)
class PlantKey:
    """One key of the ``plant:`` section: the declaration its check and the generated
    configuration reference (docs/CONFIGURATION.md) share."""

    name: str
    kind: str            # number | integer | list | mapping
    default: Any
    units: str
    doc: str
    minimum: float | None = None
    strict: bool = False  # minimum excluded


REQUIRED_KEY = ...
COMMON_KEYS = (
    PlantKey("type", "string", REQUIRED_KEY, "", "tf | batch | double_tank"),
    PlantKey("u0", "number", None, "input units", "operating-point input (double_tank: "
             "or from operating_level)"),
    PlantKey("noise_sigma", "number | mapping", 0.0, "output units",
             "σ of white measurement noise, or {output: σ}", 0.0),
    PlantKey("drift", "number | mapping", 0.0, "output units/s", "drift, or {output: rate}"),
    PlantKey("load_steps", "list", [], "", "[{t: s, value: v}, ...]: load steps that add up "
             "(tf/batch: added to u; double_tank: m³/s into the lower tank)"),
)
TYPE_KEYS_DECLARED = {
    "tf": (PlantKey("num", "list", REQUIRED_KEY, "", "numerator, descending powers of s"),
           PlantKey("den", "list", REQUIRED_KEY, "", "denominator, descending powers of s"),
           PlantKey("delay", "number", 0.0, "s", "dead time", 0.0)),
    "batch": (PlantKey("index", "integer", REQUIRED_KEY, "", "AMIGO test batch entry 1..133"),),
    "double_tank": (
        PlantKey("operating_level", "number", None, "m", "lower-tank level at the operating "
                 "point (or give u0)", 0.0, True),
        *(PlantKey(k, "number", None, u, d, 0.0, True) for k, u, d in (
            ("tank_diameter", "m", "diameter of both tanks"),
            ("outlet_diameter_upper", "m", "upper outlet diameter"),
            ("outlet_diameter_lower", "m", "lower outlet diameter"),
            ("pump_gain", "m³/(s·V)", "pump flow per volt"),
            ("v_max", "V", "pump saturation"),
            ("height", "m", "tank height (level limit)"),
            ("g", "m/s²", "gravity"))),
        PlantKey("substeps", "integer", None, "", "ODE substeps per h (≥ 1)", 1.0)),
}
"""Every key of every plant type (plus COMMON_KEYS), as documented."""


def _check_common(config: Any, h: Any, seed: Any, where: str) -> str:
    """The checks every plant type shares; returns the type."""
    if not isinstance(config, Mapping):
        raise ValueError(f"{where}: must be a mapping with a 'type', got {config!r}")
    if not _finite(h) or h <= 0:
        raise ValueError(f"{where}: sample period h must be a number > 0, got {h!r}")
    kind = config.get("type")
    if not isinstance(kind, str) or kind not in _TYPE_KEYS:
        raise ValueError(f"{where}.type: must be one of {', '.join(_TYPE_KEYS)}, got "
                         f"{_short(kind)}")
    allowed = _COMMON | _TYPE_KEYS[kind]
    for key in config:
        if key not in allowed:
            name = key if isinstance(key, str) and len(key) <= 40 else _short(key, 40)
            raise ValueError(f"{where}.{name}: unknown key for type {kind} "
                             f"(allowed: {', '.join(sorted(allowed))})")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ValueError(f"{where}: seed must be an integer, got {seed!r}")
    return kind


def _short(v: Any, limit: int = 60) -> str:
    r = repr(v)
    return r if len(r) <= limit else r[:limit] + "..."


def _noise(config: Mapping[str, Any], where: str, outputs: tuple[str, ...],
           seed: int) -> MeasurementNoise:
    return MeasurementNoise(outputs, _per_output(config, "noise_sigma", where, outputs, True),
                            _per_output(config, "drift", where, outputs, False), seed)


def _make_lti(config: Mapping[str, Any], kind: str, h: float, seed: int, where: str,
              loads: LoadSteps, u0: float | None) -> LTIPlant:
    """A ``tf`` or ``batch`` plant."""
    if kind == "tf":
        num = _coeffs(config, "num", where)
        den = _coeffs(config, "den", where)
        delay = _number(config, "delay", where, 0.0, minimum=0.0)
        try:
            proc = LTIProcess(num, den, delay, h)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise ValueError(f"{where}: {exc}") from exc
        model: TFModel = (tuple(num), tuple(den), delay)
    else:
        idx = config.get("index")
        if not isinstance(idx, int) or isinstance(idx, bool) or not 1 <= idx <= 133:
            raise ValueError(f"{where}.index: must be an integer in 1..133, got {_short(idx)}")
        entry = batch_entry(idx)
        proc = entry.process(h)
        model = (entry.num, entry.den, entry.delay)
    noise = _noise(config, where, LTIPlant.outputs, seed)
    return LTIPlant(proc, 0.0 if u0 is None else u0, noise, loads, model)


def _tank_params(config: Mapping[str, Any], where: str) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for key in ("tank_diameter", "outlet_diameter_upper", "outlet_diameter_lower",
                "pump_gain", "v_max", "height", "g"):
        if key in config:
            params[key] = _number(config, key, where, minimum=0.0, strict=True)
    if "substeps" in config:
        s = config["substeps"]
        if not isinstance(s, int) or isinstance(s, bool) or not 1 <= s <= 100_000:
            raise ValueError(f"{where}.substeps: must be an integer in 1..100000, got "
                             f"{_short(s)}")
        params["substeps"] = s
    return params


def _make_tank(config: Mapping[str, Any], h: float, seed: int, where: str,
               loads: LoadSteps, u0: float | None) -> TankPlant:
    """A ``double_tank`` plant at its operating point (operating_level or u0)."""
    try:
        tank = DoubleTank(h, **_tank_params(config, where))
    except (ValueError, OverflowError, ZeroDivisionError) as exc:
        raise ValueError(f"{where}: {exc}") from exc
    level = _number(config, "operating_level", where, None, minimum=0.0, strict=True)
    if level is not None and u0 is not None:
        raise ValueError(f"{where}.operating_level: give either operating_level or u0, not both")
    if level is not None:
        try:
            u0 = tank.voltage_for_level(level)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise ValueError(f"{where}.{exc}") from exc
    if u0 is None:
        raise ValueError(f"{where}: double_tank needs operating_level (m, lower tank) or u0 (V)")
    if not 0.0 < u0 < tank.v_max:
        raise ValueError(f"{where}.u0: must be a pump voltage in (0, {tank.v_max:g}) V, "
                         f"got {u0!r}")
    return TankPlant(tank, u0, _noise(config, where, TankPlant.outputs, seed), loads)


def make_plant(config: Mapping[str, Any], h: float, seed: int = 0,
               where: str = "plant") -> SimPlant:
    """Build the simulated plant a configuration names (see the module docstring).

    ``where`` prefixes the key names in error messages.  Raises ``ValueError``.
    """
    kind = _check_common(config, h, seed, where)
    loads = _load_steps(config, where)
    u0 = _number(config, "u0", where, None)
    if kind in ("tf", "batch"):
        return _make_lti(config, kind, h, seed, where, loads, u0)
    return _make_tank(config, h, seed, where, loads, u0)


__all__ = ["SimPlant", "LTIPlant", "TankPlant", "MAX_MAGNITUDE", "PlantKey",
           "REQUIRED_KEY", "COMMON_KEYS", "TYPE_KEYS_DECLARED", "make_plant"]
