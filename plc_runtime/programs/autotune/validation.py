"""One validation of a parameter set: a set-point test, then a load test, scored by IAE.

The session's VALIDATE step runs one :class:`Validation` per parameter set (old, new,
classic) and result.json reports its :meth:`Validation.summary`.
"""

from __future__ import annotations

import math
from typing import Any

from plc_runtime.programs.autotune.steps import EndEarly


class Validation:
    """One validation window: a setpoint test, then (when ``load`` is not 0) a load test.

    Three parts of ``window`` s each: the setpoint step ``r0 + step`` (IAE setpoint), the
    return to ``r0`` (not scored: the loop recovers from the step), the load step ``load``
    at ``r0`` (IAE load). The two tests are apart in time, so neither IAE holds the other's
    response; with ``load == 0`` there is no load test and no load result.

    A validation is reported only on good data: a sensor fault during it marks it
    ``faulted`` and one that did not run to its end ``incomplete``; either way its IAE is
    None (null in result.json), never a number computed from held or missing values.
    """

    def __init__(self, label: str, r0: float, step: float, load: float, window: float) -> None:
        self.label, self.r0, self.step, self.load, self.window = label, r0, step, load, window
        self.t0: float | None = None
        self.iae_step = 0.0
        self.iae_load = 0.0
        self.trace: dict[str, list[float]] = {"t": [], "r": [], "y": [], "u": [], "load": []}
        self.params: dict[str, float] = {}
        self.finished = False
        self.fault_scans = 0
        self.fault_at: float | None = None

    @classmethod
    def of(cls, label: str, r0: float, validation: dict[str, float], pid: Any) -> Validation:
        """The validation of the parameters ``pid`` has in force now, at set point ``r0``
        (``validation``: the session's step, load, window)."""
        v = cls(label, r0, validation["step"], validation["load"], validation["window"])
        v.params = {k: float(getattr(pid, k)) for k in ("K", "Ti", "Td")}
        return v

    @property
    def duration(self) -> float:
        """Task time the validation takes: setpoint test, return, and the load test."""
        return (3 if self.load else 1) * self.window

    def references(self, now: float) -> tuple[float, float, bool]:
        """(setpoint, load, finished) for this scan."""
        if self.t0 is None:
            self.t0 = now
        tau = now - self.t0
        if tau < self.window:
            return self.r0 + self.step, 0.0, False
        if self.load and tau < 2 * self.window:
            return self.r0, 0.0, False  # return to r0: the step's recovery, not scored
        if self.load and tau < 3 * self.window:
            return self.r0, self.load, False
        self.finished = True
        return self.r0, 0.0, True

    def record(self, now: float, dt: float, r: float, y: float, u: float, load: float,
               fault: bool = False) -> None:
        if fault or not math.isfinite(y):
            self.fault_scans += 1
            if self.fault_at is None:
                self.fault_at = now
        assert self.t0 is not None  # references() of this scan started the window
        err = abs(r - y) * dt if math.isfinite(y) else 0.0
        tau = now - self.t0
        if tau < self.window:
            self.iae_step += err
        elif tau >= 2 * self.window:
            self.iae_load += err
        for key, value in (("t", now), ("r", r), ("y", y), ("u", u), ("load", load)):
            self.trace[key].append(value)

    @property
    def status(self) -> str:
        if self.fault_scans:
            return "faulted"
        return "complete" if self.finished else "incomplete"

    def note(self) -> str:
        """The console's note at the validation's end: its IAE figures."""
        s = self.summary()
        text = f"IAE setpoint {s['iae_setpoint']:.4g}"
        if s["iae_load"] is not None:
            text += f", IAE load {s['iae_load']:.4g}"
        return text

    def summary(self, true_model: Any = None) -> dict[str, Any]:
        """IAE of each test, setpoint overshoot (fraction of the step), the predicted maximum
        sensitivity M_s of the parameters on the true process when it is known; status."""
        status = self.status
        ok = status == "complete"
        out: dict[str, Any] = {
            "status": status,
            "iae_setpoint": self.iae_step if ok else None,
            "iae_load": (self.iae_load if self.load else None) if ok else None,
            "iae_total": (self.iae_step + self.iae_load) if ok else None,
            "window_s": self.window, "load": self.load, "parameters": self.params}
        if status == "faulted":
            out["reason"] = (f"sensor fault in {self.fault_scans} scan(s) from t="
                             f"{self.fault_at:.1f} s: the data are held values, not reported")
        elif status == "incomplete":
            done = (self.trace["t"][-1] - self.t0
                    if self.trace["t"] and self.t0 is not None else 0.0)
            out["reason"] = (f"ended after {done:.1f} of {self.duration:g} s: "
                             "not reported")
        t, y = self.trace["t"], self.trace["y"]
        if ok and self.step and t and self.t0 is not None:
            half = [yy for tt, yy in zip(t, y, strict=True) if tt - self.t0 < self.window]
            peak = max(half) if self.step > 0 else min(half)
            out["overshoot"] = max(0.0, (peak - self.r0 - self.step) / self.step)
        if true_model is not None and self.params:
            from identification.models import Model
            from identification.tuning import sensitivity_peak

            num, den, delay = true_model
            m = Model(tuple(num), tuple(den), float(delay))
            p = self.params
            out["ms_true_model"] = float(sensitivity_peak(m, p["K"], p["Ti"], p.get("Td", 0.0)))
        return out


class SettleFault:
    """A sensor fault that lasts :attr:`LIMIT_S` in a settle step ends the session: what
    follows (validation, experiment) would run on held values."""

    LIMIT_S = 10.0

    def __init__(self) -> None:
        self.since: float | None = None

    def clear(self) -> None:
        """A scan without the fault."""
        self.since = None

    def check(self, now: float, label: str) -> EndEarly | None:
        """A scan with the fault while settling (``label``: which parameters)."""
        if self.since is None:
            self.since = now
        if now - self.since < self.LIMIT_S:
            return None
        return EndEarly("sensor fault", f"sensor fault since t={self.since:.1f} s while "
                                        f"settling ({label}); session ended with the "
                                        "parameters in force")


__all__ = ["Validation", "SettleFault"]
