"""Runtime configuration: YAML (``yaml.safe_load``) validated into typed dataclasses.

Schema (top level; every key below is checked, unknown keys are errors)::

    runtime:                      # optional section
      clock: sim | realtime       # default sim
      duration: 10.0              # s; omitted = until a program stops the run / Ctrl-C
      speedup: 1.0                # realtime only: task time runs this many times faster
      rt_priority: null           # realtime only: SCHED_FIFO priority 1..99 for the scans
      seed: 0                     # int, handed to factories for every random thing
      out: out/demo               # optional dir: diagnostics.json and program outputs
      handoff: process            # process | thread | spool | none: the job hand-off
      spool: spool                # spool: the directory `softplc worker --spool` serves
      handoff_latency: 1.0        # s of *virtual* time a job takes in simulated time
      plugins: [my.module]        # extra modules to import (they register types)
    image:                        # list of process-image variables
      - {name: y, type: REAL, direction: input, initial: 0.0}
      - {name: u, type: REAL, direction: output, initial: 0.0, safe: 0.0}
    io:                           # list of drivers: type = registered driver name
      - {type: sim_plant, task: main, ...driver params}   # task: default the first task
    tasks:
      - name: main
        interval: 0.1             # s
        priority: 0               # smaller = more urgent (IEC)
        overrun: skip             # skip | catch_up
        watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 5}
        outputs: [u]              # optional: the outputs this task drives safe on a fault
        programs:                 # type = registered program name, the rest its params
          - {type: pid_loop, pv: y, out: u, sp: 1.0, kp: 1.0, ti: 10.0}

Errors are ``ConfigError("FILE:key.path: reason")``, e.g.
``demo.yaml:tasks[0].interval: must be > 0, got -1``.  The ``check_keys`` / ``get_*``
helpers below produce exactly these messages; program and driver factories reuse them
for their own parameters (their ``where`` is e.g. ``demo.yaml:tasks[0].programs[1]``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from plc_runtime.core.image import ImageVar

REQUIRED: Any = object()  # sentinel: the key must be present


class ConfigError(ValueError):
    """An invalid configuration; the message names the file, the key path and the reason."""


# --- helpers shared with the program/driver factories ------------------------------------
def key_path(where: str, key: str | int) -> str:
    """``where`` + one more key: ``f:tasks`` + 0 -> ``f:tasks[0]``, + ``x`` -> ``f:tasks.x``."""
    if isinstance(key, int):
        return f"{where}[{key}]"
    if where.endswith(":") or not where:
        return f"{where}{key}"
    return f"{where}.{key}"


def fail(where: str, reason: str) -> ConfigError:
    """The error for ``where`` (raise it): ``ConfigError(f"{where}: {reason}")``."""
    return ConfigError(f"{where.rstrip(':')}: {reason}")


def check_mapping(d: Any, where: str) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise fail(where, f"must be a mapping, got {_tname(d)}")
    for k in d:
        if not isinstance(k, str):
            hint = (" (YAML reads unquoted on/off/yes/no/true/false as booleans: quote it)"
                    if isinstance(k, bool) else "")
            raise fail(where, f"keys must be strings, got {k!r}{hint}")
    return d


def check_keys(d: Any, allowed: set[str] | list[str] | tuple[str, ...], where: str,
               required: set[str] | list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """``d`` must be a mapping with only ``allowed`` keys and all ``required`` ones."""
    check_mapping(d, where)
    unknown = [k for k in d if k not in allowed]
    if unknown:
        raise fail(key_path(where, unknown[0]),
                   f"unknown key (allowed: {', '.join(sorted(allowed)) or 'none'})")
    for k in required:
        if k not in d:
            raise fail(key_path(where, k), "missing required key")
    return d


def _tname(v: Any) -> str:
    return "null" if v is None else type(v).__name__


def _get(d: dict[str, Any], key: str, where: str, default: Any) -> Any:
    if key in d:
        return d[key]
    if default is REQUIRED:
        raise fail(key_path(where, key), "missing required key")
    return default


def get_float(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED, *,
              min: float | None = None, max: float | None = None,
              gt: float | None = None, allow_none: bool = False) -> float | None:
    """A finite number (int accepted, bool rejected), optionally bounded."""
    v = _get(d, key, where, default)
    if v is default and default is not REQUIRED and key not in d:
        return v
    p = key_path(where, key)
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        hint = ""
        if isinstance(v, str):
            try:
                float(v)
                hint = " (YAML reads 1e-3 as text: write 1.0e-3)"
            except ValueError:
                pass
        raise fail(p, f"must be a number, got {_tname(v)} {v!r}{hint}")
    v = float(v)
    if not math.isfinite(v):
        raise fail(p, f"must be finite, got {v}")
    if gt is not None and not v > gt:
        raise fail(p, f"must be > {gt}, got {v:g}")
    if min is not None and v < min:
        raise fail(p, f"must be >= {min}, got {v:g}")
    if max is not None and v > max:
        raise fail(p, f"must be <= {max}, got {v:g}")
    return v


def get_int(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED, *,
            min: int | None = None, max: int | None = None,
            allow_none: bool = False) -> int | None:
    """An integer (bool rejected), optionally bounded."""
    v = _get(d, key, where, default)
    if key not in d:
        return v
    p = key_path(where, key)
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise fail(p, f"must be an integer, got {_tname(v)} {v!r}")
    if min is not None and v < min:
        raise fail(p, f"must be >= {min}, got {v}")
    if max is not None and v > max:
        raise fail(p, f"must be <= {max}, got {v}")
    return v


def get_bool(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED) -> bool:
    v = _get(d, key, where, default)
    if key in d and not isinstance(v, bool):
        raise fail(key_path(where, key), f"must be true or false, got {_tname(v)} {v!r}")
    return v


def get_str(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED, *,
            choices: tuple[str, ...] | list[str] | None = None,
            allow_none: bool = False) -> str | None:
    v = _get(d, key, where, default)
    if key not in d:
        return v
    p = key_path(where, key)
    if v is None and allow_none:
        return None
    if not isinstance(v, str):
        raise fail(p, f"must be a string, got {_tname(v)} {v!r}")
    if choices is not None and v not in choices:
        raise fail(p, f"must be one of {', '.join(choices)}, got {v!r}")
    return v


def get_list(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED) -> list[Any]:
    v = _get(d, key, where, default)
    if key in d and not isinstance(v, list):
        raise fail(key_path(where, key), f"must be a list, got {_tname(v)}")
    return v


def get_dict(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED) -> dict[str, Any]:
    v = _get(d, key, where, default)
    if key in d:
        check_mapping(v, key_path(where, key))
    return v


def get_var(d: dict[str, Any], key: str, where: str, image_names: Any,
            default: Any = REQUIRED, *, directions: tuple[str, ...] | None = None,
            image: Any = None) -> str | None:
    """A string that names a declared image variable (optionally of given directions).

    ``image_names``: a container of the declared names (or a ProcessImage); pass the
    ProcessImage as ``image`` too when ``directions`` should be checked.
    """
    v = get_str(d, key, where, default, allow_none=default is None)
    if v is None or key not in d:
        return v
    if v not in image_names:
        raise fail(key_path(where, key), f"no image variable {v!r} is declared")
    if directions is not None and image is not None:
        direction = image.declaration(v).direction
        if direction not in directions:
            raise fail(key_path(where, key), f"image variable {v!r} is {direction}, "
                                             f"must be {' or '.join(directions)}")
    return v


# --- the typed configuration ------------------------------------------------------------
@dataclass
class RuntimeConfig:
    clock: str = "sim"
    duration: float | None = None
    speedup: float = 1.0
    rt_priority: int | None = None
    seed: int = 0
    out: str | None = None
    handoff: str = "process"
    handoff_latency: float = 1.0
    spool: str | None = None
    plugins: list[str] = field(default_factory=list)


@dataclass
class ProgramConfig:
    """A program entry: its registered ``type`` and the rest of its keys as ``params``."""

    type: str
    params: dict[str, Any]
    where: str


@dataclass
class DriverConfig:
    type: str
    params: dict[str, Any]
    where: str
    task: str


@dataclass
class WatchdogConfig:
    max_exec_s: float | None = None
    max_consecutive_overruns: int | None = None


@dataclass
class TaskConfig:
    name: str
    interval: float
    priority: int = 0
    overrun: str = "skip"
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    outputs: list[str] | None = None
    programs: list[ProgramConfig] = field(default_factory=list)
    where: str = ""


@dataclass
class Config:
    path: str
    runtime: RuntimeConfig
    image: list[ImageVar]
    io: list[DriverConfig]
    tasks: list[TaskConfig]

    @property
    def base_dir(self) -> Path:
        """Directory relative paths in the config are resolved against."""
        return Path(self.path).resolve().parent if self.path else Path.cwd()


_VAR_TYPES = {"BOOL": "bool", "INT": "int", "DINT": "int", "REAL": "float", "LREAL": "float"}


def _check_value(v: Any, vtype: str, where: str) -> Any:
    kind = _VAR_TYPES[vtype]
    ok = (isinstance(v, bool) if kind == "bool"
          else (isinstance(v, int) and not isinstance(v, bool)) if kind == "int"
          else (isinstance(v, (int, float)) and not isinstance(v, bool)))
    if not ok:
        raise fail(where, f"must be a {vtype} value, got {_tname(v)} {v!r}")
    if kind == "float" and not math.isfinite(float(v)):
        raise fail(where, f"must be finite, got {v}")
    return v


def _parse_runtime(d: Any, where: str) -> RuntimeConfig:
    if d is None:
        return RuntimeConfig()
    check_keys(d, {"clock", "duration", "speedup", "rt_priority", "seed", "out", "handoff",
                   "handoff_latency", "spool", "plugins"}, where)
    plugins = get_list(d, "plugins", where, [])
    for i, p in enumerate(plugins):
        if not isinstance(p, str):
            raise fail(key_path(key_path(where, "plugins"), i), "must be a module name")
    return RuntimeConfig(
        clock=get_str(d, "clock", where, "sim", choices=("sim", "realtime")),
        duration=get_float(d, "duration", where, None, gt=0.0, allow_none=True),
        speedup=get_float(d, "speedup", where, 1.0, gt=0.0),
        rt_priority=get_int(d, "rt_priority", where, None, min=1, max=99, allow_none=True),
        seed=get_int(d, "seed", where, 0),
        out=get_str(d, "out", where, None, allow_none=True),
        handoff=get_str(d, "handoff", where, "process",
                        choices=("process", "thread", "spool", "none")),
        handoff_latency=get_float(d, "handoff_latency", where, 1.0, min=0.0),
        spool=get_str(d, "spool", where, None, allow_none=True),
        plugins=list(plugins),
    )


def _parse_image(items: Any, where: str) -> list[ImageVar]:
    if items is None:
        return []
    if not isinstance(items, list):
        raise fail(where, f"must be a list of variables, got {_tname(items)}")
    out: list[ImageVar] = []
    seen: set[str] = set()
    for i, d in enumerate(items):
        w = key_path(where, i)
        check_keys(d, {"name", "type", "direction", "initial", "safe"}, w, required={"name"})
        name = get_str(d, "name", w)
        if not name.isidentifier():
            raise fail(key_path(w, "name"), f"must be an identifier, got {name!r}")
        if name in seen:
            raise fail(key_path(w, "name"), f"variable {name!r} declared twice")
        seen.add(name)
        vtype = get_str(d, "type", w, "REAL", choices=tuple(_VAR_TYPES))
        direction = get_str(d, "direction", w, "memory", choices=("input", "output", "memory"))
        default_initial = {"bool": False, "int": 0, "float": 0.0}[_VAR_TYPES[vtype]]
        initial = _check_value(d.get("initial", default_initial), vtype, key_path(w, "initial"))
        safe = d.get("safe")
        if safe is not None:
            _check_value(safe, vtype, key_path(w, "safe"))
            if direction != "output":
                raise fail(key_path(w, "safe"), "only outputs have a safe value")
        out.append(ImageVar(name=name, type=vtype, initial=initial, direction=direction,
                            safe=safe))
    return out


def _split_typed(d: Any, where: str, kind: str) -> tuple[str, dict[str, Any]]:
    check_mapping(d, where)
    if "type" not in d:
        raise fail(key_path(where, "type"), f"missing required key (the {kind} type)")
    t = get_str(d, "type", where)
    return t, {k: v for k, v in d.items() if k != "type"}


def _parse_task(d: Any, where: str, image_names: set[str]) -> TaskConfig:
    check_keys(d, {"name", "interval", "priority", "overrun", "watchdog", "outputs",
                   "programs"}, where, required={"name", "interval"})
    wd = get_dict(d, "watchdog", where, {})
    wdw = key_path(where, "watchdog")
    check_keys(wd, {"max_exec_s", "max_consecutive_overruns"}, wdw)
    outputs = get_list(d, "outputs", where, None) if d.get("outputs") is not None else None
    if outputs is not None:
        for i, n in enumerate(outputs):
            if n not in image_names:
                raise fail(key_path(key_path(where, "outputs"), i),
                           f"no image variable {n!r} is declared")
    programs = []
    for i, p in enumerate(get_list(d, "programs", where, [])):
        pw = key_path(key_path(where, "programs"), i)
        t, params = _split_typed(p, pw, "program")
        programs.append(ProgramConfig(type=t, params=params, where=pw))
    interval = get_float(d, "interval", where, gt=0.0)
    if round(interval * 1e9) < 1:  # the scan grid is kept in integer nanoseconds
        raise fail(key_path(where, "interval"), f"must be at least 1 ns, got {interval:g}")
    return TaskConfig(
        name=get_str(d, "name", where),
        interval=interval,
        priority=get_int(d, "priority", where, 0),
        overrun=get_str(d, "overrun", where, "skip", choices=("skip", "catch_up")),
        watchdog=WatchdogConfig(
            max_exec_s=get_float(wd, "max_exec_s", wdw, None, gt=0.0, allow_none=True),
            max_consecutive_overruns=get_int(wd, "max_consecutive_overruns", wdw, None,
                                             min=1, allow_none=True)),
        outputs=outputs, programs=programs, where=where)


def parse_config(data: Any, source: str = "<config>") -> Config:
    """Validate a loaded YAML document into a Config (no factories are called here)."""
    root = f"{source}:"
    if data is None:
        raise fail(root, "the file is empty")
    check_keys(data, {"runtime", "image", "io", "tasks"}, root, required={"tasks"})
    runtime = _parse_runtime(data.get("runtime"), key_path(root, "runtime"))
    image = _parse_image(data.get("image"), key_path(root, "image"))
    names = {v.name for v in image}
    tasks_raw = get_list(data, "tasks", root)
    if not tasks_raw:
        raise fail(key_path(root, "tasks"), "at least one task is needed")
    tasks = [_parse_task(t, key_path(key_path(root, "tasks"), i), names)
             for i, t in enumerate(tasks_raw)]
    seen: set[str] = set()
    for t in tasks:
        if t.name in seen:
            raise fail(key_path(t.where, "name"), f"task name {t.name!r} used twice")
        seen.add(t.name)
    io: list[DriverConfig] = []
    io_raw = data.get("io")
    if io_raw is not None and not isinstance(io_raw, list):
        raise fail(key_path(root, "io"), f"must be a list of drivers, got {_tname(io_raw)}")
    for i, d in enumerate(io_raw or []):
        w = key_path(key_path(root, "io"), i)
        t, params = _split_typed(d, w, "driver")
        task = params.pop("task", tasks[0].name)
        if task not in seen:
            raise fail(key_path(w, "task"), f"no task {task!r} (tasks: {', '.join(seen)})")
        io.append(DriverConfig(type=t, params=params, where=w, task=task))
    return Config(path=source, runtime=runtime, image=image, io=io, tasks=tasks)


def load_config(path: str | os.PathLike[str]) -> Config:
    """Read and validate a YAML file; every problem is a ConfigError naming the file."""
    src = str(path)
    try:
        with open(src, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{src}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{src}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{src}: invalid YAML{at}: {problem}") from None
    return parse_config(data, src)
