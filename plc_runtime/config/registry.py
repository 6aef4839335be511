"""Program and driver types by name, and building an Executor from a Config.

Factory signature (programs and drivers alike)::

    def factory(params: dict, where: str, build: BuildContext) -> Program | IODriver

``params`` is the configuration entry without its ``type`` key (and, for drivers, without
``task``); ``where`` is its key path for errors, e.g. ``demo.yaml:tasks[0].programs[1]``.
The factory validates its own parameters against the ``Section`` its type declares
(``plc_runtime.config.schema.declare``; docs/CONFIGURATION.md is generated from the
declarations) and raises ``ConfigError`` naming ``where`` + key and the reason.  It must
not start anything (no threads, sockets, files opened for writing): that belongs in
``IODriver.open`` / the first scan, so an invalid configuration never starts anything.
A two-argument factory ``(params, where)`` is accepted too (as in the first version of
docs/ARCHITECTURE.md).

Where types come from, the way python-can finds its interfaces: the built-in types are
listed in :data:`BUILTIN_PROGRAMS` / :data:`BUILTIN_DRIVERS` (name -> ``module:factory``,
imported on first use); other distributions add types through the entry-point groups
``softplc.programs`` / ``softplc.drivers`` (``name = "package.module:factory"``); a module
named in ``runtime.plugins`` may call :func:`register_program` / :func:`register_driver`
when it is imported.  A plugin that fails to import is logged and named in the "unknown
type" error, never silently ignored.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plc_runtime.config.schema import Config, ConfigError, RuntimeConfig, TaskConfig, fail, key_path
from plc_runtime.core.image import ProcessImage

log = logging.getLogger(__name__)

Factory = Callable[..., Any]


@dataclass
class BuildContext:
    """What a factory may know about the run it is built for."""

    image: ProcessImage
    runtime: RuntimeConfig
    task: TaskConfig
    base_dir: Path
    config: Config | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def seed(self) -> int:
        return self.runtime.seed

    @property
    def interval(self) -> float:
        """The interval (s) of the task the program or driver belongs to."""
        return self.task.interval

    def resolve(self, path: str) -> Path:
        """A path from the configuration, relative to the config file's directory."""
        p = Path(path)
        return p if p.is_absolute() else self.base_dir / p


_programs: dict[str, tuple[Factory, int]] = {}
_drivers: dict[str, tuple[Factory, int]] = {}
_import_errors: dict[str, str] = {}


def _arity(factory: Factory) -> int:
    try:
        params = list(inspect.signature(factory).parameters.values())
    except (TypeError, ValueError):
        return 3
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return 3
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return 3 if len(positional) >= 3 else 2


def _register(table: dict[str, tuple[Factory, int]], kind: str, name: str,
              factory: Factory, replace: bool) -> None:
    if not isinstance(name, str) or not name:
        raise ValueError(f"register_{kind}: name must be a non-empty string")
    if name in table and not replace and table[name][0] is not factory:
        raise ValueError(f"{kind} type {name!r} is already registered")
    table[name] = (factory, _arity(factory))


def register_program(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Make program type ``name`` available to configurations."""
    _register(_programs, "program", name, factory, replace)


def register_driver(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Make I/O driver type ``name`` available to configurations."""
    _register(_drivers, "driver", name, factory, replace)


def import_plugin(module: str, *, origin: str | None = None) -> bool:
    """Import a module that provides or registers types; log and remember a failure."""
    try:
        importlib.import_module(module)
        return True
    except Exception as exc:  # a broken plugin must not hide the others
        key = origin or module
        _import_errors[key] = f"{type(exc).__name__}: {exc}"
        log.warning("plugin %s not loaded: %s", module, _import_errors[key])
        return False


BUILTIN_PROGRAMS: dict[str, str] = {
    "autotune_session": "plc_runtime.programs.autotune:make_autotune_session",
    "experiment": "plc_runtime.programs.autotune:make_experiment",
    "setpoint": "plc_runtime.programs.demo:make_setpoint",
    "pid_loop": "plc_runtime.programs.demo:make_pid_loop",
    "pid_bank": "plc_runtime.programs.loop_bank:make_pid_bank",
    "blink": "plc_runtime.programs.demo:make_blink",
    "counter": "plc_runtime.programs.demo:make_counter",
    "increment": "plc_runtime.programs.demo:make_increment",
    "stop_after": "plc_runtime.programs.demo:make_stop_after",
    "trace": "plc_runtime.programs.demo:make_trace",
    "st": "plc_runtime.programs.st:make_st_program",
}
"""Program types shipped with the runtime: name -> ``module:factory``."""

BUILTIN_DRIVERS: dict[str, str] = {
    "sim_plant": "plc_runtime.io.sim_plant:make_sim_plant",
    "plant_bank": "plc_runtime.io.plant_bank:make_plant_bank",
    "can_io": "plc_runtime.io.can.driver:make_can_io",
    "canopen_io": "plc_runtime.io.canopen.driver:make_canopen_io",
    "hmi": "plc_runtime.io.hmi.driver:make_hmi",
}
"""I/O driver types shipped with the runtime: name -> ``module:factory``."""

BUILTIN_REFERENCE_CHECKS: dict[str, str] = {
    "can_io": "plc_runtime.io.references:check_can_io",
    "canopen_io": "plc_runtime.io.references:check_canopen_io",
}
"""Driver type -> ``module:function(params, where, build)`` that resolves and checks the
files the entry references (an io-node configuration, an EDS) by the run's own rules,
after the factory accepted the entry; raises ConfigError, returns description lines."""

ENTRY_POINT_GROUPS = {"program": "softplc.programs", "driver": "softplc.drivers"}


def _load_target(target: str, origin: str) -> Factory | None:
    """Import ``module:attr``; a failure is remembered for the "unknown type" error."""
    module, _, attr = target.partition(":")
    if not import_plugin(module, origin=origin):
        return None
    try:
        return getattr(importlib.import_module(module), attr)  # type: ignore[no-any-return]
    except AttributeError as exc:
        _import_errors[origin] = f"AttributeError: {exc}"
        return None


def _entry_points(kind: str) -> dict[str, Any]:
    try:
        eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUPS[kind])
    except Exception:  # broken metadata of some unrelated distribution
        return {}
    return {ep.name: ep for ep in eps}


def discover(kind: str, name: str) -> None:
    """Make type ``name`` of ``kind`` ("program"/"driver") known if it exists anywhere:
    the built-in table first, then the entry points."""
    table = _programs if kind == "program" else _drivers
    if name in table:
        return
    builtin = (BUILTIN_PROGRAMS if kind == "program" else BUILTIN_DRIVERS).get(name)
    if builtin is not None:
        factory = _load_target(builtin, builtin.partition(":")[0])
    else:
        ep = _entry_points(kind).get(name)
        if ep is None:
            return
        try:
            factory = ep.load()
        except Exception as exc:  # a broken third-party plugin must not hide the others
            _import_errors[ep.value] = f"{type(exc).__name__}: {exc}"
            log.warning("plugin %s not loaded: %s", ep.value, _import_errors[ep.value])
            factory = None
    if factory is not None:
        _register(table, kind, name, factory, replace=True)


def _known(kind: str) -> list[str]:
    table = _programs if kind == "program" else _drivers
    builtin = BUILTIN_PROGRAMS if kind == "program" else BUILTIN_DRIVERS
    return sorted(set(table) | set(builtin) | set(_entry_points(kind)))


def _lookup(table: dict[str, tuple[Factory, int]], kind: str, name: str,
            where: str) -> tuple[Factory, int]:
    discover(kind, name)
    if name in table:
        return table[name]
    known = ", ".join(_known(kind)) or "none"
    extra = ""
    if _import_errors:
        extra = "; plugins that failed to load: " + "; ".join(
            f"{m} ({e})" for m, e in sorted(_import_errors.items()))
    raise fail(key_path(where, "type"), f"unknown {kind} type {name!r} (known: {known}){extra}")


def program_factory(name: str, where: str = "program") -> Factory:
    return _lookup(_programs, "program", name, where)[0]


def driver_factory(name: str, where: str = "io") -> Factory:
    return _lookup(_drivers, "driver", name, where)[0]


def program_types() -> list[str]:
    """Every program type a configuration may name (built-in, entry points, registered)."""
    return _known("program")


def driver_types() -> list[str]:
    """Every driver type a configuration may name (built-in, entry points, registered)."""
    return _known("driver")


def _call(entry: tuple[Factory, int], params: dict[str, Any], where: str,
          build: BuildContext) -> Any:
    factory, arity = entry
    try:
        obj = factory(dict(params), where, build) if arity >= 3 else factory(dict(params), where)
    except ConfigError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, ArithmeticError, IndexError,
            RecursionError) as exc:
        # A factory that forgot to wrap its validation (a wrong shape, a huge number):
        # still one clear, bounded line with the path and exit 2, never a traceback.
        raise fail(where, f"{type(exc).__name__}: {exc}") from exc
    return obj


def build_program(kind: str, params: dict[str, Any], where: str, build: BuildContext) -> Any:
    return _call(_lookup(_programs, "program", kind, where), params, where, build)


def build_driver(kind: str, params: dict[str, Any], where: str, build: BuildContext) -> Any:
    return _call(_lookup(_drivers, "driver", kind, where), params, where, build)


def check_references(kind: str, params: dict[str, Any], where: str,
                     build: BuildContext) -> list[str]:
    """Check the files driver entry ``where`` references (see BUILTIN_REFERENCE_CHECKS);
    ConfigError naming the key and the file; the lines describe what was checked."""
    target = BUILTIN_REFERENCE_CHECKS.get(kind)
    if target is None:
        return []
    module, _, attr = target.partition(":")
    check = getattr(importlib.import_module(module), attr)
    try:
        return list(check(dict(params), where, build))
    except ConfigError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, OSError) as exc:
        raise fail(where, f"{type(exc).__name__}: {exc}") from exc


def unique_driver_names(drivers: list[Any]) -> None:
    """Drivers that share a name (two can_io, 400 sim_plant) get ``name@io[i]`` (their
    index in ``io:``), so each keeps its own diagnostics entry instead of overwriting one."""
    names = [getattr(d, "name", None) for d in drivers]
    for i, (d, name) in enumerate(zip(drivers, names, strict=True)):
        if name is not None and names.count(name) > 1:
            try:
                d.name = f"{name}@io[{i}]"
            except AttributeError:  # a read-only name: leave it (the report merges them)
                log.warning("driver %s at io[%d]: name shared, cannot be made unique", name, i)


def _bind_drivers(tasks: list[Any], drivers: list[Any]) -> None:
    """Every program learns what the built drivers expose (``Program.bind_drivers``)."""
    for task in tasks:
        for prog in task.programs:
            bind = getattr(prog, "bind_drivers", None)
            if bind is not None:
                bind(drivers)


def build_executor(cfg: Config, *, clock: Any = None, handoff: Any = None,
                   max_scans: int | None = None, cold: bool = False) -> Any:
    """Build image, programs, drivers, tasks and the Executor for ``cfg``.

    Raises ConfigError (and nothing has started) when any factory rejects its entry, a file
    an entry references is missing or invalid (:func:`check_references`), or
    ``runtime.retain`` names a damaged store or one of another configuration (it is
    checked here, applied before the first scan; ``cold`` ignores it).
    ``clock``/``handoff`` default to what ``cfg.runtime`` says.
    """
    from plc_runtime.core.clock import RealTimeClock, SimClock
    from plc_runtime.core.executor import Executor
    from plc_runtime.core.handoff import make_handoff
    from plc_runtime.core.task import Task, Watchdog

    for module in cfg.runtime.plugins:
        if not import_plugin(module):
            raise ConfigError(f"{cfg.path}:runtime.plugins: cannot import {module!r}: "
                              f"{_import_errors[module]}")
    image = ProcessImage(cfg.image)
    tasks: list[Task] = []
    by_name: dict[str, Task] = {}
    for tc in cfg.tasks:
        build = BuildContext(image=image, runtime=cfg.runtime, task=tc,
                             base_dir=cfg.base_dir, config=cfg)
        programs = []
        for pc in tc.programs:
            prog = build_program(pc.type, pc.params, pc.where, build)
            if getattr(prog, "name", None) in (None, "program"):
                try:
                    prog.name = pc.type
                except AttributeError:
                    pass
            programs.append(prog)
        task = Task(name=tc.name, interval=tc.interval, programs=programs,
                    priority=tc.priority, overrun=tc.overrun,
                    watchdog=Watchdog(tc.watchdog.max_exec_s,
                                      tc.watchdog.max_consecutive_overruns),
                    outputs=tc.outputs)
        tasks.append(task)
        by_name[tc.name] = task
    # drivers are built after the programs and may bind to them by name (the HMI driver)
    programs_by_name = {p.name: p for t in tasks for p in t.programs
                        if isinstance(getattr(p, "name", None), str)}
    drivers = []
    for dc in cfg.io:
        tc = next(t for t in cfg.tasks if t.name == dc.task)
        build = BuildContext(image=image, runtime=cfg.runtime, task=tc,
                             base_dir=cfg.base_dir, config=cfg,
                             extras={"programs": programs_by_name})
        driver = build_driver(dc.type, dc.params, dc.where, build)
        check_references(dc.type, dc.params, dc.where, build)
        by_name[dc.task].drivers.append(driver)
        drivers.append(driver)
    unique_driver_names(drivers)
    _bind_drivers(tasks, drivers)
    if clock is None:
        clock = (RealTimeClock(speedup=cfg.runtime.speedup, rt_priority=cfg.runtime.rt_priority)
                 if cfg.runtime.clock == "realtime" else SimClock())
    if handoff is None:
        spool = cfg.runtime.spool
        if spool is not None and not Path(spool).is_absolute():
            spool = str(cfg.base_dir / spool)
        try:
            handoff = make_handoff(cfg.runtime.handoff,
                                   sim_latency_s=cfg.runtime.handoff_latency, spool=spool)
        except OSError as exc:  # the spool directory cannot be created
            raise ConfigError(f"{cfg.path}:runtime.spool: cannot create the spool directory "
                              f"{spool!r}: {exc.strerror or exc}") from None
    return Executor(image, tasks, clock, handoff=handoff, duration=cfg.runtime.duration,
                    max_scans=max_scans, overload=cfg.runtime.overload,
                    retain=_retainer(cfg, tasks, cold))


def _retainer(cfg: Config, tasks: list[Any], cold: bool) -> Any:
    """The run's retain store (``runtime.retain``), loaded and checked; None without one."""
    from plc_runtime.core.retain import Retainer, RetainError

    name = cfg.runtime.retain
    if name is None:
        return None
    path = Path(name) if Path(name).is_absolute() else cfg.base_dir / name
    if not path.parent.is_dir():
        raise ConfigError(f"{cfg.path}:runtime.retain: directory {str(path.parent)!r} does "
                          "not exist")
    retainer = Retainer(path, tasks, interval=cfg.runtime.retain_interval)
    try:
        retainer.load(cold=cold)
    except RetainError as exc:
        raise ConfigError(f"{cfg.path}:runtime.retain: {exc}") from None
    return retainer


__all__ = ["BuildContext", "register_program", "register_driver", "import_plugin",
           "BUILTIN_PROGRAMS", "BUILTIN_DRIVERS", "BUILTIN_REFERENCE_CHECKS",
           "ENTRY_POINT_GROUPS", "discover",
           "program_factory", "driver_factory", "program_types", "driver_types",
           "build_program", "build_driver", "check_references", "unique_driver_names",
           "build_executor"]
