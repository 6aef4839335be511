"""What an engineer reads of a result: the models as K, T, L, units, quality flags, schema.

- :func:`time_constants` writes a model in the engineer's form: FOTD ``K e^{-Ls}/(1 + T s)``,
  SOTD ``K e^{-Ls}/((1 + T1 s)(1 + T2 s))`` (or ``ωn``, ``ζ`` for a complex pair), SOZTD
  ``K (1 + Tz s) e^{-Ls}/((1 + T1 s)(1 + T2 s))``, TOZTD
  ``K (1 + Tz s) e^{-Ls}/((1 + T1 s)(1 + T2 s)(1 + T3 s))`` (or T1 and ``ωn``, ``ζ``);
  integrating models give ``Kv`` instead of ``K``.
- :func:`quality_flags` says why a suggested tuning must not be used as if fine: a PI/PID
  gain of the wrong sign for the loop's direction, non-positive or non-finite
  parameters, or a best fit below :data:`MIN_FIT_PERCENT`.
- :func:`annotate` adds ``schema_version``, ``units``, per-model ``parameters`` and
  ``flags`` to a result dict; :data:`SCHEMA_PATH` is the JSON Schema of ``result.json``
  (shipped as package data), :func:`schema` loads it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from .fileio import json_safe  # noqa: F401  (re-exported: the CLI's JSON sanitiser)
from .result import IdentifyResult, ModelFit, Tuning, TuningCertainty, as_result

SCHEMA_VERSION = "1.0"
"""Version of the result.json layout (``schema_version`` in every result)."""

SCHEMA_PATH = Path(__file__).with_name("result.schema.json")

MIN_FIT_PERCENT = 50.0
"""Below this fit of the best model (100 (1 - ‖y - ŷ‖/‖y - ȳ‖)) the model explains less
than half of the measured response: its tuning is flagged, not offered as fine."""

DEFAULT_UNITS = {"t": "s", "u": "1", "y": "1"}
"""SI time; u and y without a configured unit are dimensionless ("1")."""

CRITICAL_DAMPING_RTOL = 1e-6
"""A pole pair with a1^2 >= 4 a0 (1 - this) is real: the critically damped SOTD is
fitted as a = (2/T, 1/T^2), whose roots come out of rounding as a pair with zeta = 1."""

NEGLIGIBLE_LAG = 0.1
"""A lag or a zero whose time constant is below this share of the sampling interval is
invisible in the record: the model is shown in its simpler form (:func:`simpler_form`)."""


def _finite(v: Any) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def time_constants(model: dict[str, Any]) -> dict[str, float | None]:
    """K, T (T1, T2, Tz), L of a model dict ``{"num", "den", "delay"}`` (seconds)."""
    num = [float(c) for c in model["num"]]
    den = [float(c) for c in model["den"]]
    lead = den[0]
    den = [c / lead for c in den]
    num = [c / lead for c in num]
    out: dict[str, float | None] = {"L": float(model.get("delay", 0.0))}
    a0, b0 = den[-1], num[-1]
    integrating = abs(a0) <= 1e-12 * max(1.0, *map(abs, den))
    if len(den) == 2:  # b0/(s + a0)
        if integrating:
            out.update(Kv=b0)
        else:
            out.update(K=b0 / a0, T=1.0 / a0)
        return out
    if len(den) == 4:  # the TOZTD: K (1 + Tz s) / (three lags, or a lag and a pair)
        _third_order(den, num, integrating, out)
        return out
    a1 = den[1]
    if integrating:  # b0/(s (s + a1))
        out.update(Kv=b0 / a1 if a1 else None, T1=1.0 / a1 if a1 else None)
    else:
        out["K"] = b0 / a0
        poles = np.roots(den)
        if a1 > 0 and abs(a1 * a1 - 4.0 * a0) <= CRITICAL_DAMPING_RTOL * 4.0 * a0:
            # a double pole to rounding (a critically damped pair, zeta = 1) is two
            # equal lags, not a complex pair
            out.update(T1=2.0 / a1, T2=2.0 / a1)
        elif np.all(np.abs(poles.imag) <= 1e-12 * np.abs(poles).max()):
            t1, t2 = sorted((-1.0 / float(p.real) for p in poles), reverse=True)
            out.update(T1=t1, T2=t2)
        else:
            wn = math.sqrt(a0)
            out.update(wn=wn, zeta=a1 / (2 * wn))
    if len(num) == 2:
        out["Tz"] = num[0] / b0 if b0 else None
    return out


def _third_order(den: list[float], num: list[float], integrating: bool,
                 out: dict[str, float | None]) -> None:
    """:func:`time_constants` of a monic third-order denominator: K (or Kv), the real
    poles' time constants T1 >= T2 >= T3, or T1 and (wn, zeta) of a complex pair, Tz."""
    a0, a1, b0 = den[-1], den[-2], num[-1]
    poles = np.roots(den)
    if integrating:
        out["Kv"] = b0 / a1 if a1 else None
        poles = poles[np.abs(poles) > 1e-12 * max(1.0, float(np.abs(poles).max()))]
    else:
        out["K"] = b0 / a0
    scale = float(np.abs(poles).max()) if poles.size else 1.0
    real = sorted((float(p.real) for p in poles if abs(p.imag) <= 1e-6 * scale),
                  reverse=True)  # the slowest first
    pair = [p for p in poles if abs(p.imag) > 1e-6 * scale]
    for i, p in enumerate(real, start=1):
        out[f"T{i}"] = -1.0 / p if p else None
    if pair:
        wn = float(abs(pair[0]))
        out.update(wn=wn, zeta=float(-pair[0].real / wn))
    if len(num) == 2:
        out["Tz"] = num[0] / b0 if b0 else None


def format_time_constants(p: dict[str, float | None], units: dict[str, str] | None = None) -> str:
    """``K = 0.1 %/°C  T1 = 10 s  T2 = 1 s  L = 1.5 s`` (units of y per unit of u)."""
    units = {**DEFAULT_UNITS, **(units or {})}
    gain_unit = "" if units["y"] == units["u"] == "1" else f" {units['y']}/{units['u']}"
    parts = []
    for key in ("K", "Kv", "T", "T1", "T2", "T3", "wn", "zeta", "Tz", "L"):
        if key not in p:
            continue
        v = p[key]
        text = "-" if v is None or not math.isfinite(v) else f"{v:.4g}"
        unit = {"K": gain_unit, "Kv": f"{gain_unit}/s" if gain_unit else " 1/s",
                "wn": " rad/s", "zeta": ""}.get(key, " s")
        name = {"wn": "ωn", "zeta": "ζ"}.get(key, key)
        parts.append(f"{name} = {text}{unit if text != '-' else ''}")
    return "  ".join(parts)


def quality_flags(result: Mapping[str, Any] | IdentifyResult,
                  direction: str = "direct") -> list[dict[str, str]]:
    """Reasons the suggested tuning is not fine (empty list: nothing found)."""
    answer = as_result(result)
    flags: list[dict[str, str]] = []
    best = answer.best
    model = answer.best_model
    fit = model.fit_percent if model is not None else None
    if _finite(fit) and fit < MIN_FIT_PERCENT:
        flags.append({"code": "poor_fit",
                      "message": f"best model {best} fits only {fit:.1f} % of the response "
                                 f"(below {MIN_FIT_PERCENT:g} %): the log may be damaged or "
                                 "the process not of this model class"})
    sign = -1.0 if direction == "reverse" else 1.0
    gain = model.parameters.get("K") if model is not None else None
    if _finite(gain) and gain * sign < 0:
        flags.append({"code": "model_gain_sign",
                      "message": f"best model {best} has static gain {gain:.4g}: "
                                 f"{'negative' if gain < 0 else 'positive'} for a "
                                 f"{direction}-acting loop"})
    for kind in ("pi", "pid"):
        t = answer.tuning.get(kind) if answer.tuning is not None else None
        flags += _tuning_flags(kind, t, sign, direction)
    return flags


def _tuning_flags(kind: str, t: Tuning | None, sign: float,
                  direction: str) -> list[dict[str, str]]:
    """:func:`quality_flags` of the suggested PI or PID."""
    if t is None:
        return [{"code": f"{kind}_infeasible", "message": f"no {kind.upper()} tuning"}]
    K, Ti = t.K, t.Ti
    if not (_finite(K) and _finite(Ti)):
        return [{"code": f"{kind}_not_finite",
                 "message": f"{kind.upper()} parameters not finite (K={K}, Ti={Ti})"}]
    flags = []
    if K * sign <= 0:
        flags.append({"code": f"{kind}_wrong_sign",
                      "message": f"{kind.upper()} K = {K:.4g} has the wrong sign for a "
                                 f"{direction}-acting loop (the model's gain is "
                                 f"{'negative' if K < 0 else 'positive'}): a damaged log or"
                                 " a reverse-acting process (--direction reverse)"})
    if Ti <= 0:
        flags.append({"code": f"{kind}_bad_ti",
                      "message": f"{kind.upper()} Ti = {Ti:.4g} s is not positive"})
    return flags


def annotate(result: dict[str, Any], units: dict[str, str] | None = None,
             direction: str = "direct") -> dict[str, Any]:
    """Add schema_version, units, per-model ``parameters`` (K/T/L) and ``flags`` in place."""
    result["schema_version"] = SCHEMA_VERSION
    result["units"] = {**DEFAULT_UNITS, **{k: v for k, v in (units or {}).items() if v}}
    models: dict[str, Any] = result.get("models") or {}
    for kind, fit in as_result(result).models.items():
        try:
            params = time_constants(fit.as_model_dict())
        except (ValueError, ZeroDivisionError, IndexError, TypeError):
            params = {}
        models[kind]["parameters"] = params
    if models:  # the flags read the parameters just written
        result["flags"] = quality_flags(result, direction)
    else:
        result.setdefault("flags", [])
    return result


@lru_cache(maxsize=1)
def schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of result.json."""
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def _cell(v: Any, width: int, fmt: str = ".4g") -> str:
    return f"{format(v, fmt) if _finite(v) else '-':>{width}}"


def _shown_forms(models: Mapping[str, ModelFit], h: Any
                 ) -> tuple[dict[str, dict[str, float | None]], dict[str, str]]:
    """Each model's parameters as the table shows them (:func:`simpler_form`) and, for a
    degenerate one, the note that says so."""
    params, simpler = {}, {}
    for kind, m in models.items():
        name, p, why = simpler_form(kind, m.parameters or time_constants(m.as_model_dict()), h)
        params[kind] = p
        if why:
            simpler[kind] = (f"{kind} = {name}: {', '.join(why)} (h = {h:g} s, the sampling "
                             "interval): shown in the simpler form")
    return params, simpler


def _model_notes(kind: str, m: ModelFit, p: dict[str, float | None],
                 simpler: str | None) -> list[str]:
    """The notes under the table for one model: reduced, simpler form, pole structure."""
    notes = []
    if m.reduction is not None:
        notes.append(f"{kind}*: reduced from the {m.reduction.get('from')} (the FOTD "
                     "closest to it in the chordal metric, for the AMIGO rules); its "
                     "fit % is its own on the record")
    if simpler:
        notes.append(simpler)
    if "wn" in p:
        notes.append(f"{kind}: complex poles, ωn = {p['wn']:.4g} rad/s, ζ = {p['zeta']:.3g}")
    elif _finite(p.get("T1")) and p.get("T1") == p.get("T2"):
        notes.append(f"{kind}: critically damped, a double pole (T1 = T2)")
    if "Kv" in p:
        notes.append(f"{kind}: integrating, K column is Kv (per second)")
    return notes


def model_table(result: Mapping[str, Any] | IdentifyResult) -> list[str]:
    """The models as K, T1 (T), T2, (T3,) Tz, L with MSE, fit and, when known, the ν-gap
    (the T3 column only when a model has a third time constant)."""
    answer = as_result(result)
    units = {**DEFAULT_UNITS, **answer.units}
    gain = "" if units["y"] == units["u"] == "1" else f" [{units['y']}/{units['u']}]"
    models = answer.models
    has_true = any(_finite(m.nugap) for m in models.values())
    params, simpler = _shown_forms(models, answer.record.h)
    has_t3 = any("T3" in p for p in params.values())
    head = (f"{'model':6} {'K' + gain:>14} {'T1 [s]':>9} {'T2 [s]':>9} "
            + (f"{'T3 [s]':>9} " if has_t3 else "")
            + f"{'Tz [s]':>9} {'L [s]':>9} {'MSE':>10} {'fit %':>7}")
    if has_true:
        head += f" {'nu-gap':>7} {'Vinn.':>7}"
    lines = [head, "-" * len(head)]
    notes = []
    for kind, m in models.items():
        p = params[kind]
        k = p.get("K", p.get("Kv"))
        t1 = p.get("T", p.get("T1"))
        label = kind + ("*" if m.reduction is not None else "")
        row = (f"{label:6} {_cell(k, 14)} {_cell(t1, 9)} {_cell(p.get('T2'), 9)} "
               + (f"{_cell(p.get('T3'), 9)} " if has_t3 else "")
               + f"{_cell(p.get('Tz'), 9)} {_cell(p.get('L'), 9)} {_cell(m.mse, 10, '.3g')} "
               f"{_cell(m.fit_percent, 7, '.2f')}")
        if has_true:
            row += f" {_cell(m.nugap, 7, '.3f')} {_cell(m.vinnicombe, 7, '.3f')}"
        lines.append(row)
        notes += _model_notes(kind, m, p, simpler.get(kind))
    return lines + notes


def simpler_form(kind: str, p: dict[str, float | None],
                 h: float | None) -> tuple[str, dict[str, float | None], list[str]]:
    """(kind, parameters, why) of the model in its simpler form: a lag T3 or a zero Tz
    below :data:`NEGLIGIBLE_LAG` times the sampling interval ``h`` is dropped, and the kind
    named by what is left (a TOZTD without both is an SOTD, with its zero only an SOZTD;
    an SOZTD without its zero an SOTD); ``why`` names each part dropped.  Unchanged
    without ``h`` or when nothing is negligible."""
    if not _finite(h) or h <= 0 or kind not in ("soztd", "toztd"):
        return kind, p, []
    out = dict(p)
    why: list[str] = []
    for key in ("T3", "Tz"):
        v = out.get(key)
        if _finite(v) and abs(v) < NEGLIGIBLE_LAG * h:
            why.append(f"{key} = {v:.2g} s < {NEGLIGIBLE_LAG:g} h")
            del out[key]
    if not why:
        return kind, p, []
    if "T3" in out or "wn" in out and "T1" in out:
        name = "toztd" if "Tz" in out else "third order without a zero"
    else:
        name = "soztd" if "Tz" in out else "sotd"
    return name, out, why


def tuning_line(tuning: Mapping[str, Any] | TuningCertainty | None) -> str | None:
    """The tuning's certainty (``certainty.tuning``) in one line an engineer reads: is the
    suggested PI safe over the model's uncertainty set, and, when not, the robust PI."""
    if isinstance(tuning, Mapping):
        tuning = TuningCertainty.from_dict(tuning)
    if not isinstance(tuning, TuningCertainty) or not tuning.has_verdict:
        return None
    word = "certain" if tuning.certain else "UNCERTAIN"
    reason = tuning.reason or (f"worst M_s {tuning.worst_ms} vs threshold "
                               f"{tuning.threshold_ms}")
    return f"tuning {word}: {reason}"


def flag_lines(result: Mapping[str, Any] | IdentifyResult) -> list[str]:
    """One line per quality flag."""
    return [f"{f.code}: {f.message}" for f in as_result(result).flags]


__all__ = ["SCHEMA_VERSION", "SCHEMA_PATH", "MIN_FIT_PERCENT", "DEFAULT_UNITS",
           "time_constants", "format_time_constants", "quality_flags", "annotate",
           "schema", "model_table", "flag_lines", "simpler_form", "tuning_line",
           "CRITICAL_DAMPING_RTOL", "NEGLIGIBLE_LAG"]
