"""The ``autotune_session`` configuration: every key declared once, and the relations.

Each key is declared here through the schema (``declare``/``Section``: docs/CONFIGURATION.md
is generated from these declarations); :func:`make_autotune_session` checks an entry
against them and then the relations between keys (limits ordered, the set point inside
the experiment's bounds, RelAuto-only keys, a confirm variable for ``apply: confirm``), so
that a configuration the blocks would reject 1,200 s into the run is refused at start
with one line ``FILE:key.path: reason``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from function_blocks.sequencer import NOISE_MIN_DEFAULT, RAMP_HIT_DEFAULT, Design
from plc_runtime.config.schema import REQUIRED, Key, Section, declare, fail, key_path
from plc_runtime.programs.autotune.params import RELAUTO_ONLY, SessionParams
from plc_runtime.programs.autotune.session import AutotuneSession

PID_PARAMS = declare("program autotune_session.pid", Section("pid", (
    Key("K", "number", REQUIRED, "proportional gain (the current, \"old\" parameters)",
        min=0.0, max=1e12),
    Key("Ti", "number", REQUIRED, "integral time", units="s", gt=0.0, max=1e12),
    Key("Td", "number", 0.0, "derivative time", units="s", min=0.0, max=1e12),
    Key("b", "number", 1.0, "set-point weight of the P part", min=0.0, max=1e3),
    Key("u_min", "number", -math.inf, "output lower limit (omitted: none)", min=-1e300),
    Key("u_max", "number", math.inf, "output upper limit, > u_min (omitted: none)",
        max=1e300),
), doc="The PID's parameters before tuning."))

AUTOTUNE_PARAMS = declare("program autotune_session.autotune", Section("autotune", (
    Key("design", "string", "Rel2Ch2", "experiment: Rel<switches>Ch<chirp periods>"),
    Key("relay_amplitude", "number", 1.0, "relay step Δu", units="cv units", gt=0.0,
        max=1e12),
    Key("gamma", "number", 2.0, "asymmetry: the low level is u0 - γ·Δu", gt=0.0, max=1e6),
    Key("noise_samples", "integer", 100, "samples of the noise phase", min=3, max=10**7),
    Key("hysteresis_factor", "number", 3.0, "relay hysteresis ε = k·σ_noise", min=0.0,
        max=1e6),
    Key("y_min", "number", -math.inf, "abort the experiment below (omitted: none)",
        units="pv units", min=-1e300),
    Key("y_max", "number", math.inf, "abort the experiment above, > y_min (omitted: none)",
        units="pv units", max=1e300),
    Key("timeout", "number", math.inf, "abort an experiment longer than this (omitted: "
        "none)", units="s", gt=0.0, max=1e9),
    Key("direction", "string", "direct", "direct: u up makes y go up",
        choices=("direct", "reverse")),
    Key("noise_min", "integer", NOISE_MIN_DEFAULT, "statistical stop of the noise phase "
        "from this many samples on (>= 3, <= noise_samples; omitted: the block's default, "
        "at most noise_samples); 0: the fixed length noise_samples", min=0, max=10**7),
    Key("ramp_time", "number", None, "exponential start A0 → Δu (omitted: the noise "
        "phase's duration; 0: none)", units="s", min=0.0, max=1e9),
    Key("ramp_hit_samples", "integer", RAMP_HIT_DEFAULT, "the exponential start's hit (the "
        "freeze of Δu_eff): m consecutive samples of the raw deviation beyond ε hold the "
        "ramp, m back inside release it; 0: the hit is the switch on the low-passed signal",
        min=0, max=1000),
    Key("x", "number", 0.01, "low-pass filter parameter σ_des²/σ_η²", gt=0.0, max=1.0),
    Key("min_hysteresis", "number", 0.0, "floor of the relay hysteresis ε",
        units="pv units", min=0.0, max=1e12),
    Key("first_level", "string", "auto", "the relay's first level (the ramp's): high "
        "u0 + Δu, low u0 - γ·Δu; auto: high, but low when the chirp starts at an even "
        "switch N (the level before the chirp is then the high one)",
        choices=("auto", "high", "low")),
    Key("chirp_at", "string", "crossing", "the chirp starts at crossing N+1 (after the "
        "last level's response) or at switch N (in place of that level: shorter, a worse "
        "model)", choices=("crossing", "switch")),
    Key("auto_max_switches", "integer", 6, "RelAuto: end at crossing max + 1 when no "
        "checkpoint was certain", min=1, max=1000),
    Key("auto_time_limit", "number", None, "RelAuto: end at the first crossing after this "
        "experiment time when no checkpoint was certain (omitted: none)", units="s",
        gt=0.0, max=1e9),
), doc="The next-generation relay experiment. design RelAuto keeps relaying and hands "
       "the record so far to the identification worker at every checkpoint (without "
       "waiting); it stops when the worker reports the tuning certain (the suggested PI's "
       "worst M_s over the model's uncertainty set <= the session's tuning_threshold_ms), "
       "at auto_time_limit or at auto_max_switches."))

VALIDATION_PARAMS = declare("program autotune_session.validation", Section("validation", (
    Key("step", "number", 0.0, "set-point step at the window start", units="pv units",
        min=-1e12, max=1e12),
    Key("load", "number", 0.0, "load step in the second half", units="load units",
        min=-1e12, max=1e12),
    Key("window", "number", 100.0, "length of each half", units="s", min=0.0, max=1e7),
    Key("settle", "number", 50.0, "settling time before each validation", units="s",
        min=0.0, max=1e7),
), doc="Validation of each parameter set: IAE of a set-point step and a load step."))


UNITS_PARAMS = declare("program autotune_session.units", Section("units", (
    Key("pv", "string", "1", "unit of the process value (e.g. m)"),
    Key("cv", "string", "1", "unit of the controller output (e.g. V)"),
    Key("load", "string", "1", "unit of the load input (e.g. m3/s)"),
), doc="Units of the variables, for the report's tables and figures (1: none)."))

LOG_PARAMS = declare("program autotune_session.log", Section("log", (
    Key("file", "string", "experiment.blf", "the CAN-frame log's file name in runtime.out "
        "(python-can's logger for the extension); null: no log", allow_none=True),
    Key("bus", "any", False, "true: also publish the frames on the can_io driver's bus; "
        "a bus mapping {interface, channel, ...}: on that bus; false: the file only"),
), doc="The experiment recorded as CAN frames (configs/softplc.dbc) in a child process, "
       "off the scan: the log key is a file name, null (none) or this mapping. In "
       "simulated time the frames carry simulated timestamps."))

SESSION_PARAMS = declare("program autotune_session", Section("autotune_session", (
    Key("pv", "var", REQUIRED, "measured process value (REAL)"),
    Key("cv", "var", REQUIRED, "controller output to the plant (REAL)"),
    Key("load", "var", None, "load disturbance input of the plant (the validation's load "
        "step)"),
    Key("sensor_fault", "var", None, "BOOL: the I/O layer's sensor-fault flag"),
    Key("confirm", "var", None, "BOOL: the operator's confirmation when apply is confirm"),
    Key("setpoint", "number", REQUIRED, "the operating point r0 (inside autotune's "
        "(y_min, y_max))", units="pv units"),
    Key("pid", "mapping", REQUIRED, "the current (\"old\") PID parameters",
        section=PID_PARAMS),
    Key("autotune", "mapping", {}, "the relay experiment", section=AUTOTUNE_PARAMS),
    Key("validation", "mapping", {}, "the validation of each parameter set",
        section=VALIDATION_PARAMS),
    Key("apply", "string", "auto", "apply the suggested tuning at once, or on the "
        "operator's confirmation (a rising edge of the confirm variable, or the "
        "faceplate's accept) within confirm_timeout", choices=("auto", "confirm")),
    Key("confirm_timeout", "number", 600.0, "apply: confirm: no confirmation within this "
        "keeps the previous parameters", units="s", min=0.0),
    Key("start", "string", "auto", "start the experiment by itself, or wait (PID in AUTO) "
        "for the operator's start on the faceplate (docs/HMI.md)",
        choices=("auto", "operator")),
    Key("tuning", "string", "pi", "which suggestion to apply (the paper applies AMIGO PI)",
        choices=("pi", "pid")),
    Key("tuning_threshold_ms", "number", 2.0, "the tuning is certain when the suggested "
        "PI's worst M_s over the model's uncertainty set is at most this (result.json "
        "certainty.tuning; RelAuto stops on it)", gt=1.0, max=100.0),
    Key("classic", "bool", True, "also run the classic relay autotuner as the baseline"),
    Key("classic_rule", "string", "amigo", "the baseline's tuning rule from the ultimate "
        "point (amigo needs K_p; without it the block's Ziegler-Nichols result is used)",
        choices=("amigo", "zn")),
    Key("true_model", "any", "auto", "[num, den, delay]: the true process for the ν-gap; "
        "auto: from the sim_plant driver's plant, linearised; null: none"),
    Key("identify_timeout", "number", 600.0, "task time to wait for the worker's result; "
        "then the previous parameters stay (the worker may be down)", units="s", gt=0.0),
    Key("units", "mapping", {}, "units of pv, cv and load for the report",
        section=UNITS_PARAMS),
    Key("blocks", "string", "python", "the PID and Autotuner blocks: Python "
        "(function_blocks) or the compiled Structured Text sources (docs/ST.md); same "
        "behaviour, scan by scan", choices=("python", "st")),
    Key("log", "any", "experiment.blf", "the experiment as CAN frames: a file name in "
        "runtime.out, null (none) or a log mapping (program autotune_session.log)"),
), doc="The commissioning session: validate the old parameters, autotune, identify, "
       "apply, validate the new ones and compare with the classic relay autotuner "
       "(plc_runtime.programs.autotune)."))


def _check_pid(pid: dict[str, Any], pw: str) -> None:
    if not pid["u_min"] < pid["u_max"]:
        raise fail(key_path(pw, "u_max"), f"must be > u_min ({pid['u_min']:g}), got "
                                          f"{pid['u_max']:g}")


def _check_autotune(at: dict[str, Any], given: dict[str, Any], aw: str) -> None:
    """The relations inside ``autotune`` (``given``: the keys the entry wrote)."""
    try:
        design = Design.parse(at["design"])
    except ValueError as exc:
        raise fail(key_path(aw, "design"), str(exc)) from None
    for key in RELAUTO_ONLY:
        if key in given and not design.auto:
            raise fail(key_path(aw, key), f"applies to design RelAuto only (design is "
                                          f"{design})")
    if "noise_min" not in given:  # the block's default, never longer than the phase itself
        at["noise_min"] = min(at["noise_min"], at["noise_samples"])
    if at["noise_min"] and not 3 <= at["noise_min"] <= at["noise_samples"]:
        raise fail(key_path(aw, "noise_min"), f"must be 0 (fixed length) or between 3 and "
                                              f"noise_samples ({at['noise_samples']}), got "
                                              f"{at['noise_min']}")
    tl = at["auto_time_limit"]
    if tl is not None and tl >= at["timeout"]:
        raise fail(key_path(aw, "auto_time_limit"), f"must be < timeout ({at['timeout']:g} "
                                                    f"s: the experiment would abort first),"
                                                    f" got {tl:g}")
    if not at["y_min"] < at["y_max"]:
        raise fail(key_path(aw, "y_max"), f"must be > y_min ({at['y_min']:g}), got "
                                          f"{at['y_max']:g}")


def _check_true_model(true_model: Any, tw: str) -> None:
    if true_model != "auto" and true_model is not None:
        ok = (isinstance(true_model, list) and len(true_model) == 3
              and all(isinstance(c, list) for c in true_model[:2])
              and isinstance(true_model[2], (int, float)))
        if not ok:
            raise fail(tw, "must be [num, den, delay] (two lists and a number), 'auto' or null")


def check_session(params: dict[str, Any], where: str, image: Any = None) -> dict[str, Any]:
    """The entry checked against its declarations, then the relations between keys; the
    values with the defaults filled (``autotune`` also carries the PID's output limits)."""
    p = SESSION_PARAMS.check(params, where, image)
    pid, at = p["pid"], p["autotune"]
    _check_pid(pid, key_path(where, "pid"))
    given = params.get("autotune") or {}
    _check_autotune(at, given, key_path(where, "autotune"))
    setpoint = p["setpoint"]
    if not at["y_min"] < setpoint < at["y_max"]:
        raise fail(key_path(where, "setpoint"), f"must lie inside autotune's (y_min, y_max) "
                                                f"= ({at['y_min']:g}, {at['y_max']:g}), got "
                                                f"{setpoint:g}")
    at["u_min"], at["u_max"] = pid["u_min"], pid["u_max"]
    _check_true_model(p["true_model"], key_path(where, "true_model"))
    if p["apply"] == "confirm" and p["confirm"] is None:
        raise fail(key_path(where, "apply"), "'confirm' needs a 'confirm' BOOL variable "
                                             "(the operator's confirmation)")
    return p


def _log_option(value: Any, lw: str, build: Any) -> tuple[str | None, bool | dict[str, Any]]:
    """(file, bus) of the ``log`` key; bus true needs a can_io driver in the run."""
    from plc_runtime.io.can.recorder import parse_log_option

    if isinstance(value, dict):
        LOG_PARAMS.check(value, lw)
    log_name, log_bus = parse_log_option(value, lw)
    if log_bus is True and not any(d.type == "can_io" for d in
                                   getattr(build.config, "io", None) or []):
        raise fail(key_path(lw, "bus"), "true needs a can_io driver in the configuration "
                                        "(or give a bus mapping)")
    return log_name, log_bus


def make_autotune_session(params: dict[str, Any], where: str, build: Any) -> AutotuneSession:
    """The registered factory of ``autotune_session`` (see :data:`SESSION_PARAMS`)."""
    p = check_session(params, where, build.image)
    log_name, log_bus = _log_option(p["log"], key_path(where, "log"), build)
    out = getattr(build.runtime, "out", None)
    clock = getattr(build.runtime, "clock", "sim")
    units = p["units"]
    return AutotuneSession(SessionParams(
        pv=p["pv"], cv=p["cv"], setpoint=p["setpoint"], pid=p["pid"], autotune=p["autotune"],
        validation=p["validation"], load=p["load"], sensor_fault=p["sensor_fault"],
        confirm=p["confirm"], apply=p["apply"], confirm_timeout=p["confirm_timeout"],
        start=p["start"], tuning=p["tuning"], tuning_threshold_ms=p["tuning_threshold_ms"],
        classic=p["classic"], classic_rule=p["classic_rule"], true_model=p["true_model"],
        true_model_where=key_path(where, "true_model"),
        identify_timeout=p["identify_timeout"], blocks=p["blocks"],
        units={"t": "s", "y": units["pv"], "u": units["cv"], "load": units["load"]},
        out_dir=Path(out) if out else None, log_name=log_name, log_bus=log_bus,
        interval=build.interval, sim_time=clock == "sim", realtime=clock == "realtime",
        speedup=float(getattr(build.runtime, "speedup", 1.0) or 1.0)))


__all__ = ["PID_PARAMS", "AUTOTUNE_PARAMS", "VALIDATION_PARAMS", "UNITS_PARAMS", "LOG_PARAMS",
           "SESSION_PARAMS", "check_session",
           "make_autotune_session"]
