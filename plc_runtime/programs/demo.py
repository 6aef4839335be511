"""Small program types for demos, the scan-jitter benchmark and tests.

Registered types (parameters; ``var`` = a declared image variable):

- ``pid_loop``: ``{pv: var, out: var, sp: number | var, kp, ti, td: 0, umin, umax}``:
  a PID (``function_blocks.pid.PID``) from pv to out; it starts bumplessly from the
  current value of ``out`` (one scan in MANUAL, then AUTO).
- ``setpoint``: ``{out: var, steps: [[t, value], ...]}``: a piecewise-constant schedule
  (value of the last step with t <= now; the first step's value before it).
- ``blink``: ``{out: BOOL var, t_on: s, t_off: s}``: a blinker of two TONs.
- ``counter``: ``{input: BOOL var, out: INT var, preset: int, done: BOOL var?,
  reset: BOOL var?}``: a CTU counting rising edges.
- ``increment``: ``{var: INT var}``: adds 1 per scan (the "trivial program").
- ``stop_after``: ``{t: s}``: asks the executor to stop at the first scan with now >= t.
- ``trace``: ``{vars: [var, ...], file: trace.csv, every: 1}``: records ``t`` and the
  variables every ``every`` scans, in memory; at the end of the run writes a CSV into
  ``runtime.out`` when that is set.

None of them reads a clock or does I/O in the scan: time comes from ``ctx``.
"""

from __future__ import annotations

import csv
import logging
import os
from pathlib import Path
from typing import Any

from function_blocks.standard import CTU, TON
from plc_runtime.config.schema import (
    check_keys,
    fail,
    get_float,
    get_int,
    get_list,
    get_str,
    get_var,
    key_path,
)
from plc_runtime.core.program import Program, ScanContext

log = logging.getLogger(__name__)


def _var_of_type(params: dict[str, Any], key: str, where: str, build: Any,
                 types: tuple[str, ...], default: Any = ...) -> str | None:
    image = build.image
    if default is ...:
        name = get_var(params, key, where, image.names())
    else:
        name = get_var(params, key, where, image.names(), default)
    if name is not None and image.declaration(name).type not in types:
        raise fail(key_path(where, key), f"image variable {name!r} must be "
                                         f"{' or '.join(types)}")
    return name


class SetpointSchedule(Program):
    name = "setpoint"

    def __init__(self, out: str, steps: list[tuple[float, float]]) -> None:
        self.out = out
        self.steps = sorted(steps)
        self._i = 0

    def run(self, ctx: ScanContext) -> None:
        steps, i = self.steps, self._i
        while i + 1 < len(steps) and steps[i + 1][0] <= ctx.now + 1e-12:
            i += 1
        self._i = i
        ctx.image[self.out] = steps[i][1]


def make_setpoint(params: dict[str, Any], where: str, build: Any) -> SetpointSchedule:
    check_keys(params, {"out", "steps"}, where, required={"out", "steps"})
    out = _var_of_type(params, "out", where, build, ("REAL", "LREAL"))
    steps = []
    sw = key_path(where, "steps")
    for i, s in enumerate(get_list(params, "steps", where)):
        if (not isinstance(s, list) or len(s) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in s)):
            raise fail(key_path(sw, i), f"must be [t, value] (two numbers), got {s!r}")
        steps.append((float(s[0]), float(s[1])))
    if not steps:
        raise fail(sw, "at least one step is needed")
    return SetpointSchedule(out, steps)


class PIDLoop(Program):
    """pv -> PID -> out, setpoint a constant or an image variable."""

    name = "pid_loop"

    def __init__(self, pid: Any, pv: str, out: str, sp: float | str) -> None:
        self.pid = pid
        self.pv = pv
        self.out = out
        self.sp = sp
        self._sp_var = isinstance(sp, str)
        self._first = True

    def run(self, ctx: ScanContext) -> None:
        image = ctx.image
        sp = image[self.sp] if self._sp_var else self.sp
        if self._first:
            # Start bumplessly from the output's current value (e.g. the plant's operating
            # point the sim_plant driver wrote): one scan in MANUAL, then AUTO.
            self._first = False
            pid = self.pid(ctx.dt, mode_req="MANUAL", u_man=image[self.out], r=sp,
                           y=image[self.pv])
            self.pid.mode_req = "AUTO"
        else:
            pid = self.pid(ctx.dt, r=sp, y=image[self.pv])
        image[self.out] = pid.u


def make_pid_loop(params: dict[str, Any], where: str, build: Any) -> PIDLoop:
    check_keys(params, {"pv", "out", "sp", "kp", "ti", "td", "umin", "umax"}, where,
               required={"pv", "out", "sp", "kp", "ti"})
    try:
        from function_blocks.pid import PID
    except ImportError as exc:
        raise fail(where, f"pid_loop needs function_blocks.pid.PID: {exc}") from exc
    pv = _var_of_type(params, "pv", where, build, ("REAL", "LREAL"))
    out = _var_of_type(params, "out", where, build, ("REAL", "LREAL"))
    sp: float | str
    if isinstance(params.get("sp"), str):
        sp = _var_of_type(params, "sp", where, build, ("REAL", "LREAL"))
    else:
        sp = get_float(params, "sp", where)
    kp = get_float(params, "kp", where)
    ti = get_float(params, "ti", where, gt=0.0)
    td = get_float(params, "td", where, 0.0, min=0.0)
    umin = get_float(params, "umin", where, -1e9)
    umax = get_float(params, "umax", where, 1e9)
    if not umin < umax:
        raise fail(key_path(where, "umax"), f"must be > umin ({umin}), got {umax}")
    if kp < 0:
        raise fail(key_path(where, "kp"), f"must be >= 0, got {kp}")
    pid = PID(K=kp, Ti=ti, Td=td, u_min=umin, u_max=umax)
    return PIDLoop(pid, pv, out, sp)


class Blink(Program):
    name = "blink"

    def __init__(self, out: str, on: float, off: float) -> None:
        self.out = out
        self.t_off = TON(PT=off)
        self.t_on = TON(PT=on)

    def run(self, ctx: ScanContext) -> None:
        dt = ctx.dt
        self.t_off(dt, IN=not self.t_on.Q)
        self.t_on(dt, IN=self.t_off.Q)
        ctx.image[self.out] = self.t_off.Q


def make_blink(params: dict[str, Any], where: str, build: Any) -> Blink:
    check_keys(params, {"out", "t_on", "t_off"}, where, required={"out"})
    out = _var_of_type(params, "out", where, build, ("BOOL",))
    return Blink(out, get_float(params, "t_on", where, 0.5, gt=0.0),
                 get_float(params, "t_off", where, 0.5, gt=0.0))


class Counter(Program):
    name = "counter"

    def __init__(self, inp: str, out: str, preset: int, done: str | None,
                 reset: str | None) -> None:
        self.inp, self.out, self.done, self.reset = inp, out, done, reset
        self.ctu = CTU(PV=preset)

    def run(self, ctx: ScanContext) -> None:
        image = ctx.image
        r = image[self.reset] if self.reset is not None else False
        self.ctu(ctx.dt, CU=image[self.inp], R=r)
        image[self.out] = self.ctu.CV
        if self.done is not None:
            image[self.done] = self.ctu.Q


def make_counter(params: dict[str, Any], where: str, build: Any) -> Counter:
    check_keys(params, {"input", "out", "preset", "done", "reset"}, where,
               required={"input", "out"})
    return Counter(_var_of_type(params, "input", where, build, ("BOOL",)),
                   _var_of_type(params, "out", where, build, ("INT", "DINT")),
                   get_int(params, "preset", where, 10, min=0),
                   _var_of_type(params, "done", where, build, ("BOOL",), None),
                   _var_of_type(params, "reset", where, build, ("BOOL",), None))


class Increment(Program):
    name = "increment"

    def __init__(self, var: str) -> None:
        self.var = var

    def run(self, ctx: ScanContext) -> None:
        image = ctx.image
        image[self.var] = image[self.var] + 1


def make_increment(params: dict[str, Any], where: str, build: Any) -> Increment:
    check_keys(params, {"var"}, where, required={"var"})
    return Increment(_var_of_type(params, "var", where, build, ("INT", "DINT")))


class StopAfter(Program):
    name = "stop_after"

    def __init__(self, t: float) -> None:
        self.t = t

    def run(self, ctx: ScanContext) -> None:
        if ctx.now >= self.t - 1e-12:
            stop = getattr(ctx, "request_stop", None)
            if stop is not None:
                stop(f"stop_after {self.t} s")


def make_stop_after(params: dict[str, Any], where: str, build: Any) -> StopAfter:
    check_keys(params, {"t"}, where, required={"t"})
    return StopAfter(get_float(params, "t", where, min=0.0))


class Trace(Program):
    """Records t and image variables; the CSV is written at ``close``."""

    name = "trace"

    def __init__(self, variables: list[str], path: Path | None, every: int = 1) -> None:
        self.variables = list(variables)
        self.path = path
        self.every = every
        self.rows: list[tuple[Any, ...]] = []
        self._n = 0

    def run(self, ctx: ScanContext) -> None:
        n = self._n
        self._n = n + 1
        if n % self.every:
            return
        image = ctx.image
        self.rows.append((ctx.now, *[image[v] for v in self.variables]))

    def close(self) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["t", *self.variables])
            w.writerows(self.rows)
        os.replace(tmp, self.path)
        log.info("trace: %d rows written to %s", len(self.rows), self.path)


def make_trace(params: dict[str, Any], where: str, build: Any) -> Trace:
    check_keys(params, {"vars", "file", "every"}, where, required={"vars"})
    names = build.image.names()
    vw = key_path(where, "vars")
    variables = get_list(params, "vars", where)
    for i, v in enumerate(variables):
        if v not in names:
            raise fail(key_path(vw, i), f"no image variable {v!r} is declared")
    file = get_str(params, "file", where, "trace.csv")
    out = build.runtime.out
    path = None if out is None else Path(out) / file
    return Trace(variables, path, get_int(params, "every", where, 1, min=1))
