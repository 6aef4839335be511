"""The autotune session's faceplate: what the operator sees and may do (docs/HMI.md).

:class:`SessionFaceplate` implements the HMI's
:class:`~plc_runtime.io.hmi.faceplate.Faceplate` contract for the session, which hands the
calls on to it; it reads the session through :class:`SessionView`.  Commands are requests
the session takes up in its next scan (the HMI applies them at the start of a scan, before
the programs run); each is allowed only in the session steps where it makes sense,
otherwise it is refused with the reason and nothing changes:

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
from typing import Any, Protocol

from function_blocks.pid import AUTO, MANUAL
from identification.result import IdentifyResult
from plc_runtime.io.hmi.faceplate import COMMAND, FieldSpec
from plc_runtime.programs.autotune.params import SessionParams
from plc_runtime.programs.autotune.steps import Plan, Step

_BUSY = (Step.VALIDATE, Step.AUTOTUNE)  # steps whose result an operator write would falsify
_NAN = math.nan
REQUESTS = ("start", "abort", "accept", "reject")


class SessionView(Protocol):
    """What the faceplate reads of the session; ``r0`` (the set point) it may also write."""

    params: SessionParams
    pid: Any
    plan: Plan
    r0: float
    t_state: float
    old_params: dict[str, float]

    @property
    def tuner(self) -> Any: ...

    @property
    def answer(self) -> IdentifyResult | None: ...

    @property
    def results(self) -> dict[str, Any]: ...

    @property
    def notes(self) -> list[str]: ...


class OperatorRequests:
    """The operator's pending commands (start, abort, accept, reject): each taken once, and
    only in the step it was made in (:meth:`clear` at every step change)."""

    def __init__(self) -> None:
        self._pending: set[str] = set()

    def add(self, request: str) -> None:
        self._pending.add(request)

    def take(self, request: str) -> bool:
        """True once for a pending request (consumed)."""
        if request in self._pending:
            self._pending.discard(request)
            return True
        return False

    def clear(self) -> None:
        self._pending.clear()


def _limits(params: SessionParams, old: dict[str, float], pid: Any
            ) -> dict[str, tuple[float, float]]:
    """The writable fields' ranges: around the old tuning, inside the experiment's bounds."""
    k, ti = old["K"], old["Ti"]
    lo = params.autotune.get("y_min", -math.inf)
    hi = params.autotune.get("y_max", math.inf)
    return {"K": (k / 100.0, k * 100.0), "Ti": (ti / 100.0, ti * 100.0),
            "Td": (0.0, 10.0 * ti), "b": (0.0, 1.0),
            "SP": (lo if math.isfinite(lo) else -1e12, hi if math.isfinite(hi) else 1e12),
            "CV": (pid.u_min if math.isfinite(pid.u_min) else -1e12,
                   pid.u_max if math.isfinite(pid.u_max) else 1e12)}


_READ_ONLY = (
    ("state", "STRING", "", "session step"),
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
    ("uncertainty", "REAL", "", "relative spread of the suggested K over the identified "
                                "models (max/min - 1)"),
    ("t", "REAL", "s", "task time of the snapshot"))


class SessionFaceplate:
    """The Faceplate contract of one session (see module doc)."""

    def __init__(self, session: SessionView) -> None:
        self.s = session
        self.requests = OperatorRequests()
        self.version = 0          # + the notes' count: faceplate_info's version
        self.y_now = _NAN         # the last scan's PV, set point and time
        self.r_now = session.r0
        self.t_now = 0.0
        self.last_phase = ""      # the experiment's phase once its block is gone
        self.limits = _limits(session.params, session.old_params, session.pid)

    def changed(self) -> None:
        """The step changed: the info snapshot is sent again."""
        self.version += 1

    def view(self, y: float, r: float, now: float) -> None:
        self.y_now, self.r_now, self.t_now = y, r, now

    # --- the Faceplate contract ------------------------------------------------------------
    def bindings(self) -> dict[str, str]:
        return {"pv": self.s.params.pv, "cv": self.s.params.cv}

    def set_limits(self, limits: dict[str, tuple[float, float]]) -> str | None:
        unknown = sorted(set(limits) - set(self.limits))
        if unknown:
            return f"no limit for {', '.join(unknown)} (limits: {', '.join(self.limits)})"
        self.limits.update(limits)
        return None

    def spec(self) -> list[FieldSpec]:
        lim = self.limits
        fields = [FieldSpec(n, t, u, doc=d) for n, t, u, d in _READ_ONLY]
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
        answer = self.s.answer
        suggested = answer.tuning if answer is not None else None
        t = suggested.get(self.s.params.tuning) if suggested is not None else None
        return t.to_dict() if t is not None else {}

    def _uncertainty(self) -> float:
        """The spread of the AMIGO gain over the identified models: max K / min K - 1."""
        kind = self.s.params.tuning
        answer = self.s.answer
        models = answer.models.values() if answer is not None else ()
        ks = [t.K for m in models if (t := m.tunings.get(f"amigo_{kind}")) is not None
              and t.K > 0]
        return max(ks) / min(ks) - 1.0 if len(ks) > 1 else _NAN

    def _experiment_fields(self, at: Any, out: dict[str, Any]) -> None:
        """Elapsed and remaining time, progress, the hysteresis band, switches."""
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

    def state(self) -> dict[str, Any]:
        state, label = self.s.plan[0]
        pid, at, params = self.s.pid, self.s.tuner, self.s.params
        confirming = state == Step.CONFIRM and params.apply == "confirm"
        out: dict[str, Any] = {
            "state": state.value, "step": label, "phase": at.phase if at is not None else
            self.last_phase, "PV": self.y_now, "SP": self.r_now, "CV": pid.u,
            "mode": pid.mode, "K": pid.K, "Ti": pid.Ti, "Td": pid.Td, "b": pid.b,
            "t": self.t_now, "elapsed_s": _NAN, "remaining_s": _NAN, "progress": _NAN,
            "band_lo": _NAN, "band_hi": _NAN, "switches": 0, "confirm_left_s": _NAN,
            "waiting": "start" if state == Step.WAIT else "accept" if confirming else ""}
        if at is not None:
            self._experiment_fields(at, out)
        if confirming:
            out["confirm_left_s"] = max(params.confirm_timeout - (self.t_now - self.s.t_state),
                                        0.0)
        sug = self._suggested()
        out["suggested_K"] = sug.get("K", _NAN)
        out["suggested_Ti"] = sug.get("Ti", _NAN)
        out["suggested_Td"] = sug.get("Td", _NAN) or 0.0 if sug else _NAN
        out["suggested_Ms"] = sug.get("Ms", _NAN)
        out["uncertainty"] = self._uncertainty()
        return out

    def info(self) -> tuple[int, dict[str, Any]]:
        res = self.s.results.get("new", {})
        answer = self.s.answer
        models = {kind: {"num": list(m.num), "den": list(m.den), "delay": m.delay,
                         "mse": m.mse, "fit_percent": m.fit_percent, "nugap": m.nugap,
                         "bode": m.raw.get("bode")}
                  for kind, m in (answer.models.items() if answer is not None else ())}
        suggested = answer.tuning if answer is not None else None
        t = suggested.get(self.s.params.tuning) if suggested is not None else None
        notes = self.s.notes
        info = {"old": dict(self.s.old_params), "suggestion": self._suggested(),
                "method": (t.method or None) if t is not None else None,
                "best": answer.best if answer is not None else None, "models": models,
                "applied": res.get("applied"), "notes": list(notes),
                "plan": self.s.plan.names()}
        return self.version + len(notes), info

    def _refusal(self, name: str, state: Step) -> str | None:
        """Why ``name`` is not allowed in ``state`` (None: it is)."""
        params, pid = self.s.params, self.s.pid
        if name == "start":
            if params.start != "operator":
                return "start: auto in the configuration: the experiment starts by itself"
            if state != Step.WAIT:
                return f"not waiting for a start (step {state.value})"
            if pid.mode != AUTO:
                return f"the PID is in {pid.mode}: switch it to AUTO first"
        elif name == "abort":
            if state != Step.AUTOTUNE or self.s.tuner is None:
                return f"no experiment is running (step {state.value})"
        elif name in ("accept", "reject"):
            if params.apply != "confirm":
                return "apply: auto in the configuration: nothing waits for a confirmation"
            if state != Step.CONFIRM:
                return f"no suggestion waits for a confirmation (step {state.value})"
        elif state in _BUSY:
            return (f"{name} cannot change during {state.value} (it would falsify the step's "
                    "result)")
        return None

    def command(self, name: str, value: Any) -> str | None:
        refused = self._refusal(name, self.s.plan.step)
        if refused is not None:
            return refused
        if name in REQUESTS:
            self.requests.add(name)
            return None
        pid = self.s.pid
        if name == "SP":
            self.s.r0 = float(value)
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
        self.s.notes.append(f"operator set {name} = {value}")
        return None


__all__ = ["SessionView", "OperatorRequests", "SessionFaceplate"]
