"""Runtime configuration: bounded YAML validated against declared sections into dataclasses.

Every key is declared once, as a :class:`Key` (type, default or required, range, units,
choices, one line of help) inside a :class:`Section`; :meth:`Section.check` validates a
mapping against it - unknown keys, missing required keys, wrong types, out-of-range or
non-finite numbers, nested sections and lists of sections - and returns the values with
the defaults filled in.  The top level, ``runtime``, ``image[]``, ``tasks[]`` and
``tasks[].watchdog`` are declared here; program and driver types declare their own
parameters with the same classes (``declare("program pid_loop", Section(...))``) and
check them in their factories, so one mechanism (and one error format) serves every
section.  ``softplc config-reference`` / :mod:`plc_runtime.config.reference` turns the
declarations into docs/CONFIGURATION.md.

Loading is bounded (:mod:`plc_runtime.config.loader`): size limit, UTF-8 only, nesting
depth, alias expansion and duplicate keys are refused before anything is validated.

Errors are ``ConfigError("FILE:key.path: reason")``, e.g.
``demo.yaml:tasks[0].interval: must be > 0, got -1``: one line, at most
:data:`MAX_ERROR_CHARS` characters (a value is shown shortened).  The ``check_keys`` /
``get_*`` helpers produce the same messages for code that validates by hand; their
``where`` is e.g. ``demo.yaml:tasks[0].programs[1]``.
"""

from __future__ import annotations

import copy
import math
import os
import reprlib
from collections.abc import Callable, Container, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from plc_runtime.config.loader import YAMLLimitError, load_yaml_file
from plc_runtime.core.errors import PlcRuntimeError
from plc_runtime.core.image import ImageVar

REQUIRED: Any = object()  # sentinel: the key must be present
MAX_ERROR_CHARS = 400
"""Longest configuration error line (a value in it is shortened with ``...``)."""


class ConfigError(PlcRuntimeError, ValueError):
    """An invalid configuration; the message names the file, the key path and the reason.

    The message is kept to one line of at most MAX_ERROR_CHARS characters, whoever
    builds it (a value of 5 MB must not become a 1 MB error line).
    """

    def __init__(self, message: object = "") -> None:
        super().__init__(_one_line(str(message)))


def _one_line(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS - 3] + "..."


# --- error messages ----------------------------------------------------------------------
_repr = reprlib.Repr()
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlist = _repr.maxtuple = _repr.maxdict = _repr.maxset = 6
_repr.maxlevel = 3


def show(v: Any) -> str:
    """A value for an error message: its repr, shortened (a 5 MB string stays 60 chars)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 64:
        return f"an integer of {len(str(abs(v))) if v.bit_length() < 13000 else 'many'} digits"
    return _repr.repr(v)


def key_path(where: str, key: str | int) -> str:
    """``where`` + one more key: ``f:tasks`` + 0 -> ``f:tasks[0]``, + ``x`` -> ``f:tasks.x``."""
    if isinstance(key, int):
        return f"{where}[{key}]"
    if not isinstance(key, str):
        key = show(key)
    if where.endswith(":") or not where:
        return f"{where}{key}"
    return f"{where}.{key}"


def fail(where: str, reason: str) -> ConfigError:
    """The error for ``where`` (raise it): one line, at most MAX_ERROR_CHARS characters."""
    return ConfigError(f"{where.rstrip(':')}: {reason}")


def _tname(v: Any) -> str:
    return "null" if v is None else type(v).__name__


# --- value checks (shared by the declarations and the get_* helpers) ---------------------
def check_mapping(d: Any, where: str) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise fail(where, f"must be a mapping, got {_tname(d)}")
    for k in d:
        if not isinstance(k, str):
            hint = (" (YAML reads unquoted on/off/yes/no/true/false as booleans: quote it)"
                    if isinstance(k, bool) else "")
            raise fail(where, f"keys must be strings, got {show(k)}{hint}")
    return d


def check_number(v: Any, p: str, *, min: float | None = None, max: float | None = None,
                 gt: float | None = None) -> float:
    """A finite number (int accepted, bool rejected) within the bounds, as a float."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        hint = ""
        if isinstance(v, str):
            try:
                float(v)
                hint = " (YAML reads 1e-3 as text: write 1.0e-3)"
            except ValueError:
                pass
        raise fail(p, f"must be a number, got {_tname(v)} {show(v)}{hint}")
    try:
        x = float(v)
    except OverflowError:
        raise fail(p, f"must be a finite number, got {show(v)}") from None
    if not math.isfinite(x):
        raise fail(p, f"must be finite, got {x}")
    if gt is not None and not x > gt:
        raise fail(p, f"must be > {gt}, got {x:g}")
    if min is not None and x < min:
        raise fail(p, f"must be >= {min}, got {x:g}")
    if max is not None and x > max:
        raise fail(p, f"must be <= {max}, got {x:g}")
    return x


def check_int(v: Any, p: str, *, min: int | None = None, max: int | None = None) -> int:
    """An integer (bool rejected) within the bounds."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise fail(p, f"must be an integer, got {_tname(v)} {show(v)}")
    if min is not None and v < min:
        raise fail(p, f"must be >= {min}, got {show(v)}")
    if max is not None and v > max:
        raise fail(p, f"must be <= {max}, got {show(v)}")
    return v


def check_bool(v: Any, p: str) -> bool:
    if not isinstance(v, bool):
        raise fail(p, f"must be true or false, got {_tname(v)} {show(v)}")
    return v


def check_str(v: Any, p: str, choices: Iterable[str] | None = None) -> str:
    if not isinstance(v, str):
        raise fail(p, f"must be a string, got {_tname(v)} {show(v)}")
    if choices is not None:
        options = tuple(choices)
        if v not in options:
            raise fail(p, f"must be one of {', '.join(options)}, got {show(v)}")
    return v


def check_var(v: Any, p: str, image_names: Container[str] | None, *,
              image: Any = None, directions: tuple[str, ...] | None = None,
              types: tuple[str, ...] | None = None) -> str:
    """A string naming a declared image variable (of the given directions/types)."""
    name = check_str(v, p)
    if image_names is None:
        return name
    if name not in image_names:
        raise fail(p, f"no image variable {show(name)} is declared")
    if image is not None:
        decl = image.declaration(name)
        if directions is not None and decl.direction not in directions:
            raise fail(p, f"image variable {name!r} is {decl.direction}, "
                          f"must be {' or '.join(directions)}")
        if types is not None and decl.type not in types:
            raise fail(p, f"image variable {name!r} must be {' or '.join(types)}")
    return name


# --- declarations ------------------------------------------------------------------------
KINDS = ("number", "integer", "bool", "string", "var", "number|var", "pair", "list", "mapping",
         "dict", "any")


@dataclass(frozen=True)
class Key:
    """One configuration key: its type, default (or REQUIRED), range, units and help.

    ``kind``: number (finite float; int accepted), integer, bool, string (``choices``),
    var (a declared image variable, optionally of ``directions``/``types``), number|var,
    pair (``[low, high]``: two finite numbers, as a tuple of floats; their order is the
    caller's check), list (``item``: the kind of each element, or ``section`` for a list
    of mappings; ``min_items``), mapping (``section``: its declared keys; none =
    free-form), dict (a mapping from names the user chooses to values: ``item`` their
    kind, or ``section`` for values that are mappings), any.
    A ``default`` of None with ``allow_none`` means "optional, no value".
    """

    name: str
    kind: str
    default: Any = REQUIRED
    doc: str = ""
    units: str = ""
    min: float | None = None
    max: float | None = None
    gt: float | None = None
    choices: tuple[str, ...] | None = None
    allow_none: bool = False
    item: str | None = None
    section: Section | None = None
    min_items: int = 0
    directions: tuple[str, ...] | None = None
    types: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Key {self.name!r}: unknown kind {self.kind!r}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def check(self, v: Any, p: str, image: Any = None) -> Any:
        """The validated value ``v`` of this key at key path ``p``."""
        if v is None and (self.allow_none or (self.default is None and not self.required)):
            return None
        return _check_kind(self.kind, v, p, self, image)


def _check_list(v: Any, p: str, key: Key, image: Any) -> list[Any]:
    if not isinstance(v, list):
        raise fail(p, f"must be a list, got {_tname(v)}")
    if len(v) < key.min_items:
        raise fail(p, f"needs at least {key.min_items} entries, got {len(v)}")
    if key.section is not None:
        return [key.section.check(x, key_path(p, i), image) for i, x in enumerate(v)]
    if key.item is None:
        return list(v)
    sub = _item_key(key, key.item)
    return [_check_kind(key.item, x, key_path(p, i), sub, image) for i, x in enumerate(v)]


def _item_key(key: Key, kind: str) -> Key:
    """The Key an element of a list or a value of a dict is checked against."""
    return Key(key.name, kind, directions=key.directions, types=key.types,
               min=key.min, max=key.max, gt=key.gt, choices=key.choices)


def _check_dict(v: Any, p: str, key: Key, image: Any) -> dict[str, Any]:
    d = check_mapping(v, p)
    if key.section is not None:
        return {k: key.section.check(x, key_path(p, k), image) for k, x in d.items()}
    if key.item is None:
        return dict(d)
    sub = _item_key(key, key.item)
    return {k: _check_kind(key.item, x, key_path(p, k), sub, image) for k, x in d.items()}


def check_pair(v: Any, p: str) -> tuple[float, float]:
    """``[low, high]``: a list of two finite numbers (bool rejected), as floats."""
    ok = (isinstance(v, list) and len(v) == 2
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v))
    try:
        pair = (float(v[0]), float(v[1])) if ok else None
    except OverflowError:  # an integer beyond the float range
        pair = None
    if pair is None or not all(math.isfinite(x) for x in pair):
        raise fail(p, f"must be [low, high] (two finite numbers), got {show(v)}")
    return pair


def _check_kind(kind: str, v: Any, p: str, key: Key, image: Any) -> Any:
    names = None if image is None else image.names()
    checks: dict[str, Callable[[], Any]] = {
        "number": lambda: check_number(v, p, min=key.min, max=key.max, gt=key.gt),
        "integer": lambda: check_int(v, p, min=_int_or_none(key.min), max=_int_or_none(key.max)),
        "bool": lambda: check_bool(v, p),
        "string": lambda: check_str(v, p, key.choices),
        "var": lambda: check_var(v, p, names, image=image, directions=key.directions,
                                 types=key.types),
        "number|var": lambda: (check_var(v, p, names, image=image, directions=key.directions,
                                         types=key.types) if isinstance(v, str) else
                               check_number(v, p, min=key.min, max=key.max, gt=key.gt)),
        "pair": lambda: check_pair(v, p),
        "list": lambda: _check_list(v, p, key, image),
        "mapping": lambda: (key.section.check(v, p, image) if key.section is not None
                            else dict(check_mapping(v, p))),
        "dict": lambda: _check_dict(v, p, key, image),
        "any": lambda: v,
    }
    return checks[kind]()


def _int_or_none(x: float | None) -> int | None:
    return None if x is None else int(x)


@dataclass(frozen=True)
class Section:
    """A mapping with declared keys; ``check`` validates one and fills the defaults.

    ``open``: other keys are passed through unchecked (a driver entry's own parameters,
    checked by the driver's factory against its own Section).
    """

    title: str
    keys: tuple[Key, ...]
    doc: str = ""
    open: bool = False

    def __post_init__(self) -> None:
        names = [k.name for k in self.keys]
        if len(set(names)) != len(names):
            raise ValueError(f"Section {self.title!r}: a key is declared twice")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keys)

    def key(self, name: str) -> Key:
        return next(k for k in self.keys if k.name == name)

    def check(self, d: Any, where: str, image: Any = None) -> dict[str, Any]:
        """Validated values of mapping ``d`` (defaults filled; absent optional keys None).

        ``image``: the ProcessImage, when var keys should be checked against it.
        """
        check_mapping(d, where)
        if not self.open:
            check_keys(d, self.names, where)
        out: dict[str, Any] = {k: v for k, v in d.items() if k not in self.names}
        for key in self.keys:
            p = key_path(where, key.name)
            if key.name not in d:
                if key.required:
                    raise fail(p, "missing required key")
                default = copy.copy(key.default)  # a fresh [] / {} per entry
                if key.kind == "mapping" and key.section is not None and default is not None:
                    default = key.section.check(default, p, image)  # its defaults filled
                out[key.name] = default
                continue
            out[key.name] = key.check(d[key.name], p, image)
        return out


_SECTIONS: dict[str, Section] = {}


def declare(name: str, section: Section) -> Section:
    """Record ``section`` under ``name`` for the generated reference; returns it."""
    _SECTIONS[name] = section
    return section


def declared_sections() -> dict[str, Section]:
    """Every declared section by name, in declaration order."""
    return dict(_SECTIONS)


# --- helpers for factories that validate by hand -----------------------------------------
def check_keys(d: Any, allowed: set[str] | list[str] | tuple[str, ...], where: str,
               required: set[str] | list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """``d`` must be a mapping with only ``allowed`` keys and all ``required`` ones."""
    check_mapping(d, where)
    unknown = [k for k in d if k not in allowed]
    if unknown:
        raise fail(key_path(where, unknown[0]),
                   f"unknown key (allowed: {', '.join(sorted(allowed)) or 'none'})")
    for k in sorted(required):
        if k not in d:
            raise fail(key_path(where, k), "missing required key")
    return d


def _get(d: dict[str, Any], key: str, where: str, default: Any) -> Any:
    if key in d:
        return d[key]
    if default is REQUIRED:
        raise fail(key_path(where, key), "missing required key")
    return default


def get_float(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED, *,
              min: float | None = None, max: float | None = None,
              gt: float | None = None, allow_none: bool = False) -> Any:
    """A finite number (int accepted, bool rejected), optionally bounded."""
    v = _get(d, key, where, default)
    if key not in d or (v is None and allow_none):
        return v
    return check_number(v, key_path(where, key), min=min, max=max, gt=gt)


def get_int(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED, *,
            min: int | None = None, max: int | None = None,
            allow_none: bool = False) -> Any:
    """An integer (bool rejected), optionally bounded."""
    v = _get(d, key, where, default)
    if key not in d or (v is None and allow_none):
        return v
    return check_int(v, key_path(where, key), min=min, max=max)


def get_bool(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED) -> Any:
    v = _get(d, key, where, default)
    return check_bool(v, key_path(where, key)) if key in d else v


def get_str(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED, *,
            choices: tuple[str, ...] | list[str] | None = None,
            allow_none: bool = False) -> Any:
    v = _get(d, key, where, default)
    if key not in d or (v is None and allow_none):
        return v
    return check_str(v, key_path(where, key), choices)


def get_list(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED) -> Any:
    v = _get(d, key, where, default)
    if key in d and not isinstance(v, list):
        raise fail(key_path(where, key), f"must be a list, got {_tname(v)}")
    return v


def get_dict(d: dict[str, Any], key: str, where: str, default: Any = REQUIRED) -> Any:
    v = _get(d, key, where, default)
    if key in d:
        check_mapping(v, key_path(where, key))
    return v


def get_var(d: dict[str, Any], key: str, where: str, image_names: Any,
            default: Any = REQUIRED, *, directions: tuple[str, ...] | None = None,
            image: Any = None) -> Any:
    """A string that names a declared image variable (optionally of given directions).

    ``image_names``: a container of the declared names (or a ProcessImage); pass the
    ProcessImage as ``image`` too when ``directions`` should be checked.
    """
    v = get_str(d, key, where, default, allow_none=default is None)
    if v is None or key not in d:
        return v
    return check_var(v, key_path(where, key), image_names, image=image, directions=directions)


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
    overload: str = "warn"
    retain: str | None = None
    retain_interval: float = 1.0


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
_INT_RANGE = {"INT": (-2**15, 2**15 - 1), "DINT": (-2**31, 2**31 - 1)}
MAX_INTERVAL_S = 86_400.0
MAX_DURATION_S = 1e9

RUNTIME = declare("runtime", Section("runtime", (
    Key("clock", "string", "sim", "sim: virtual time, as fast as the CPU allows, "
        "reproducible; realtime: the monotonic wall clock", choices=("sim", "realtime")),
    Key("duration", "number", None, "run length in task time; omitted: until a program "
        "stops the run or Ctrl-C", units="s", gt=0.0, max=MAX_DURATION_S),
    Key("speedup", "number", 1.0, "realtime only: task time runs this many times faster",
        gt=0.0, max=1e6),
    Key("rt_priority", "integer", None, "realtime only: SCHED_FIFO priority of the scans "
        "(needs the privilege, else a warning and normal priority)", min=1, max=99),
    Key("seed", "integer", 0, "seed handed to every random thing (noise, plants)",
        min=0, max=2**63 - 1),
    Key("out", "string", None, "directory for diagnostics.json and program outputs"),
    Key("handoff", "string", "process", "how identification jobs leave the scan loop",
        choices=("process", "thread", "spool", "none")),
    Key("handoff_latency", "number", 1.0, "simulated time only: virtual time a job takes",
        units="s", min=0.0, max=MAX_DURATION_S),
    Key("spool", "string", None, "handoff spool: the directory `softplc worker --spool` "
        "serves (relative to the configuration file)"),
    Key("plugins", "list", [], "modules to import first (they register program/driver "
        "types)", item="string"),
    Key("overload", "string", "warn", "a task that skipped more than 5 % of its scan "
        "slots after its start-up (the first 50 slots; at least 50 more) is overloaded; "
        "skipped slots are reported as episodes with their times, those of the start-up "
        "as such: warn = a warning and the diagnostics flag "
        "`overloaded`; fault = also a task fault (outputs safe, exit 1); ignore = only the "
        "counters", choices=("warn", "fault", "ignore")),
    Key("retain", "string", None, "the RETAIN store (relative to the configuration file): "
        "the blocks' RETAIN variables (the PID's parameters, mode, integrator and output) "
        "are stored there atomically when they change and at stop; an existing file at "
        "start is a warm restart (its values win over the initial ones; `run --cold` "
        "ignores it); omitted: nothing is retained"),
    Key("retain_interval", "number", 1.0, "the retain store's rate limit: at most one "
        "store per this many seconds of wall time", units="s", min=0.01, max=86_400.0),
), doc="How the run is clocked and where its results go (optional section)."))

IMAGE_VAR = declare("image[]", Section("image[]", (
    Key("name", "string", REQUIRED, "identifier, unique in the image"),
    Key("type", "string", "REAL", "IEC type", choices=tuple(_VAR_TYPES)),
    Key("direction", "string", "memory", "input: latched from a driver; output: published "
        "to a driver; memory: neither", choices=("input", "output", "memory")),
    Key("initial", "any", None, "initial value (default 0 / 0.0 / false by type)"),
    Key("safe", "any", None, "outputs only: the value a fault and the end of the run drive "
        "the output to"),
), doc="One process-image variable."))

WATCHDOG = declare("tasks[].watchdog", Section("watchdog", (
    Key("max_exec_s", "number", None, "a scan longer than this trips the watchdog",
        units="s", gt=0.0, max=MAX_INTERVAL_S),
    Key("max_consecutive_overruns", "integer", None, "this many overruns in a row trip "
        "the watchdog", min=1, max=10**9),
), doc="Per-task watchdog; a trip drives the task's outputs to their safe values."))

PROGRAM_ENTRY = Section("programs[]", (
    Key("type", "string", REQUIRED, "a registered program type (see below)"),
), doc="A program: its type, the rest are the type's parameters.", open=True)

DRIVER_ENTRY = Section("io[]", (
    Key("type", "string", REQUIRED, "a registered driver type (see below)"),
    Key("task", "string", None, "the task whose scans drive it; default the first task"),
), doc="An I/O driver: its type and task, the rest are the type's parameters.", open=True)

TASK = declare("tasks[]", Section("tasks[]", (
    Key("name", "string", REQUIRED, "unique task name"),
    Key("interval", "number", REQUIRED, "scan period", units="s", gt=0.0, max=MAX_INTERVAL_S),
    Key("priority", "integer", 0, "smaller = more urgent (IEC)", min=-1000, max=1000),
    Key("overrun", "string", "skip", "skip: a late scan drops the missed slots (counted); "
        "catch_up: runs them back to back", choices=("skip", "catch_up")),
    Key("watchdog", "mapping", {}, "see tasks[].watchdog", section=WATCHDOG),
    Key("outputs", "list", None, "the outputs this task drives to their safe values on a "
        "fault and at the end of the run",
        item="var", directions=("output",)),
    Key("programs", "list", [], "run in this order every scan", section=PROGRAM_ENTRY),
), doc="A cyclic task."))

TOP = declare("top level", Section("top level", (
    Key("runtime", "mapping", {}, "see runtime", section=RUNTIME, allow_none=True),
    Key("image", "list", [], "see image[]", section=IMAGE_VAR, allow_none=True),
    Key("io", "list", [], "I/O drivers", section=DRIVER_ENTRY, allow_none=True),
    Key("tasks", "list", REQUIRED, "see tasks[] (at least one)", section=TASK),
), doc="A runtime configuration file (`softplc run FILE`)."))
declare("io[]", DRIVER_ENTRY)
declare("tasks[].programs[]", PROGRAM_ENTRY)


def _check_value(v: Any, vtype: str, where: str) -> Any:
    kind = _VAR_TYPES[vtype]
    ok = (isinstance(v, bool) if kind == "bool"
          else (isinstance(v, int) and not isinstance(v, bool)) if kind == "int"
          else (isinstance(v, (int, float)) and not isinstance(v, bool)))
    if not ok:
        raise fail(where, f"must be a {vtype} value, got {_tname(v)} {show(v)}")
    if kind == "int":
        lo, hi = _INT_RANGE[vtype]
        return check_int(v, where, min=lo, max=hi)
    return v if kind == "bool" else check_number(v, where)


def _parse_runtime(d: dict[str, Any]) -> RuntimeConfig:
    return RuntimeConfig(**{k: d[k] for k in RUNTIME.names})


def _parse_image(items: list[dict[str, Any]], where: str) -> list[ImageVar]:
    out: list[ImageVar] = []
    seen: set[str] = set()
    for i, d in enumerate(items):
        w = key_path(where, i)
        name, vtype, direction = d["name"], d["type"], d["direction"]
        if not name.isidentifier():
            raise fail(key_path(w, "name"), f"must be an identifier, got {show(name)}")
        if name in seen:
            raise fail(key_path(w, "name"), f"variable {name!r} declared twice")
        seen.add(name)
        default_initial = {"bool": False, "int": 0, "float": 0.0}[_VAR_TYPES[vtype]]
        initial = d["initial"] if d["initial"] is not None else default_initial
        initial = _check_value(initial, vtype, key_path(w, "initial"))
        safe = d["safe"]
        if safe is not None:
            safe = _check_value(safe, vtype, key_path(w, "safe"))
            if direction != "output":
                raise fail(key_path(w, "safe"), "only outputs have a safe value")
        out.append(ImageVar(name=name, type=vtype, initial=initial, direction=direction,
                            safe=safe))
    return out


def _parse_task(d: dict[str, Any], where: str, image_names: set[str],
                declarations: dict[str, ImageVar]) -> TaskConfig:
    outputs = d["outputs"]
    ow = key_path(where, "outputs")
    for i, n in enumerate(outputs or []):
        if n not in image_names:
            raise fail(key_path(ow, i), f"no image variable {show(n)} is declared")
        if declarations[n].direction != "output":
            raise fail(key_path(ow, i), f"image variable {n!r} is "
                                        f"{declarations[n].direction}, must be output")
    programs = []
    for i, p in enumerate(d["programs"]):
        pw = key_path(key_path(where, "programs"), i)
        params = {k: v for k, v in p.items() if k != "type"}
        programs.append(ProgramConfig(type=p["type"], params=params, where=pw))
    interval = d["interval"]
    if round(interval * 1e9) < 1:  # the scan grid is kept in integer nanoseconds
        raise fail(key_path(where, "interval"), f"must be at least 1 ns, got {interval:g}")
    wd = d["watchdog"]
    return TaskConfig(
        name=d["name"], interval=interval, priority=d["priority"], overrun=d["overrun"],
        watchdog=WatchdogConfig(max_exec_s=wd.get("max_exec_s"),
                                max_consecutive_overruns=wd.get("max_consecutive_overruns")),
        outputs=outputs, programs=programs, where=where)


def parse_config(data: Any, source: str = "<config>") -> Config:
    """Validate a loaded YAML document into a Config (no factories are called here)."""
    root = f"{source}:"
    if data is None:
        raise fail(root, "the file is empty")
    d = TOP.check(data, root)
    if not d["tasks"]:
        raise fail(key_path(root, "tasks"), "at least one task is needed")
    runtime = _parse_runtime(d["runtime"] if d["runtime"] is not None else
                             RUNTIME.check({}, key_path(root, "runtime")))
    image = _parse_image(d["image"] or [], key_path(root, "image"))
    declarations = {v.name: v for v in image}
    names = set(declarations)
    tasks = [_parse_task(t, key_path(key_path(root, "tasks"), i), names, declarations)
             for i, t in enumerate(d["tasks"])]
    seen: set[str] = set()
    for t in tasks:
        if t.name in seen:
            raise fail(key_path(t.where, "name"), f"task name {t.name!r} used twice")
        seen.add(t.name)
    io: list[DriverConfig] = []
    for i, entry in enumerate(d["io"] or []):
        w = key_path(key_path(root, "io"), i)
        task = entry["task"] if entry["task"] is not None else tasks[0].name
        if task not in seen:
            raise fail(key_path(w, "task"), f"no task {show(task)} (tasks: {', '.join(seen)})")
        params = {k: v for k, v in entry.items() if k not in ("type", "task")}
        io.append(DriverConfig(type=entry["type"], params=params, where=w, task=task))
    return Config(path=source, runtime=runtime, image=image, io=io, tasks=tasks)


def load_yaml(path: str | os.PathLike[str]) -> Any:
    """Read a bounded YAML file (see plc_runtime.config.loader); ConfigError naming it.

    For every YAML file of ours (runtime configurations, the io-node's configuration).
    """
    src = str(path)
    try:
        return load_yaml_file(src)
    except FileNotFoundError:
        raise ConfigError(f"{src}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{src}: is a directory, not a file") from None
    except OSError as exc:
        raise fail(f"{src}:", f"cannot read: {exc.strerror or exc}") from None
    except YAMLLimitError as exc:
        raise fail(f"{src}:", str(exc)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise fail(f"{src}:", f"invalid YAML{at}: {problem}") from None
    except (ValueError, RecursionError, MemoryError) as exc:  # e.g. int digit limit
        raise fail(f"{src}:", f"invalid YAML: {type(exc).__name__}: {exc}") from None


def load_config(path: str | os.PathLike[str]) -> Config:
    """Read and validate a YAML file; every problem is a ConfigError naming the file."""
    src = str(path)
    return parse_config(load_yaml(src), src)


__all__ = ["REQUIRED", "MAX_ERROR_CHARS", "ConfigError", "show", "key_path", "fail",
           "check_mapping", "check_number", "check_int", "check_bool", "check_str",
           "check_var", "check_pair", "KINDS", "Key", "Section", "declare", "declared_sections",
           "check_keys", "get_float", "get_int", "get_bool", "get_str", "get_list",
           "get_dict", "get_var", "RuntimeConfig", "ProgramConfig", "DriverConfig",
           "WatchdogConfig", "TaskConfig", "Config", "MAX_INTERVAL_S", "MAX_DURATION_S",
           "RUNTIME", "IMAGE_VAR", "WATCHDOG", "PROGRAM_ENTRY", "DRIVER_ENTRY", "TASK",
           "TOP", "parse_config", "load_yaml", "load_config"]
