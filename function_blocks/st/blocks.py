"""The shipped ST blocks with the Python blocks' interface, to use one in place of the other.

``st_block("PID")`` etc. are the compiled ST classes themselves (their inputs and outputs
have the Python blocks' names). The ST Autotuner is PLC-shaped (the design as
``n_switches``/``chirp_length``, the record in fixed arrays), so ``STAutotuner`` — built by
``st_autotuner_class()`` — adds the Python sequencer's conveniences around it: a
``design`` input (``'Rel2Ch2'``), ``ramp_time = NaN`` meaning the noise phase's duration,
and ``experiment()`` returning the record and meta in the Python block's format (for the
identification worker). The scan itself is the compiled ST, unchanged.
"""

from __future__ import annotations

import math
import re
from functools import cache
from typing import Any

from function_blocks.base import FunctionBlock, Var
from function_blocks.st.cache import library_block

PHASE_NAMES = {1: "NOISE", 2: "RELAY", 3: "CHIRP"}
_DESIGN_RE = re.compile(r"^\s*rel(\d+)ch(\d+(?:\.\d+)?)\s*$", re.IGNORECASE)
_AUTO_RE = re.compile(r"^\s*relauto\s*$", re.IGNORECASE)


def st_block(name: str) -> type[FunctionBlock]:
    """A compiled block of the shipped ST library (``PID``, ``LowPass``, ``Relay``...)."""
    cls: type[FunctionBlock] = library_block(name)
    return cls


def parse_design(text: str) -> tuple[int, float, bool]:
    """``'Rel2Ch2'`` → (2, 2.0, False), ``'RelAuto'`` → (1, 0.0, True); (0, 0.0, False)
    when neither (the ST block aborts on it: switches must be >= 1)."""
    if _AUTO_RE.match(str(text)):
        return 1, 0.0, True
    m = _DESIGN_RE.match(str(text))
    if not m:
        return 0, 0.0, False
    return int(m.group(1)), float(m.group(2)), False


class RecordView:
    """Read-only view of the first ``rec_n`` entries of a record array (no copy)."""

    def __init__(self, fb: Any, array: str) -> None:
        self._fb, self._array = fb, array

    def __len__(self) -> int:
        return int(self._fb.rec_n)

    def __getitem__(self, k: int) -> Any:
        n = len(self)
        if k < 0:
            k += n
        if not 0 <= k < n:
            raise IndexError("record index out of range")
        return getattr(self._fb, self._array)[k]


@cache
def st_autotuner_class() -> type[FunctionBlock]:
    """The compiled ST Autotuner with the Python sequencer's interface (see module doc)."""
    return wrap_autotuner(library_block("Autotuner"))


def wrap_autotuner(base: Any) -> type[FunctionBlock]:
    """The Python sequencer's interface around a compiled ST Autotuner class ``base``."""

    class STAutotuner(base):  # type: ignore[misc, valid-type]
        """Autotuner compiled from autotuner.st, with ``design`` and ``experiment()``."""

        VAR_INPUT = {"design": Var(str, "Rel2Ch2"), "ramp_time": Var(float, math.nan),
                     "chirp_amplitude": Var(float, math.nan),
                     "auto_time_limit": Var(float, math.nan)}

        def execute(self, dt: float) -> None:
            if self.start and not self.start_prev and not self.active:
                # a start edge: map the Python-style inputs onto the ST block's
                self.n_switches, self.chirp_length, self.relauto = parse_design(self.design)
                n, c, auto = self.n_switches, self.chirp_length, self.relauto
                self._design_name = ("RelAuto" if auto else f"Rel{n}Ch{c:g}" if n >= 1
                                     else str(self.design))
                rt = self.ramp_time
                self.ramp_from_noise = rt != rt
            base.execute(self, dt)

        # the Python block's record lists, as views of the ST arrays (e.g. buf_yf[-1])
        buf_t = property(lambda self: RecordView(self, "rec_t"))
        buf_u = property(lambda self: RecordView(self, "rec_u"))
        buf_y = property(lambda self: RecordView(self, "rec_y"))
        buf_yf = property(lambda self: RecordView(self, "rec_yf"))

        def experiment(self) -> dict[str, Any]:
            """The recorded experiment as lists and meta (the Python block's format)."""
            n = self.rec_n
            t = list(self.rec_t[:n])
            times = list(self.sw_times[:self.n_sw_times])
            known_chirp = self.t_chirp == self.t_chirp
            meta = {
                "h": (t[-1] - t[0]) / (n - 1) if n >= 2 else math.nan,
                "y0": self.y0, "u0": self.u_op, "noise_sigma": self.noise_sigma,
                "drift": self.drift, "drift_estimated": self.drift_raw,
                "drift_diff": self.drift_diff, "hysteresis": self.hysteresis,
                "relay_high": self.relay_high, "relay_low": self.relay_low,
                "switch_times": times, "t_end_crossing": self.t_end_crossing,
                "t_period": self.t_period,
                "design": getattr(self, "_design_name", str(self.design)),
                "direction": self.direction,
                "relay_amplitude": self.relay_amp_eff if times else self.relay_amplitude,
                "relay_amplitude_requested": self.relay_amplitude, "gamma": self.gamma,
                "hysteresis_factor": self.hysteresis_factor, "x": self.x,
                "noise_free": self.noise_free, "noise_samples": self.noise_samples,
                "t_relay_start": self.t_relay, "ramp_time": self.ramp_used,
                "t_chirp_start": self.t_chirp, "chirp_length": self.ch_len,
                "chirp_duration": self.chirp_duration if known_chirp else 0.0,
                "chirp_amplitude": self.chirp_amp if known_chirp else 0.0,
                "chirp_f_end": self.chirp_f_end if known_chirp else math.nan,
                "bad_samples": self.bad_samples,
                "bad_indices": list(self.bad_index[:self.n_bad]),
                "noise_samples_used": self.noise_samples_used,
                "sigma_samples": self.sigma_samples, "noise_min": self.noise_min,
                "predictions": [
                    {"event": f"switch {e}" if e else "relay start", "at_s": a, "end_s": s}
                    for e, a, s in zip(self.pred_event[:self.n_pred],
                                       self.pred_at_s[:self.n_pred],
                                       self.pred_end_s[:self.n_pred], strict=True)],
                "expected_end_s": self.expected_end_s, "auto": self.relauto,
                "auto_stop": self.auto_stop, "checkpoint": self.checkpoint,
                "first_level": "low" if self.lvl0 < 0 else "high",
                "chirp_at": "switch" if self.n_end == 0 else "crossing",
                "ramp_hit_samples": self.ramp_hit_samples, "t_ramp_hit": self.t_ramp_hit,
                "t1_drive": self.t1_drive,
                "done": self.done, "aborted": self.aborted, "abort_reason": self.abort_reason,
                "implementation": "st",
            }
            return {"t": t, "u": list(self.rec_u[:n]), "y": list(self.rec_y[:n]),
                    "yf": list(self.rec_yf[:n]),
                    "phase": [PHASE_NAMES.get(p, "?") for p in self.rec_phase[:n]],
                    "meta": meta}

    STAutotuner.__qualname__ = STAutotuner.__name__ = "STAutotuner"
    return STAutotuner
