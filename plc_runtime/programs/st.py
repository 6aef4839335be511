"""Program type ``st``: run a Structured Text FUNCTION_BLOCK or PROGRAM from a .st file.

Configuration (a task's ``programs`` entry)::

    - type: st
      source: my_loop.st          # relative to the configuration file
      block: MyLoop               # a FUNCTION_BLOCK or PROGRAM declared in it
      inputs:  {pv: level, sp: setpoint}   # VAR_INPUT <- image variable, every scan
      outputs: {u: pump}                   # VAR_OUTPUT -> image variable, every scan
      set: {K: 2.0, mode_req: AUTO}        # VAR_INPUT <- constant, once at start (optional)
      library: true               # the shipped library (PID, Autotuner, ...) is visible

The source is compiled (``function_blocks.st``) when the configuration is built, so a
syntax or support error is a configuration error naming the file, its line and the
construct (exit 2, nothing started). Each scan: the mapped inputs are read from the image,
a VAR_INPUT named ``dt`` gets the scan's dt, the block runs once, the mapped outputs are
written. An IEC run-time error in the block (array index out of range) faults the task
like any program exception: its outputs go to their safe values.

Watchdog: before each scan the block's deadline is set from the task's ``max_exec_s``
(``ctx.deadline``); the compiled code checks it at every loop back-edge and recursive
call, so a runaway loop (``WHILE TRUE DO ... END_WHILE``) is stopped mid-scan: the task
faults with "watchdog", naming the task, the program and the loop's line.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from function_blocks.base import FunctionBlock
from function_blocks.st import STError, compile_files
from function_blocks.st.errors import STWatchdogExpired
from function_blocks.st.model import CYCLE_TIME_INPUT
from function_blocks.st.runtime import WATCHDOG
from plc_runtime.config.schema import REQUIRED, Key, Section, declare, fail, key_path
from plc_runtime.core.executor import WatchdogStop
from plc_runtime.core.program import Program, ScanContext

log = logging.getLogger(__name__)

_IMAGE_TYPES = {bool: ("BOOL",), int: ("INT", "DINT"), float: ("REAL", "LREAL")}


class STProgram(Program):
    """One instance of a compiled ST block wired to the process image."""

    name = "st"

    def __init__(self, block: Any, inputs: dict[str, str], outputs: dict[str, str],
                 settings: dict[str, Any]) -> None:
        self.block = block
        self.name = f"st:{type(block).__name__}"
        self._inputs = list(inputs.items())
        self._outputs = list(outputs.items())
        for name, value in settings.items():
            setattr(block, name, value)

    def run(self, ctx: ScanContext) -> None:
        image, fb = ctx.image, self.block
        for member, var in self._inputs:
            setattr(fb, member, image[var])
        WATCHDOG.deadline = getattr(ctx, "deadline", math.inf)
        try:
            fb.execute(ctx.dt)
        except STWatchdogExpired as exc:
            raise WatchdogStop(self.name, str(exc)) from None
        finally:
            WATCHDOG.deadline = math.inf
        for member, var in self._outputs:
            image[var] = getattr(fb, member)


def _coerce_setting(value: Any, decl: Any, where: str) -> Any:
    t = decl.type
    if t is bool and isinstance(value, bool):
        return value
    if t is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if t is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if t is str and isinstance(value, str):
        return value
    raise fail(where, f"must be {t.__name__}, got {value!r}")


ST_PARAMS = declare("program st", Section("st", (
    Key("source", "string", REQUIRED, "the .st file (relative to the configuration file)"),
    Key("block", "string", REQUIRED, "a FUNCTION_BLOCK or PROGRAM declared in it"),
    Key("inputs", "mapping", {}, "VAR_INPUT <- image variable, every scan",
        allow_none=True),
    Key("outputs", "mapping", {}, "VAR_OUTPUT -> image variable, every scan",
        allow_none=True),
    Key("set", "mapping", {}, "VAR_INPUT <- constant, once at start",
        allow_none=True),
    Key("library", "bool", True, "the shipped library (PID, Autotuner, ...) is visible"),
), doc="A Structured Text block compiled when the configuration is built (docs/ST.md)."))


def make_st_program(params: dict[str, Any], where: str, build: Any) -> STProgram:
    cfg = ST_PARAMS.check(params, where)
    source, block_name, use_library = cfg["source"], cfg["block"], cfg["library"]
    path = build.resolve(source)
    if not path.is_file():
        raise fail(key_path(where, "source"), f"no such file: {path}")
    try:
        unit = compile_files([path], with_library=use_library)
    except STError as exc:
        raise fail(key_path(where, "source"), str(exc)) from exc
    for note in unit.notes:  # pragmas: no effect here, said once at build time
        log.info("%s: %s", where, note)
    if block_name not in unit:
        raise fail(key_path(where, "block"), f"{block_name!r} is not declared in {source}")
    cls = unit[block_name]
    if not (isinstance(cls, type) and issubclass(cls, FunctionBlock)):
        raise fail(key_path(where, "block"),
                   f"{block_name!r} is a FUNCTION; a FUNCTION_BLOCK or PROGRAM is needed")
    ins, outs = cls.inputs(), cls.outputs()
    image = build.image

    def mapping(key: str, members: dict[str, Any], kind: str) -> dict[str, str]:
        raw = cfg[key] or {}
        out = {}
        for member, var in raw.items():
            p = key_path(key_path(where, key), member)
            found = next((m for m in members if m.lower() == str(member).lower()), None)
            if found is None:
                raise fail(p, f"{block_name} has no {kind} {member!r} "
                              f"(has: {', '.join(members) or 'none'})")
            if not isinstance(var, str) or var not in image.names():
                raise fail(p, f"{var!r} is not a declared image variable")
            allowed = _IMAGE_TYPES.get(members[found].type)
            if allowed is None or image.declaration(var).type not in allowed:
                raise fail(p, f"{block_name}.{found} ({members[found].type.__name__}) cannot "
                              f"be wired to image variable {var!r} "
                              f"({image.declaration(var).type})")
            out[found] = var
        return out

    inputs = mapping("inputs", ins, "VAR_INPUT")
    outputs = mapping("outputs", outs, "VAR_OUTPUT")
    if CYCLE_TIME_INPUT in inputs:
        raise fail(key_path(key_path(where, "inputs"), CYCLE_TIME_INPUT),
                   "dt is the scan's cycle time, written by the runtime")
    settings = {}
    raw_set = cfg["set"] or {}
    for member, value in raw_set.items():
        p = key_path(key_path(where, "set"), member)
        found = next((m for m in ins if m.lower() == str(member).lower()), None)
        if found is None:
            raise fail(p, f"{block_name} has no VAR_INPUT {member!r}")
        settings[found] = _coerce_setting(value, ins[found], p)
    return STProgram(cls(), inputs, outputs, settings)
