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
from pathlib import Path
from typing import Any

from function_blocks.standard import CTU, TON
from identification.fileio import atomic_write
from plc_runtime.config.schema import (
    REQUIRED,
    Key,
    Section,
    check_number,
    declare,
    fail,
    key_path,
    show,
)
from plc_runtime.core.program import Program, ScanContext

log = logging.getLogger(__name__)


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


SETPOINT_PARAMS = declare("program setpoint", Section("setpoint", (
    Key("out", "var", REQUIRED, "REAL variable the schedule writes", types=("REAL", "LREAL")),
    Key("steps", "list", REQUIRED, "[[t, value], ...]: from t (s) on, value (finite)"),
), doc="A piecewise-constant schedule."))


def make_setpoint(params: dict[str, Any], where: str, build: Any) -> SetpointSchedule:
    p = SETPOINT_PARAMS.check(params, where, build.image)
    steps = []
    sw = key_path(where, "steps")
    for i, s in enumerate(p["steps"]):
        w = key_path(sw, i)
        if not isinstance(s, list) or len(s) != 2:
            raise fail(w, f"must be [t, value] (two numbers), got {show(s)}")
        steps.append((check_number(s[0], key_path(w, 0), min=0.0, max=1e12),
                      check_number(s[1], key_path(w, 1), min=-1e300, max=1e300)))
    if not steps:
        raise fail(sw, "at least one step is needed")
    return SetpointSchedule(p["out"], steps)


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
        sp = image[str(self.sp)] if self._sp_var else self.sp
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


PID_LOOP_PARAMS = declare("program pid_loop", Section("pid_loop", (
    Key("pv", "var", REQUIRED, "measured value (REAL)", types=("REAL", "LREAL")),
    Key("out", "var", REQUIRED, "controller output (REAL)", types=("REAL", "LREAL")),
    Key("sp", "number|var", REQUIRED, "set point: a number or a REAL variable",
        types=("REAL", "LREAL"), min=-1e300, max=1e300),
    Key("kp", "number", REQUIRED, "proportional gain", min=0.0, max=1e12),
    Key("ti", "number", REQUIRED, "integral time", units="s", gt=0.0, max=1e12),
    Key("td", "number", 0.0, "derivative time", units="s", min=0.0, max=1e12),
    Key("umin", "number", -1e9, "output lower limit"),
    Key("umax", "number", 1e9, "output upper limit, > umin"),
), doc="A PID from pv to out; starts bumplessly from out's current value."))


def make_pid_loop(params: dict[str, Any], where: str, build: Any) -> PIDLoop:
    p = PID_LOOP_PARAMS.check(params, where, build.image)
    try:
        from function_blocks.pid import PID
    except ImportError as exc:
        raise fail(where, f"pid_loop needs function_blocks.pid.PID: {exc}") from exc
    if not p["umin"] < p["umax"]:
        raise fail(key_path(where, "umax"), f"must be > umin ({p['umin']}), got {p['umax']}")
    pid = PID(K=p["kp"], Ti=p["ti"], Td=p["td"], u_min=p["umin"], u_max=p["umax"])
    return PIDLoop(pid, p["pv"], p["out"], p["sp"])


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


BLINK_PARAMS = declare("program blink", Section("blink", (
    Key("out", "var", REQUIRED, "BOOL variable", types=("BOOL",)),
    Key("t_on", "number", 0.5, "time on", units="s", gt=0.0, max=1e9),
    Key("t_off", "number", 0.5, "time off", units="s", gt=0.0, max=1e9),
), doc="A blinker of two TONs."))


def make_blink(params: dict[str, Any], where: str, build: Any) -> Blink:
    p = BLINK_PARAMS.check(params, where, build.image)
    return Blink(p["out"], p["t_on"], p["t_off"])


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


COUNTER_PARAMS = declare("program counter", Section("counter", (
    Key("input", "var", REQUIRED, "BOOL variable whose rising edges are counted",
        types=("BOOL",)),
    Key("out", "var", REQUIRED, "INT variable: the count", types=("INT", "DINT")),
    Key("preset", "integer", 10, "done when the count reaches it", min=0, max=2**31 - 1),
    Key("done", "var", None, "BOOL variable: count >= preset", types=("BOOL",)),
    Key("reset", "var", None, "BOOL variable: TRUE resets the count", types=("BOOL",)),
), doc="A CTU counting rising edges."))


def make_counter(params: dict[str, Any], where: str, build: Any) -> Counter:
    p = COUNTER_PARAMS.check(params, where, build.image)
    return Counter(p["input"], p["out"], p["preset"], p["done"], p["reset"])


class Increment(Program):
    name = "increment"

    def __init__(self, var: str) -> None:
        self.var = var

    def run(self, ctx: ScanContext) -> None:
        image = ctx.image
        image[self.var] = image[self.var] + 1


INCREMENT_PARAMS = declare("program increment", Section("increment", (
    Key("var", "var", REQUIRED, "INT variable, +1 per scan", types=("INT", "DINT")),
), doc="Adds 1 per scan (the trivial program)."))


def make_increment(params: dict[str, Any], where: str, build: Any) -> Increment:
    return Increment(INCREMENT_PARAMS.check(params, where, build.image)["var"])


class StopAfter(Program):
    name = "stop_after"

    def __init__(self, t: float) -> None:
        self.t = t

    def run(self, ctx: ScanContext) -> None:
        if ctx.now >= self.t - 1e-12:
            stop = getattr(ctx, "request_stop", None)
            if stop is not None:
                stop(f"stop_after {self.t} s")


STOP_AFTER_PARAMS = declare("program stop_after", Section("stop_after", (
    Key("t", "number", REQUIRED, "stop at the first scan with now >= t", units="s",
        min=0.0, max=1e12),
), doc="Ends the run."))


def make_stop_after(params: dict[str, Any], where: str, build: Any) -> StopAfter:
    return StopAfter(STOP_AFTER_PARAMS.check(params, where, build.image)["t"])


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

    def open(self) -> None:
        """Check before the first scan that the CSV can be written (directory, name,
        permission): a trace that cannot be written stops the start (exit 3 with the
        reason) instead of losing the recording at the end of the run."""
        if self.path is None:
            return
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "w", encoding="utf-8"):
                pass
            tmp.unlink()
        except OSError as exc:
            raise OSError(f"trace: cannot write {self.path}: {exc.strerror or exc}") from None

    def close(self) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.path, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t", *self.variables])
            w.writerows(self.rows)
        log.info("trace: %d rows written to %s", len(self.rows), self.path)


TRACE_PARAMS = declare("program trace", Section("trace", (
    Key("vars", "list", REQUIRED, "image variables to record", item="var"),
    Key("file", "string", "trace.csv", "CSV file name inside runtime.out"),
    Key("every", "integer", 1, "record every N-th scan", min=1, max=10**9),
), doc="Records t and variables in memory; writes a CSV into runtime.out at the end."))


def make_trace(params: dict[str, Any], where: str, build: Any) -> Trace:
    p = TRACE_PARAMS.check(params, where, build.image)
    file = p["file"]
    fw = key_path(where, "file")
    if not file or "\x00" in file or Path(file).is_absolute() or ".." in Path(file).parts:
        raise fail(fw, f"must be a file name inside runtime.out, got {show(file)}")
    if len(file) > 255 or any(len(part) > 255 for part in Path(file).parts):
        raise fail(fw, f"name too long ({len(file)} characters; a name may have 255)")
    out = build.runtime.out
    path = None if out is None else Path(out) / file
    return Trace(p["vars"], path, p["every"])


__all__ = ["SetpointSchedule", "SETPOINT_PARAMS", "make_setpoint", "PIDLoop",
           "PID_LOOP_PARAMS", "make_pid_loop", "Blink", "BLINK_PARAMS", "make_blink",
           "Counter", "COUNTER_PARAMS", "make_counter", "Increment", "INCREMENT_PARAMS",
           "make_increment", "StopAfter", "STOP_AFTER_PARAMS", "make_stop_after", "Trace",
           "TRACE_PARAMS", "make_trace"]
