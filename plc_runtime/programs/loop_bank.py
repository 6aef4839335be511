"""Program type ``pid_bank``: a plant's PID loops in one program, executed as arrays.

Configuration (a ``programs:`` entry)::

    - type: pid_bank
      defaults: {kp: 1.0, ti: 20.0, umin: 0.0, umax: 100.0}   # every loop, unless it says
      loops:
        - {name: TIC101, pv: T101, out: V101, sp: 50.0}
        - {name: FIC102, pv: F102, out: V102, sp: F102_SP, kp: 0.4, ti: 3.0}

Each loop is what a ``pid_loop`` program is — a PID block from ``pv`` to ``out``, the
setpoint a number or an image variable, started bumplessly from ``out``'s current value
(one scan in MANUAL, then AUTO) — and behaves exactly so, scan for scan
(:mod:`function_blocks.pid_bank`); the bank only removes the per-loop interpreter cost.
``program.loop(NAME)`` is a loop's PID block variables (mode, parameters, output) for an
operator or another program.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from function_blocks.pid_bank import LoopView, PIDBank
from plc_runtime.config.schema import REQUIRED, Key, Section, declare, fail, key_path, show
from plc_runtime.core.image import RealBlock
from plc_runtime.core.program import Program, ScanContext

_REAL = ("REAL", "LREAL")

LOOP = Section("pid_bank loop", (
    Key("name", "string", None, "the loop's tag (default loopN)", allow_none=True),
    Key("pv", "var", REQUIRED, "measured value (REAL)", types=_REAL),
    Key("out", "var", REQUIRED, "controller output (REAL)", types=_REAL),
    Key("sp", "number|var", REQUIRED, "set point: a number or a REAL variable", types=_REAL,
        min=-1e300, max=1e300),
    Key("kp", "number", REQUIRED, "proportional gain", min=0.0, max=1e12),
    Key("ti", "number", REQUIRED, "integral time", units="s", gt=0.0, max=1e12),
    Key("td", "number", 0.0, "derivative time", units="s", min=0.0, max=1e12),
    Key("umin", "number", -1e9, "output lower limit"),
    Key("umax", "number", 1e9, "output upper limit, > umin"),
    Key("rate_limit", "number", 0.0, "|du/dt| in AUTO, 0: none", units="1/s", min=0.0),
    Key("reverse", "bool", False, "reverse action (e = y - r)"),
), doc="One loop of a pid_bank; any key but name, pv and out may come from defaults.")

PID_BANK_PARAMS = declare("program pid_bank", Section("pid_bank", (
    Key("loops", "list", REQUIRED, "the loops: one mapping per loop (see pid_bank loop)",
        min_items=1),
    Key("defaults", "mapping", None, "values for every loop that does not set them",
        allow_none=True),
), doc="Many PID loops in one program, executed as arrays; each behaves as a pid_loop."))
declare("program pid_bank loop", LOOP)

_DEFAULTABLE = tuple(n for n in LOOP.names if n not in ("name", "pv", "out"))


class LoopBank(Program):
    """The loops of one ``pid_bank`` program (see the module docstring)."""

    name = "pid_bank"

    def __init__(self, bank: PIDBank, names: list[str], pv: RealBlock, out: RealBlock,
                 sp_const: np.ndarray, sp_vars: RealBlock | None,
                 sp_index: np.ndarray) -> None:
        self.bank = bank
        self.names = names
        self._index = {name: j for j, name in enumerate(names)}
        self._pv, self._out = pv, out
        self._sp = sp_const.copy()
        self._sp_vars, self._sp_index = sp_vars, sp_index
        self._first = True

    def loop(self, name: str) -> LoopView:
        """The PID block variables of loop ``name``."""
        try:
            return self.bank.loop(self._index[name])
        except KeyError:
            raise KeyError(f"pid_bank has no loop {name!r}") from None

    def run(self, ctx: ScanContext) -> None:
        if self._sp_vars is not None:
            self._sp[self._sp_index] = self._sp_vars.read()
        y = self._pv.read()
        if self._first:  # start bumplessly from the outputs' current values
            self._first = False
            u_now = self._out.read()
            for j in range(self.bank.n):
                view = self.bank.loop(j)
                view.mode_req = "MANUAL"
                view.u_man = float(u_now[j])
            u = self.bank.execute(ctx.dt, self._sp, y)
            for j in range(self.bank.n):
                self.bank.loop(j).mode_req = "AUTO"
        else:
            u = self.bank.execute(ctx.dt, self._sp, y)
        self._out.write(u)


def _loop_entries(params: dict[str, Any], where: str, image: Any) -> list[dict[str, Any]]:
    """Each loop's validated keys, the defaults filled in under the loop's own values."""
    defaults = params.get("defaults") or {}
    dw = key_path(where, "defaults")
    for key in defaults:
        if key not in _DEFAULTABLE:
            raise fail(key_path(dw, key), f"not a default a loop can take (one of "
                                          f"{', '.join(_DEFAULTABLE)})")
    loops = []
    lw = key_path(where, "loops")
    for i, entry in enumerate(params["loops"]):
        p = key_path(lw, i)
        if not isinstance(entry, dict):
            raise fail(p, f"must be a mapping (pv, out, sp, kp, ti, ...), got {show(entry)}")
        loop = LOOP.check({**defaults, **entry}, p, image)
        if not loop["umin"] < loop["umax"]:
            raise fail(key_path(p, "umax"), f"must be > umin ({loop['umin']}), "
                                            f"got {loop['umax']}")
        loop["name"] = loop["name"] or f"loop{i}"
        loops.append(loop)
    return loops


def _unique(loops: list[dict[str, Any]], key: str, where: str) -> None:
    seen: dict[str, int] = {}
    for i, loop in enumerate(loops):
        if loop[key] in seen:
            raise fail(key_path(key_path(key_path(where, "loops"), i), key),
                       f"{loop[key]!r} is already loop {seen[loop[key]]}'s {key}")
        seen[loop[key]] = i


def make_pid_bank(params: dict[str, Any], where: str, build: Any) -> LoopBank:
    """Registry factory of program type ``pid_bank`` (see the module docstring)."""
    p = PID_BANK_PARAMS.check(params, where, build.image)
    loops = _loop_entries(p, where, build.image)
    _unique(loops, "name", where)
    _unique(loops, "out", where)
    bank = PIDBank(len(loops), K=[lp["kp"] for lp in loops], Ti=[lp["ti"] for lp in loops],
                   Td=[lp["td"] for lp in loops], u_min=[lp["umin"] for lp in loops],
                   u_max=[lp["umax"] for lp in loops],
                   rate_limit=[lp["rate_limit"] for lp in loops],
                   reverse=[lp["reverse"] for lp in loops])
    image = build.image
    sp_const = np.array([0.0 if isinstance(lp["sp"], str) else lp["sp"] for lp in loops])
    sp_index = np.array([j for j, lp in enumerate(loops) if isinstance(lp["sp"], str)],
                        dtype=int)
    sp_vars = (image.real_block([loops[j]["sp"] for j in sp_index.tolist()])
               if sp_index.size else None)
    return LoopBank(bank, [lp["name"] for lp in loops],
                    image.real_block([lp["pv"] for lp in loops]),
                    image.real_block([lp["out"] for lp in loops]),
                    sp_const, sp_vars, sp_index)


__all__ = ["LoopBank", "PID_BANK_PARAMS", "make_pid_bank"]
