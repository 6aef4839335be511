"""Many PID loops of one block type executed as arrays: the PID block, scan for scan.

A plant runs hundreds of PI loops. Executed one block call at a time, each costs the
interpreter's per-call overhead (a few µs), far more than the arithmetic. ``PIDBank``
keeps N instances of :class:`function_blocks.pid.PID` and runs the scan of every instance
in steady AUTO — the usual state of a loop — as a handful of numpy array operations;
every other instance (a mode change, a parameter change, bad inputs, the first scans, a
change of the scan's dt) runs its own PID block for that scan. The arithmetic of the fast
path is the block's own, operation for operation, so each instance's outputs equal those
of a lone PID block fed the same inputs (bit for bit; tested to 1e-12).

Every loop stays addressable: ``bank.loop(i)`` is a view with the PID block's variables
(``mode_req``, ``K``, ``Ti``, ..., ``u``, ``mode``, ``param_error``) and ``set_params``;
writing through it takes that loop through its own block's logic in the next scan, so
validation, bumpless transfer and anti-windup are exactly the block's.

The arrays own the dynamic state of the loops that ran the fast path; a block object is
brought up to date from them before it is read, written or executed (``_sync``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from function_blocks.pid import AUTO, PARAM_NAMES, PID, _step_of

# The dynamic state the fast path updates, and the values derived from the parameters
# that it reads (both exactly the block's attributes of the same names).
_STATE = ("xi", "xd", "r_prev", "y_prev", "e_prev", "aw_prev", "u", "p", "d", "i", "e")
_PARAMS = ("ks", "ki", "b_", "c_", "td_", "n_", "tt_eff", "umin_", "umax_", "rate_")
_STEP = ("h_c", "ad", "bd", "ar")  # the discretisation for the scan's h (the block's)
_INF = math.inf


class PIDBank:
    """N PID instances; ``execute(dt, r, y, fault)`` runs one scan of all of them.

    ``params``: each PID input (``K``, ``Ti``, ``u_min``, ...) as one value for every
    loop or a sequence of N values. ``u`` (an array) is the outputs after a scan.
    """

    def __init__(self, n: int, **params: Any) -> None:
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ValueError(f"PIDBank: n must be an int >= 1, got {n!r}")
        self.n = n
        per_loop: list[dict[str, Any]] = [{} for _ in range(n)]
        for name, value in params.items():
            values = list(value) if isinstance(value, Sequence) and not isinstance(
                value, str) else [value] * n
            if len(values) != n:
                raise ValueError(f"PIDBank: {name} has {len(values)} values for {n} loops")
            for i, v in enumerate(values):
                per_loop[i][name] = v
        self._blocks = [PID(**kw) for kw in per_loop]
        self.r = np.zeros(n)
        self.y = np.zeros(n)
        self.fault = np.zeros(n, dtype=bool)
        self._a = {name: np.zeros(n) for name in _STATE + _PARAMS + _STEP}  # per loop
        self._rev = np.zeros(n, dtype=bool)
        self._sat = np.zeros(n, dtype=bool)
        self._steady = np.zeros(n, dtype=bool)  # in steady AUTO after its last block scan
        self._dirty = np.ones(n, dtype=bool)  # written since: its block runs the next scan
        self._behind = np.zeros(n, dtype=bool)  # the block object lags the arrays
        for j in range(n):
            self._pull(j)

    # --- the scan -------------------------------------------------------------------
    @property
    def u(self) -> np.ndarray:
        """The loops' outputs (a read-only view of the array)."""
        view = self._a["u"].view()
        view.flags.writeable = False
        return view

    def execute(self, dt: float, r: Any, y: Any, fault: Any = None) -> np.ndarray:
        """One scan of every loop: setpoints ``r``, measurements ``y`` (arrays of N),
        ``fault`` (bool array, default none); returns the outputs ``u``."""
        r = np.asarray(r, dtype=float)
        y = np.asarray(y, dtype=float)
        fault = (np.zeros(self.n, dtype=bool) if fault is None
                 else np.asarray(fault, dtype=bool))
        self.r, self.y, self.fault = r, y, fault
        h = _step_of(dt)
        fast = self._steady & ~self._dirty & ~fault & np.isfinite(r) & np.isfinite(y)
        if h > 0.0:
            self._discretise(h, fast)
        else:
            fast[:] = False
        if fast.all():
            slow = self._fast_scan(h, None)
        elif fast.any():
            slow = self._fast_scan(h, np.flatnonzero(fast))
            slow = np.concatenate((np.flatnonzero(~fast), slow))
        else:
            slow = np.flatnonzero(~fast)
        for j in slow.tolist():
            self._block_scan(j, dt)
        return self.u

    def _discretise(self, h: float, fast: np.ndarray) -> None:
        """The block's ``_coefficients(h)`` for the loops about to run as arrays whose
        coefficients are for another h (the real-time clock's dt varies scan to scan)."""
        new = fast & (self._a["h_c"] != h)
        if not new.any():
            return
        td, n_, tt = self._a["td_"][new], self._a["n_"][new], self._a["tt_eff"][new]
        with np.errstate(divide="ignore", invalid="ignore"):
            ad = np.where(td > 0.0, td / (td + n_ * h), 0.0)
            bd = np.where(td > 0.0, self._a["ks"][new] * n_ * ad, 0.0)
            ar = np.where(tt < _INF, h / (tt + h), 0.0)
        self._a["ad"][new], self._a["bd"][new], self._a["ar"][new] = ad, bd, ar
        self._a["h_c"][new] = h
        self._behind[new] = True

    def _fast_scan(self, h: float, idx: np.ndarray | None) -> np.ndarray:
        """The block's AUTO law for loops in steady AUTO (``idx``; None: all), in the
        block's order of operations; returns the loops whose output was not finite
        (their state untouched: their block runs this scan instead)."""
        a = self._a

        def take(v: np.ndarray) -> np.ndarray:
            return v if idx is None else v[idx]

        r, y = take(self.r), take(self.y)
        xi = take(a["xi"]) + (take(a["ki"]) * h * take(a["e_prev"])
                               + take(a["ar"]) * take(a["aw_prev"]))
        p = take(a["ks"]) * (take(a["b_"]) * r - y)
        dw = take(a["c_"]) * (r - take(a["r_prev"])) - (y - take(a["y_prev"]))
        d = np.where(take(a["td_"]) > 0.0, take(a["ad"]) * take(a["xd"])
                     + take(a["bd"]) * dw, 0.0)
        v = p + xi + d
        umin, umax = take(a["umin_"]), take(a["umax_"])
        u = np.where(v < umin, umin, np.where(v > umax, umax, v))
        rate = take(a["rate_"])
        limited = (rate > 0.0) & (rate < _INF)
        if limited.any():
            u_prev = take(a["u"])
            step = rate * h
            up, down = u_prev + step, u_prev - step
            u = np.where(limited & (u > up), up, np.where(limited & (u < down), down, u))
        good = np.isfinite(v)
        if not good.all():
            sel = np.flatnonzero(good)
            bad = np.flatnonzero(~good)
            rows = sel if idx is None else idx[sel]
            self._commit(rows, r[sel], y[sel], xi[sel], p[sel], d[sel], v[sel], u[sel])
            return bad if idx is None else idx[bad]
        self._commit(idx, r, y, xi, p, d, v, u)
        return np.zeros(0, dtype=int)

    def _commit(self, idx: np.ndarray | None, r: np.ndarray, y: np.ndarray,
                xi: np.ndarray, p: np.ndarray, d: np.ndarray, v: np.ndarray,
                u: np.ndarray) -> None:
        """Store a fast scan's results (the block's ``_measure`` and ``_auto``)."""
        a = self._a
        at = slice(None) if idx is None else idx
        e = r - y
        a["xi"][at] = xi
        a["xd"][at] = d
        a["r_prev"][at] = r
        a["y_prev"][at] = y
        a["p"][at] = p
        a["d"][at] = d
        a["e_prev"][at] = e
        a["e"][at] = np.where(self._rev[at], -e, e)
        a["aw_prev"][at] = u - v
        self._sat[at] = u != v
        a["i"][at] = xi
        a["u"][at] = u
        self._behind[at] = True

    def _block_scan(self, j: int, dt: float) -> None:
        """Loop ``j``'s scan by its own PID block."""
        pid = self._sync(j)
        pid.r = float(self.r[j])
        pid.y = float(self.y[j])
        pid.sensor_fault = bool(self.fault[j])
        pid.execute(dt)
        self._pull(j)

    # --- arrays <-> block objects ---------------------------------------------------
    def _pull(self, j: int) -> None:
        """Copy block ``j``'s state and coefficients into the arrays."""
        pid = self._blocks[j]
        for name in _STATE + _PARAMS + _STEP:
            self._a[name][j] = getattr(pid, name)
        self._rev[j] = pid.rev_
        self._sat[j] = pid.saturated
        self._steady[j] = (pid.mode == AUTO and pid.mode_req == AUTO and pid.started
                           and not pid.stale)
        self._dirty[j] = False
        self._behind[j] = False

    def _sync(self, j: int) -> PID:
        """Block ``j`` brought up to date with the arrays (after fast scans), returned."""
        pid = self._blocks[j]
        if self._behind[j]:
            for name in _STATE + _STEP:
                setattr(pid, name, float(self._a[name][j]))
            pid.saturated = bool(self._sat[j])
            pid.u_man = pid.u_track = pid.u
            pid.input_error = False
            pid.input_reason = ""
            pid.r = float(self.r[j])
            pid.y = float(self.y[j])
            pid.sensor_fault = bool(self.fault[j])
            self._behind[j] = False
        return pid

    # --- one loop -------------------------------------------------------------------
    def loop(self, j: int) -> LoopView:
        """Loop ``j`` as its PID block's variables (read and write)."""
        if not 0 <= j < self.n:
            raise IndexError(f"PIDBank: loop {j} of {self.n}")
        return LoopView(self, j)

    def _read(self, j: int, name: str) -> Any:
        return getattr(self._sync(j), name)

    def _write(self, j: int, values: dict[str, Any], where: str) -> None:
        pid = self._sync(j)
        pid._apply(values, where=where)
        self._dirty[j] = True


class LoopView:
    """One loop of a :class:`PIDBank`, read and written like its PID block."""

    __slots__ = ("_bank", "_j")

    def __init__(self, bank: PIDBank, j: int) -> None:
        object.__setattr__(self, "_bank", bank)
        object.__setattr__(self, "_j", j)

    def __getattr__(self, name: str) -> Any:
        if name not in PID.declarations():
            raise AttributeError(f"PID has no variable {name!r}")
        return self._bank._read(self._j, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name not in PID.inputs():
            raise AttributeError(f"{name!r} is not an input of the PID block")
        self._bank._write(self._j, {name: value}, where=f"loop {self._j}")

    def set_params(self, **params: Any) -> None:
        """As ``PID.set_params``: validated and applied bumplessly at the next scan."""
        bad = [n for n in params if n not in PARAM_NAMES]
        if bad:
            raise TypeError(f"set_params: not a parameter: {', '.join(bad)}")
        self._bank._write(self._j, params, where=f"loop {self._j} set_params")


__all__ = ["PIDBank", "LoopView"]
