"""The notebook API: ``autotune(process_or_config, design="Rel2Ch2") -> AutotuneResult``.

It runs the soft-PLC itself (simulated time, the executor and the autotuner block as a
deployed controller runs them) and identifies the experiment's record::

    >>> from plc_runtime import autotune
    >>> res = autotune(([1.0], [10.0, 1.0], 2.0), design="Rel2Ch2", seed=1)
    >>> res.best in res.models
    True
    >>> round(res.models["fotd"].delay, 0)
    2.0
    >>> res.tuning["pi"].K > 0
    True

``process_or_config`` is a process or a whole configuration:

- a process: ``(num, den)`` or ``(num, den, delay)`` (polynomials in descending powers of
  s, delay in s), a mapping ``{"num", "den", "delay"}``, a ``plant_sim.LTIProcess``, or
  an ``int``: the index of a process of the AMIGO test batch.  The experiment is the
  ``experiment`` program: open loop from the operating point ``u0``, the scan interval
  ``h`` (default T_u/100 on the 1-2-5 grid), measurement noise ``noise_sigma``;
- a configuration (a YAML path or a mapping with ``tasks``) whose tasks hold an
  ``autotune_session`` or ``experiment`` program; it runs as ``softplc run`` would (its
  ``runtime.out``, if any, gets the report files).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from identification.api import Identification, ModelFit, Tuning, identify
from identification.result import IdentifyResult

__all__ = ["AutotuneResult", "autotune"]


@dataclass(frozen=True)
class AutotuneResult:
    """The outcome of ``autotune``.

    ``experiment``: the record (dict of lists ``t, u, y, yf, phase`` and ``meta``);
    ``models``: the identified ``ModelFit`` by kind; ``best``: the chosen kind;
    ``tuning``: ``"pi"``/``"pid"`` → ``Tuning`` of the best model; ``report``: the full
    result dict (what ``result.json`` holds); ``identification``: the ``Identification``
    when it was computed here (a process), else None."""

    experiment: dict[str, Any]
    models: dict[str, ModelFit]
    best: str
    tuning: dict[str, Tuning]
    report: dict[str, Any]
    identification: Identification | None = field(default=None, repr=False)

    def plot(self, path: str | os.PathLike[str] = "autotune.png") -> str:
        """Save the experiment figure (y, filtered y, hysteresis, u, phases) as a PNG."""
        from plc_runtime.programs.figures import plot_experiment

        meta = self.experiment.get("meta", {})
        plot_experiment(self.experiment, _path(path),
                        title=f"Autotuner experiment ({meta.get('design', '')})")
        return os.fspath(path)


def autotune(process_or_config: Any, design: str = "Rel2Ch2", *, h: float | None = None,
             u0: float = 0.0, noise_sigma: float = 0.0, seed: int = 0,
             relay_amplitude: float = 1.0, max_time: float | None = None,
             **autotune_options: Any) -> AutotuneResult:
    """Run the autotuner's experiment in the soft-PLC and identify and tune from it.

    ``design``: ``RelNChx`` (e.g. ``Rel2Ch2``, ``Rel3Ch0``) or ``RelAuto``;
    ``autotune_options``: further inputs of the ``Autotuner`` block (``gamma``,
    ``noise_samples``, ``y_min``...).  Raises ``ConfigError`` for a configuration that
    is not valid and ``RuntimeError`` when the experiment aborted."""
    if isinstance(process_or_config, (str, os.PathLike)) or (
            isinstance(process_or_config, Mapping) and "tasks" in process_or_config):
        return _run_configuration(process_or_config)
    return _run_process(process_or_config, design, h=h, u0=u0, noise_sigma=noise_sigma,
                        seed=seed, relay_amplitude=relay_amplitude, max_time=max_time,
                        options=autotune_options)


def _process(spec: Any) -> tuple[list[float], list[float], float, dict[str, Any]]:
    """(num, den, delay, plant config) of a process given in one of the accepted forms."""
    from plant_sim import LTIProcess, batch_entry

    if isinstance(spec, int) and not isinstance(spec, bool):
        entry = batch_entry(spec)
        return list(entry.num), list(entry.den), float(entry.delay), {"type": "batch",
                                                                      "index": spec}
    if isinstance(spec, LTIProcess):
        num, den, delay = list(spec.num), list(spec.den), float(spec.delay)
    elif isinstance(spec, Mapping):
        num, den, delay = list(spec["num"]), list(spec["den"]), float(spec.get("delay", 0.0))
    elif isinstance(spec, Sequence) and len(spec) in (2, 3):
        num, den = list(spec[0]), list(spec[1])
        delay = float(spec[2]) if len(spec) == 3 else 0.0
    else:
        raise TypeError("autotune: give (num, den[, delay]), {num, den, delay}, an "
                        f"LTIProcess, a batch index or a configuration, not {spec!r}")
    return num, den, delay, {"type": "tf", "num": num, "den": den, "delay": delay}


def _run_process(spec: Any, design: str, *, h: float | None, u0: float, noise_sigma: float,
                 seed: int, relay_amplitude: float, max_time: float | None,
                 options: dict[str, Any]) -> AutotuneResult:
    from plant_sim import suggested_h
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import parse_config

    num, den, delay, plant = _process(spec)
    if h is None:
        h = suggested_h(_ultimate_period(num, den, delay))
    plant["noise_sigma"] = noise_sigma
    autotune_cfg = {"design": design, "relay_amplitude": relay_amplitude, **options}
    if max_time is None:
        max_time = 20000.0 * h
    cfg = parse_config({
        "runtime": {"clock": "sim", "duration": max_time, "seed": seed, "handoff": "none"},
        "image": [{"name": "y", "type": "REAL", "direction": "input", "initial": 0.0},
                  {"name": "u", "type": "REAL", "direction": "output", "initial": u0,
                   "safe": u0}],
        "io": [{"type": "sim_plant", "inputs": {"y": "y"}, "outputs": {"u": "u"},
                "u0": "image", "plant": plant}],
        "tasks": [{"name": "tune", "interval": h, "programs": [
            {"type": "experiment", "pv": "y", "cv": "u", "u0": u0, "autotune": autotune_cfg,
             "true_model": [num, den, delay]}]}],
    }, source="autotune()")
    executor = build_executor(cfg)
    executor.run()
    program = executor.tasks[0].programs[0]
    experiment = getattr(program, "experiment", None)
    tuner = getattr(program, "tuner", None)
    if experiment is None or (tuner is not None and tuner.aborted):
        reason = getattr(tuner, "abort_reason", "") or "no experiment within max_time"
        raise RuntimeError(f"autotune: the experiment did not complete: {reason}")
    ident = identify(experiment, true_model=(num, den, delay))
    return AutotuneResult(experiment=experiment, models=ident.models, best=ident.best,
                          tuning=ident.tuning, report=ident.result, identification=ident)


def _ultimate_period(num: list[float], den: list[float], delay: float) -> float:
    """T_u = 2π/ω_u of the process (inf when the phase never reaches −π)."""
    import math

    from plant_sim import LTIProcess

    _, wu = LTIProcess(num, den, delay).ultimate()
    return 2.0 * math.pi / wu if 0.0 < wu < math.inf else math.inf


def _run_configuration(source: Any) -> AutotuneResult:
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import load_config, parse_config
    from plc_runtime.programs.autotune import AutotuneSession, ExperimentRun

    cfg = (load_config(source) if isinstance(source, (str, os.PathLike))
           else parse_config(dict(source), source="autotune()"))
    executor = build_executor(cfg)
    executor.run()
    programs = [p for t in executor.tasks for p in t.programs]
    for p in programs:
        if isinstance(p, AutotuneSession):
            report = p.report()
            return _from_report(p.experiments.get("new") or {}, report)
    for p in programs:
        if isinstance(p, ExperimentRun) and p.experiment is not None:
            ident = identify(p.experiment, true_model=p.true_model)
            return AutotuneResult(experiment=p.experiment, models=ident.models,
                                  best=ident.best, tuning=ident.tuning, report=ident.result,
                                  identification=ident)
    raise RuntimeError("autotune: the configuration has no autotune_session or experiment "
                       "program that produced an experiment")


def _from_report(experiment: dict[str, Any], report: dict[str, Any]) -> AutotuneResult:
    answer = IdentifyResult.from_dict(report)
    suggested = answer.tuning
    tuning = {n: t for n in ("pi", "pid")
              if suggested is not None and (t := suggested.get(n)) is not None}
    return AutotuneResult(experiment=experiment, models=dict(answer.models),
                          best=answer.best or "", tuning=tuning, report=report)


def _path(path: str | os.PathLike[str]) -> Any:
    from pathlib import Path

    return Path(path)
