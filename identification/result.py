"""The identification hand-off: the job the runtime sends, the result the worker returns.

``IdentifyJob`` and ``IdentifyResult`` are the one typed form of the contract between the
runtime and the worker; their JSON form is the spool's and ``result.json``'s
(``result.schema.json``, shipped with the package: :func:`result_schema`).  Each side
parses once at its boundary - the worker a job (:meth:`IdentifyJob.from_payload`), the
runtime a result (:meth:`IdentifyResult.from_dict`) - and reads attributes from then on.

The typed fields are what a consumer acts on (the models, the chosen one and why, the
certainty, the suggested tuning); every other key of the JSON object is kept as it came
(``raw``), so ``IdentifyResult.from_dict(d).to_dict() == d``: a later version's keys pass
through a consumer that does not know them.  A field changed with ``dataclasses.replace``
is written back by ``to_dict``.

Light on import (no numpy): the runtime's programs import it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from .errors import JobError

__all__ = ["Agreement", "Certainty", "ExperimentInfo", "Flag", "IdentifyJob", "IdentifyResult",
           "ModelFit", "ResultError", "SuggestedTuning", "Tuning", "TuningCertainty",
           "as_result", "result_schema"]

KNOWN_KINDS = ("fotd", "sotd", "soztd", "toztd")  # identification.models.KINDS (a test checks)


class ResultError(JobError):
    """A worker's result that does not have the contract's shape (names the key)."""


def as_result(result: Any) -> IdentifyResult:
    """``result`` parsed (:meth:`IdentifyResult.from_dict`), or itself when it is one:
    what a reader of either form calls at its boundary."""
    return result if isinstance(result, IdentifyResult) else IdentifyResult.from_dict(result)


def result_schema() -> dict[str, Any]:
    """The JSON schema of a result (``identification/result.schema.json``)."""
    text = resources.files("identification").joinpath("result.schema.json").read_text("utf-8")
    return dict(json.loads(text))


def _opt_float(v: Any) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _nan_null(v: float) -> float | None:
    """NaN as JSON writes it (null), for comparing a typed field with its parse."""
    return None if math.isnan(v) else v


def _mapping(d: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any] | None:
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, Mapping):
        raise ResultError(f"{where}'{key}' is a {type(v).__name__}, not a mapping")
    return v


class _Raw:
    """The JSON object a dataclass was parsed from, and its write-back (module doc)."""

    raw: Mapping[str, Any]

    def _typed(self) -> dict[str, Any]:
        """The typed fields by JSON key (``_MISSING``: the key is absent)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The JSON object: ``raw`` with the typed fields that differ from its parse
        written back."""
        out = dict(self.raw)
        base = type(self)._reparse(self.raw)._typed() if self.raw else {}
        for key, value in self._typed().items():
            if base.get(key, _MISSING) is value or base.get(key, _MISSING) == value:
                continue
            if value is _MISSING:
                out.pop(key, None)
            else:
                out[key] = value
        return out

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> _Raw:
        raise NotImplementedError


_MISSING: Any = object()


@dataclass(frozen=True)
class Tuning(_Raw):
    """A PI/PID tuning in ISA form: u = K·(b·r − y + (1/(Ti·s))·e − Td·s·y).

    ``method``: the rule's name (``amigo_pi``, ``MIGO``, ...); ``Ms``: its predicted
    maximum sensitivity on the model."""

    K: float
    Ti: float
    Td: float = 0.0
    b: float = 1.0
    method: str = ""
    Ms: float | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], method: str = "") -> Tuning:
        """Parse a tuning; K or Ti null (a number that could not be computed) is NaN, so
        :attr:`finite` is False."""
        try:
            K, Ti = (math.nan if d[k] is None else float(d[k]) for k in ("K", "Ti"))
        except (KeyError, TypeError, ValueError) as exc:
            raise ResultError(f"a tuning needs numbers K and Ti ({exc})") from None
        return cls(K=K, Ti=Ti, Td=float(d.get("Td") or 0.0),
                   b=float(d["b"]) if d.get("b") is not None else 1.0, method=method,
                   Ms=_opt_float(d.get("Ms")), raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> Tuning:
        return cls.from_dict(raw)

    def _typed(self) -> dict[str, Any]:
        return {"K": _nan_null(self.K), "Ti": _nan_null(self.Ti), "Td": self.Td, "b": self.b,
                "Ms": self.Ms if self.Ms is not None else _MISSING}

    @property
    def finite(self) -> bool:
        """K finite and positive, Ti finite and positive, Td and b finite: applicable."""
        return (math.isfinite(self.K) and self.K > 0 and math.isfinite(self.Ti)
                and self.Ti > 0 and math.isfinite(self.Td) and math.isfinite(self.b))


@dataclass(frozen=True)
class ModelFit(_Raw):
    """One identified model G(s) = num(s)/den(s)·e^(−delay·s) and how well it fits.

    ``num``/``den`` in descending powers of s; ``mse`` the simulation error on the
    experiment, ``fit_percent`` the NRMSE fit; ``nugap`` (chordal, the paper's) and
    ``vinnicombe`` the distances to the true process when one was given (else None);
    ``nugap_bound`` the 95 % bound on it the record supports; ``offset`` and ``drift`` the
    fit's nuisance (y's level and slope beside the model's response); ``tunings`` by rule
    name (:attr:`rules`: with the rules that gave none)."""

    kind: str
    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: float
    mse: float | None = None
    fit_percent: float | None = None
    nugap: float | None = None
    nugap_bound: float | None = None
    tunings: dict[str, Tuning] = field(default_factory=dict)
    vinnicombe: float | None = None
    offset: float | None = None
    drift: float | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def parameters(self) -> dict[str, float | None]:
        """The model as an engineer reads it (K or Kv, T or T1/T2 or wn/zeta, T3, Tz, L;
        ``identification.report.time_constants``), as the result carries it; empty when
        it carries none."""
        p = self.raw.get("parameters")
        return {str(k): _opt_float(v) for k, v in p.items()} if isinstance(p, Mapping) else {}

    @property
    def reduction(self) -> Mapping[str, Any] | None:
        """A reduced model's origin (``{"from": kind, "chordal_distance", "method"}``): the
        FOTD closest to the chosen model, not a fit of the record; None for a fit."""
        r = self.raw.get("reduction")
        return r if isinstance(r, Mapping) else None

    @property
    def rules(self) -> dict[str, Tuning | None]:
        """Every tuning rule the result reports for this model, in its order: the tuning,
        or None where the rule gave none (infeasible); entries that are not tunings (the
        FOTD equivalent) are left out."""
        raw_t = self.raw.get("tunings")
        if not isinstance(raw_t, Mapping):
            return dict(self.tunings)
        return {str(name): self.tunings.get(str(name)) for name, t in raw_t.items()
                if t is None or str(name) in self.tunings}

    @property
    def gain(self) -> float:
        """Static gain G(0) (inf for an integrating model)."""
        return self.num[-1] / self.den[-1] if self.den[-1] != 0 else float("inf")

    def freqresp(self, w: Any) -> Any:
        """G(jω) at the angular frequencies ``w`` (rad/s), complex (a numpy array)."""
        import numpy as np

        s = 1j * np.asarray(w, dtype=float)
        return np.polyval(self.num, s) / np.polyval(self.den, s) * np.exp(-self.delay * s)

    def as_model_dict(self) -> dict[str, Any]:
        """``{"num", "den", "delay"}``: the form a job's ``true_model`` and the metrics take."""
        return {"num": list(self.num), "den": list(self.den), "delay": self.delay}

    @classmethod
    def from_dict(cls, kind: str, d: Mapping[str, Any]) -> ModelFit:
        try:
            num = tuple(float(c) for c in d["num"])
            den = tuple(float(c) for c in d["den"])
            delay = float(d["delay"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ResultError(f"model '{kind}' needs num, den (lists) and delay ({exc})") \
                from None
        tunings = {name: Tuning.from_dict(t, name)
                   for name, t in (d.get("tunings") or {}).items()
                   if isinstance(t, Mapping) and "K" in t and "Ti" in t}
        unc = d.get("uncertainty")
        bound = _opt_float(unc.get("nugap_bound")) if isinstance(unc, Mapping) else None
        return cls(kind=kind, num=num, den=den, delay=delay, mse=_opt_float(d.get("mse")),
                   fit_percent=_opt_float(d.get("fit_percent")),
                   nugap=_opt_float(d.get("nugap")), nugap_bound=bound, tunings=tunings,
                   vinnicombe=_opt_float(d.get("vinnicombe")),
                   offset=_opt_float(d.get("offset")), drift=_opt_float(d.get("drift")),
                   raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> ModelFit:
        return cls.from_dict("", raw)

    def _typed(self) -> dict[str, Any]:
        out: dict[str, Any] = {"num": list(self.num), "den": list(self.den),
                               "delay": self.delay}
        for key in ("mse", "fit_percent", "nugap", "vinnicombe", "offset", "drift"):
            v = getattr(self, key)
            out[key] = v if v is not None else _MISSING
        return out

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        raw_t = self.raw.get("tunings")
        if isinstance(raw_t, Mapping):
            out["tunings"] = {name: (self.tunings[name].to_dict() if name in self.tunings
                                     else t) for name, t in raw_t.items()}
        elif self.tunings:
            out["tunings"] = {name: t.to_dict() for name, t in self.tunings.items()}
        return out


@dataclass(frozen=True)
class TuningCertainty(_Raw):
    """How certain the suggested tuning is (``certainty.tuning``): the suggested PI's worst
    M_s over the chosen model's uncertainty set (``worst_ms``; None: a model of the set is
    not stabilised) against ``threshold_ms``; ``certain`` and the ``reason`` in words."""

    worst_ms: float | None
    certain: bool
    threshold_ms: float | None
    reason: str = ""
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def has_verdict(self) -> bool:
        """The result states ``certain`` (true or false), not only figures."""
        return isinstance(self.raw.get("certain"), bool)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TuningCertainty:
        return cls(worst_ms=_opt_float(d.get("worst_ms")), certain=d.get("certain") is True,
                   threshold_ms=_opt_float(d.get("threshold_ms")),
                   reason=str(d.get("reason") or ""), raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> TuningCertainty:
        return cls.from_dict(raw)

    def _typed(self) -> dict[str, Any]:
        return {"worst_ms": self.worst_ms, "certain": self.certain,
                "threshold_ms": self.threshold_ms, "reason": self.reason}


@dataclass(frozen=True)
class Certainty(_Raw):
    """How certain the answer is: the chosen model's 95 % bound on the chordal nu-gap
    (``nugap_bound``) against ``threshold``; ``certain`` and the ``reason`` in words;
    ``tuning``: how certain the suggested tuning is (None when absent)."""

    model: str
    nugap_bound: float | None
    certain: bool
    threshold: float | None
    reason: str = ""
    tuning: TuningCertainty | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def has_verdict(self) -> bool:
        """The result states ``certain`` (true or false), not only figures."""
        return isinstance(self.raw.get("certain"), bool)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Certainty:
        tuning = _mapping(d, "tuning", "certainty.")
        return cls(model=str(d.get("model") or ""), nugap_bound=_opt_float(d.get("nugap_bound")),
                   certain=d.get("certain") is True, threshold=_opt_float(d.get("threshold")),
                   reason=str(d.get("reason") or ""),
                   tuning=TuningCertainty.from_dict(tuning) if tuning is not None else None,
                   raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> Certainty:
        return cls.from_dict(raw)

    def _typed(self) -> dict[str, Any]:
        return {"model": self.model, "nugap_bound": self.nugap_bound, "certain": self.certain,
                "threshold": self.threshold, "reason": self.reason,
                "tuning": self.tuning.to_dict() if self.tuning is not None else _MISSING}


@dataclass(frozen=True)
class SuggestedTuning(_Raw):
    """The tuning the worker suggests for the chosen model: ``pi`` and ``pid`` (None where
    no rule gave one), each with the rule that made it (``Tuning.method``)."""

    model: str
    pi: Tuning | None
    pid: Tuning | None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def get(self, kind: str) -> Tuning | None:
        """``pi`` or ``pid``; None for anything else."""
        return self.pi if kind == "pi" else self.pid if kind == "pid" else None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SuggestedTuning:
        def one(kind: str) -> Tuning | None:
            t = d.get(kind)
            if t is None:
                return None
            if not isinstance(t, Mapping):
                raise ResultError(f"'tuning.{kind}' is a {type(t).__name__}, not a mapping")
            return Tuning.from_dict(t, str(d.get(f"{kind}_method") or ""))

        return cls(model=str(d.get("model") or ""), pi=one("pi"), pid=one("pid"), raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> SuggestedTuning:
        return cls.from_dict(raw)

    def _typed(self) -> dict[str, Any]:
        return {k: (t.to_dict() if t is not None else None)
                for k, t in (("pi", self.pi), ("pid", self.pid))}


@dataclass(frozen=True)
class Agreement(_Raw):
    """RelAuto's confirmation, the worker's answer to a job that carried the previous
    checkpoint's answer (``IdentifyJob.previous``): the two chosen models lie within the
    sum of their two nu-gap bounds (``distance`` <= ``limit``; else, by the triangle
    inequality, one of the bounds is wrong)."""

    agrees: bool
    distance: float | None = None
    limit: float | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Agreement:
        return cls(agrees=d.get("agrees") is True, distance=_opt_float(d.get("distance")),
                   limit=_opt_float(d.get("limit")), raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> Agreement:
        return cls.from_dict(raw)

    def _typed(self) -> dict[str, Any]:
        return {"agrees": self.agrees, "distance": self.distance, "limit": self.limit}


def _opt_int(v: Any) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) else None


@dataclass(frozen=True)
class ExperimentInfo:
    """What the record was (the result's ``experiment``): ``samples`` at the interval
    ``h`` (s) over ``duration`` (s); ``noise_sigma`` the measurement noise's σ in y's unit;
    ``resampled`` onto a uniform grid, with ``missing_samples`` filled; ``segment`` the
    clean part identified (``--longest-segment``: start_sample, stop_sample, of_samples,
    t_start, t_end, reason); a session's record adds its ``design``, relay ``switches`` and
    its time ``duration_s`` (s).  None where the result does not say."""

    samples: int | None = None
    h: float | None = None
    duration: float | None = None
    noise_sigma: float | None = None
    resampled: bool = False
    missing_samples: int = 0
    segment: Mapping[str, Any] | None = None
    design: str | None = None
    switches: int | None = None
    duration_s: float | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ExperimentInfo:
        seg, design = d.get("segment"), d.get("design")
        return cls(samples=_opt_int(d.get("samples")), h=_opt_float(d.get("h")),
                   duration=_opt_float(d.get("duration")),
                   noise_sigma=_opt_float(d.get("noise_sigma")),
                   resampled=bool(d.get("resampled")),
                   missing_samples=_opt_int(d.get("missing_samples")) or 0,
                   segment=seg if isinstance(seg, Mapping) else None,
                   design=str(design) if design is not None else None,
                   switches=_opt_int(d.get("switches")),
                   duration_s=_opt_float(d.get("duration_s")))


@dataclass(frozen=True)
class Flag:
    """A quality flag: its ``code`` (``poor_fit``, ``pi_wrong_sign``, ``record_aborted``...)
    and the ``message`` an engineer reads; ``raw``: the JSON object."""

    code: str
    message: str
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Flag:
        return cls(code=str(d.get("code")), message=str(d.get("message") or ""), raw=dict(d))


@dataclass(frozen=True)
class IdentifyResult(_Raw):
    """The worker's answer (``result.schema.json``).

    ``models`` by kind; ``best``: the chosen kind (None when no model was identified) and
    ``best_reason``; ``certainty`` and ``tuning`` (None when absent); ``experiment``: what
    the record was (samples, h, duration, design...; typed: :attr:`record`);
    ``agreement``: with the previous checkpoint's answer, when the job carried one.
    Read-only views of the report's annotations: :attr:`units`, :attr:`flags`,
    :attr:`offset_fixed`."""

    models: dict[str, ModelFit] = field(default_factory=dict)
    best: str | None = None
    best_reason: str = ""
    certainty: Certainty | None = None
    tuning: SuggestedTuning | None = None
    experiment: Mapping[str, Any] = field(default_factory=dict)
    agreement: Agreement | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def best_model(self) -> ModelFit | None:
        return self.models.get(self.best) if self.best is not None else None

    @property
    def record(self) -> ExperimentInfo:
        """:attr:`experiment` typed (what the record was)."""
        return ExperimentInfo.from_dict(self.experiment)

    @property
    def units(self) -> dict[str, str]:
        """The units the result names (``{"t", "u", "y"}``, written by
        ``identification.report.annotate``); empty when it names none."""
        u = self.raw.get("units")
        return ({str(k): str(v) for k, v in u.items() if v is not None}
                if isinstance(u, Mapping) else {})

    @property
    def flags(self) -> tuple[Flag, ...]:
        """Why the suggested tuning must not be used as if fine, or why the record is
        suspect (``flags``; ``identification.report.quality_flags``); entries without a
        code are left out."""
        f = self.raw.get("flags")
        if not isinstance(f, Sequence) or isinstance(f, str):
            return ()
        return tuple(Flag.from_dict(x) for x in f if isinstance(x, Mapping) and "code" in x)

    @property
    def offset_fixed(self) -> bool:
        """The identification fixed every model's offset at the record's operating point
        (``nuisance.offset_fixed``)."""
        n = self.raw.get("nuisance")
        return isinstance(n, Mapping) and bool(n.get("offset_fixed"))

    @property
    def certain(self) -> bool:
        """The answer's model is certain (``certainty.certain``; False without a
        certainty)."""
        return self.certainty is not None and self.certainty.certain

    @property
    def tuning_certain(self) -> bool:
        """The answer's suggested tuning is certain (``certainty.tuning.certain``; False
        without it): what RelAuto stops on."""
        return (self.certainty is not None and self.certainty.tuning is not None
                and self.certainty.tuning.certain)

    @classmethod
    def from_dict(cls, d: Any) -> IdentifyResult:
        """Parse a worker's result; ResultError (naming the key) for a wrong shape."""
        if not isinstance(d, Mapping):
            raise ResultError(f"the worker's result is a {type(d).__name__}, not a mapping")
        models_d = _mapping(d, "models", "")
        models = {str(k): ModelFit.from_dict(str(k), m) for k, m in (models_d or {}).items()
                  if isinstance(m, Mapping) and "num" in m}
        best = d.get("best")
        if best is not None and not isinstance(best, str):
            raise ResultError(f"'best' is a {type(best).__name__}, not a string")
        cert = _mapping(d, "certainty", "")
        tuning = _mapping(d, "tuning", "")
        agreement = _mapping(d, "agreement", "")
        return cls(models=models, best=best, best_reason=str(d.get("best_reason") or ""),
                   certainty=Certainty.from_dict(cert) if cert is not None else None,
                   tuning=SuggestedTuning.from_dict(tuning) if tuning is not None else None,
                   experiment=dict(_mapping(d, "experiment", "") or {}),
                   agreement=Agreement.from_dict(agreement) if agreement is not None else None,
                   raw=dict(d))

    @classmethod
    def _reparse(cls, raw: Mapping[str, Any]) -> IdentifyResult:
        return cls.from_dict(raw)

    def _typed(self) -> dict[str, Any]:
        return {"best": self.best if self.best is not None or "best" in self.raw else _MISSING}

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        raw_m = self.raw.get("models")
        if isinstance(raw_m, Mapping) or self.models:
            src = raw_m if isinstance(raw_m, Mapping) else {}
            merged = {k: (self.models[k].to_dict() if k in self.models else v)
                      for k, v in src.items()}
            merged.update({k: m.to_dict() for k, m in self.models.items() if k not in merged})
            out["models"] = merged
        parts: tuple[tuple[str, _Raw | None], ...] = (
            ("certainty", self.certainty), ("tuning", self.tuning),
            ("agreement", self.agreement))
        for key, part in parts:
            if part is not None:
                out[key] = part.to_dict()
        if self.experiment or isinstance(self.raw.get("experiment"), Mapping):
            out["experiment"] = dict(self.experiment)
        return out

    def previous_for_next(self) -> dict[str, Any] | None:
        """What the next checkpoint's job carries of this answer (``IdentifyJob.previous``):
        the chosen model and its bound; None when either is missing."""
        best = self.best_model
        bound = self.certainty.nugap_bound if self.certainty is not None else None
        if best is None or bound is None:
            return None
        return {"model": best.as_model_dict(), "nugap_bound": bound}

    def to_json(self) -> str:
        """Standard JSON (NaN and infinities as null)."""
        from .fileio import json_safe

        return json.dumps(json_safe(self.to_dict()))


@dataclass(frozen=True)
class IdentifyJob:
    """What the runtime asks the worker: identify ``experiment`` (the sequencer's
    ``{"t", "u", "y", "phase", "meta"}``) or the log at ``log``, for ``models``, with the
    true process ``true_model`` ((num, den, delay)) when known (it adds the nu-gaps).
    ``previous``: RelAuto's previous checkpoint's answer (``{"model": {"num", "den",
    "delay"}, "nugap_bound"}``: :meth:`IdentifyResult.previous_for_next`); the result then
    says whether the two agree (``agreement``).  ``threshold_ms``: the worst M_s over the
    model's uncertainty set at which the tuning is certain (``certainty.tuning``; None:
    the worker's default, 2.0)."""

    experiment: Any = None  # the sequencer's experiment dict, passed to Experiment.from_dict
    log: str | None = None
    models: tuple[str, ...] | None = None
    true_model: tuple[tuple[float, ...], tuple[float, ...], float] | None = None
    source: str = "<job>"
    previous: Mapping[str, Any] | None = None
    threshold_ms: float | None = None

    def __post_init__(self) -> None:
        if (self.experiment is None) == (self.log is None):
            raise JobError("a job needs exactly one of an experiment and a log")

    @classmethod
    def from_payload(cls, payload: Any) -> IdentifyJob:
        """A job from its JSON form: a log path, an experiment dict, or ``{"experiment" |
        "log", "models", "true_model", "source"}``; JobError names what is wrong."""
        import os

        if isinstance(payload, (str, os.PathLike)):
            return cls(log=os.fspath(payload))
        if not isinstance(payload, Mapping):
            raise JobError(f"payload must be a log path or a dict, got {type(payload).__name__}")
        models = _job_models(payload["models"]) if "models" in payload else None
        true_model = (_job_true_model(payload["true_model"])
                      if payload.get("true_model") is not None else None)
        previous = _mapping_or_job_error(payload, "previous")
        threshold = _job_threshold(payload.get("threshold_ms"))
        if "log" in payload:
            return cls(log=str(payload["log"]), models=models, true_model=true_model,
                       previous=previous, threshold_ms=threshold)
        return cls(experiment=payload.get("experiment", payload), models=models,
                   true_model=true_model, source=str(payload.get("source", "<job>")),
                   previous=previous, threshold_ms=threshold)

    def to_payload(self) -> dict[str, Any]:
        """The JSON form (:meth:`from_payload` reads it back)."""
        out: dict[str, Any] = ({"log": self.log} if self.log is not None
                               else {"experiment": dict(self.experiment or {}),
                                     "source": self.source})
        if self.models is not None:
            out["models"] = list(self.models)
        if self.true_model is not None:
            num, den, delay = self.true_model
            out["true_model"] = [list(num), list(den), delay]
        if self.previous is not None:
            out["previous"] = dict(self.previous)
        if self.threshold_ms is not None:
            out["threshold_ms"] = self.threshold_ms
        return out

    def options(self) -> dict[str, Any]:
        """The keyword arguments of ``identify`` this job sets."""
        out: dict[str, Any] = {}
        if self.models is not None:
            out["models"] = self.models
        if self.true_model is not None:
            num, den, delay = self.true_model
            out["true_model"] = (list(num), list(den), delay)
        if self.threshold_ms is not None:
            out["threshold_ms"] = self.threshold_ms
        return out


def _mapping_or_job_error(payload: Mapping[str, Any], key: str) -> Mapping[str, Any] | None:
    v = payload.get(key)
    if v is not None and not isinstance(v, Mapping):
        raise JobError(f"{key} must be a mapping, got {type(v).__name__}")
    return v


def _job_threshold(thr: Any) -> float | None:
    """The job's ``threshold_ms``: None, or a finite number > 1 (an M_s)."""
    if thr is None:
        return None
    if (isinstance(thr, bool) or not isinstance(thr, (int, float)) or not math.isfinite(thr)
            or not thr > 1.0):
        raise JobError(f"threshold_ms must be a number > 1 (an M_s), got {thr!r}")
    return float(thr)


def _job_models(models: Any) -> tuple[str, ...]:
    if isinstance(models, str):
        models = [m.strip() for m in models.split(",") if m.strip()]
    if not isinstance(models, Sequence):
        raise JobError(f"models must be a list of kinds, got {type(models).__name__}")
    bad = [m for m in models if m not in KNOWN_KINDS]
    if bad or not models:
        raise JobError(f"unknown models {bad} (known: {', '.join(KNOWN_KINDS)})")
    return tuple(models)


def _job_true_model(tm: Any) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    try:
        if isinstance(tm, Mapping):
            tm = (tm["num"], tm["den"], tm.get("delay", 0.0))
        num, den, delay = tm
        return (tuple(float(c) for c in num), tuple(float(c) for c in den), float(delay))
    except (TypeError, ValueError, KeyError) as exc:
        raise JobError(f"true_model must be [num, den, delay] ({exc})") from None
