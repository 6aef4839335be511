"""The autotune session's faceplate: what the operator sees and may do (docs/HMI.md).

A mixin of :class:`~plc_runtime.programs.autotune.AutotuneSession` implementing the HMI's
:class:`~plc_runtime.io.hmi.faceplate.Faceplate` contract.  Commands are requests the
session takes up in its next scan (the HMI applies them at the start of a scan, before the
programs run); each is allowed only in the session steps where it makes sense, otherwise
it is refused with the reason and nothing changes:

========== ======================================================= ====================
command    effect                                                   allowed in
========== ======================================================= ====================
start      start the experiment (``start: operator``)               WAIT
abort      abort the experiment: PID back to AUTO, old parameters   AUTOTUNE
accept     apply the suggested parameters (``apply: confirm``)      CONFIRM
reject     keep the previous parameters, end the session            CONFIRM
SP         setpoint r0                                              not VALIDATE/AUTOTUNE
mode       AUTO / MANUAL (bumpless)                                 not VALIDATE/AUTOTUNE
CV         manual output                                            MANUAL
K Ti Td b  PID parameters (bumpless)                                not VALIDATE/AUTOTUNE
========== ======================================================= ====================
"""

from __future__ import annotations

import math
from typing import Any

from function_blocks.pid import AUTO, MANUAL
from identification.result import IdentifyResult
from plc_runtime.io.hmi.faceplate import COMMAND, FieldSpec

WAIT = "WAIT"
_BUSY = ("VALIDATE", "AUTOTUNE")  # steps whose result an operator write would falsify
_NAN = math.nan


class SessionFaceplate:
    """Faceplate methods; the session provides pid, plan, tuner, results, notes, ..."""

    # set by the session
    pid: Any
    plan: list[tuple[str, str]]
    tuner: Any
    results: dict[str, Any]
    answer: IdentifyResult | None  # the worker's result, typed (results["new"])
    notes: list[str]
    old_params: dict[str, float]
    r0: float
    apply_mode: str
    start_mode: str
    confirm_timeout: float
    t_state: float
    pv: str
    cv: str
    at_params: dict[str, Any]

    def _init_faceplate(self) -> None:
        self._requests: set[str] = set()
        self.fp_version = 0
        self.y_now = _NAN
        self.r_now = self.r0
        self.t_now = 0.0
        self.last_phase = ""
        k, ti = self.old_params["K"], self.old_params["Ti"]
        lo, hi = self.at_params.get("y_min", -math.inf), self.at_params.get("y_max", math.inf)
        self.fp_limits: dict[str, tuple[float, float]] = {
            "K": (k / 100.0, k * 100.0), "Ti": (ti / 100.0, ti * 100.0),
            "Td": (0.0, 10.0 * ti), "b": (0.0, 1.0),
            "SP": (lo if math.isfinite(lo) else -1e12, hi if math.isfinite(hi) else 1e12),
            "CV": (self.pid.u_min if math.isfinite(self.pid.u_min) else -1e12,
                   self.pid.u_max if math.isfinite(self.pid.u_max) else 1e12)}

    def _take(self, request: str) -> bool:
        """True once for a pending operator request (consumed)."""
        if request in self._requests:
            self._requests.discard(request)
            return True
        return False

    def _fp_changed(self) -> None:
        self.fp_version += 1

    # --- the Faceplate contract ------------------------------------------------------------
    def faceplate_bindings(self) -> dict[str, str]:
        return {"pv": self.pv, "cv": self.cv}

    def set_faceplate_limits(self, limits: dict[str, tuple[float, float]]) -> str | None:
        unknown = sorted(set(limits) - set(self.fp_limits))
        if unknown:
            return f"no limit for {', '.join(unknown)} (limits: {', '.join(self.fp_limits)})"
        self.fp_limits.update(limits)
        return None

    def faceplate_spec(self) -> list[FieldSpec]:
        lim = self.fp_limits
        ro = [("state", "STRING", "", "session step"),
              ("step", "STRING", "", "which parameters the step is about (old, new, classic)"),
              ("phase", "STRING", "", "experiment phase (NOISE, RELAY, CHIRP, DONE, ABORT)"),
              ("waiting", "STRING", "", "what the session waits for: start, accept or ''"),
              ("PV", "REAL", "{pv}", "process value"),
              ("elapsed_s", "REAL", "s", "experiment time so far"),
              ("remaining_s", "REAL", "s", "predicted remaining experiment time"),
              ("progress", "REAL", "", "experiment progress 0..1"),
              ("band_lo", "REAL", "{pv}", "hysteresis band, lower edge (relay phase)"),
              ("band_hi", "REAL", "{pv}", "hysteresis band, upper edge (relay phase)"),
              ("switches", "INT", "", "relay switches so far"),
              ("confirm_left_s", "REAL", "s", "time left to accept the suggestion"),
              ("suggested_K", "REAL", "{cv}/{pv}", "suggested gain"),
              ("suggested_Ti", "REAL", "s", "suggested integral time"),
              ("suggested_Td", "REAL", "s", "suggested derivative time"),
              ("suggested_Ms", "REAL", "", "predicted maximum sensitivity of the suggestion"),
              ("uncertainty", "REAL", "", "relative spread of the suggested K over the "
                                          "identified models (max/min - 1)"),
              ("t", "REAL", "s", "task time of the snapshot")]
        fields = [FieldSpec(n, t, u, doc=d) for n, t, u, d in ro]
        fields += [
            FieldSpec("SP", "REAL", "{pv}", True, lim["SP"], doc="setpoint"),
            FieldSpec("CV", "REAL", "{cv}", True, lim["CV"], doc="controller output (writable "
                                                                 "in MANUAL)"),
            FieldSpec("mode", "STRING", "", True, choices=(AUTO, MANUAL), doc="PID mode"),
            FieldSpec("K", "REAL", "{cv}/{pv}", True, lim["K"], doc="PID gain"),
            FieldSpec("Ti", "REAL", "s", True, lim["Ti"], doc="integral time"),
            FieldSpec("Td", "REAL", "s", True, lim["Td"], doc="derivative time"),
            FieldSpec("b", "REAL", "", True, lim["b"], doc="setpoint weight"),
        ]
        fields += [FieldSpec(c, COMMAND, doc=d) for c, d in (
            ("start", "start the experiment"), ("abort", "abort the experiment"),
            ("accept", "apply the suggested parameters"),
            ("reject", "keep the previous parameters"))]
        return fields

    def _suggested(self) -> dict[str, Any]:
        """The worker's suggested tuning of the session's kind, as a dict ({} when none)."""
        suggested = self.answer.tuning if self.answer is not None else None
        t = suggested.get(getattr(self, "tuning", "pi")) if suggested is not None else None
        return t.to_dict() if t is not None else {}

    def _uncertainty(self) -> float:
        """The spread of the AMIGO gain over the identified models: max K / min K - 1."""
        kind = getattr(self, "tuning", "pi")
        models = self.answer.models.values() if self.answer is not None else ()
        ks = [t.K for m in models if (t := m.tunings.get(f"amigo_{kind}")) is not None
              and t.K > 0]
        return max(ks) / min(ks) - 1.0 if len(ks) > 1 else _NAN

    def faceplate_state(self) -> dict[str, Any]:
        state, label = self.plan[0]
        pid = self.pid
        at = self.tuner
        out: dict[str, Any] = {
            "state": state, "step": label, "phase": at.phase if at is not None else
            self.last_phase, "PV": self.y_now, "SP": self.r_now, "CV": pid.u,
            "mode": pid.mode, "K": pid.K, "Ti": pid.Ti, "Td": pid.Td, "b": pid.b,
            "t": self.t_now, "elapsed_s": _NAN, "remaining_s": _NAN, "progress": _NAN,
            "band_lo": _NAN, "band_hi": _NAN, "switches": 0, "confirm_left_s": _NAN,
            "waiting": "start" if state == WAIT else (
                "accept" if state == "CONFIRM" and self.apply_mode == "confirm" else "")}
        if at is not None:
            self.last_phase = at.phase
            el, rem = at.elapsed_s, getattr(at, "remaining_s", _NAN)
            out.update(elapsed_s=el, remaining_s=rem, switches=at.switches)
            if rem == rem and el + rem > 0:
                out["progress"] = el / (el + rem)
            eps = getattr(at, "hysteresis", _NAN)
            t_relay = getattr(at, "t_relay", _NAN)
            if at.phase not in ("IDLE", "NOISE") and eps == eps and t_relay == t_relay:
                ref = at.y0 + at.drift * (el - t_relay)
                out["band_lo"], out["band_hi"] = ref - eps, ref + eps
        if state == "CONFIRM" and self.apply_mode == "confirm":
            out["confirm_left_s"] = max(self.confirm_timeout - (self.t_now - self.t_state), 0.0)
        sug = self._suggested()
        out["suggested_K"] = sug.get("K", _NAN)
        out["suggested_Ti"] = sug.get("Ti", _NAN)
        out["suggested_Td"] = sug.get("Td", _NAN) or 0.0 if sug else _NAN
        out["suggested_Ms"] = sug.get("Ms", _NAN)
        out["uncertainty"] = self._uncertainty()
        return out

    def faceplate_info(self) -> tuple[int, dict[str, Any]]:
        res = self.results.get("new", {})
        answer = self.answer
        models = {kind: {"num": list(m.num), "den": list(m.den), "delay": m.delay,
                         "mse": m.mse, "fit_percent": m.fit_percent, "nugap": m.nugap,
                         "bode": m.raw.get("bode")}
                  for kind, m in (answer.models.items() if answer is not None else ())}
        suggested = answer.tuning if answer is not None else None
        t = suggested.get(getattr(self, "tuning", "pi")) if suggested is not None else None
        info = {"old": dict(self.old_params), "suggestion": self._suggested(),
                "method": (t.method or None) if t is not None else None,
                "best": answer.best if answer is not None else None, "models": models,
                "applied": res.get("applied"), "notes": list(self.notes),
                "plan": [f"{s} {lbl}".strip() for s, lbl in self.plan]}
        return self.fp_version + len(self.notes), info

    def faceplate_command(self, name: str, value: Any) -> str | None:
        state = self.plan[0][0]
        pid = self.pid
        if name == "start":
            if self.start_mode != "operator":
                return "start: auto in the configuration: the experiment starts by itself"
            if state != WAIT:
                return f"not waiting for a start (step {state})"
            if pid.mode != AUTO:
                return f"the PID is in {pid.mode}: switch it to AUTO first"
        elif name == "abort":
            if state != "AUTOTUNE" or self.tuner is None:
                return f"no experiment is running (step {state})"
        elif name in ("accept", "reject"):
            if self.apply_mode != "confirm":
                return "apply: auto in the configuration: nothing waits for a confirmation"
            if state != "CONFIRM":
                return f"no suggestion waits for a confirmation (step {state})"
        elif state in _BUSY:
            return f"{name} cannot change during {state} (it would falsify the step's result)"
        if name in ("start", "abort", "accept", "reject"):
            self._requests.add(name)
            return None
        if name == "SP":
            self.r0 = float(value)
        elif name == "mode":
            if value == MANUAL:
                pid.u_man = pid.u  # bumpless: the manual output starts where AUTO was
            pid.mode_req = value
        elif name == "CV":
            if pid.mode != MANUAL:
                return "CV is written by the PID in AUTO: switch to MANUAL first"
            pid.u_man = float(value)
        elif name in ("K", "Ti", "Td", "b"):
            setattr(pid, name, float(value))  # the block applies it bumplessly
        else:
            return f"{name} is read-only"
        self.notes.append(f"operator set {name} = {value}")
        return None


__all__ = ["WAIT", "SessionFaceplate"]
