"""The nuisance regressors: offset, initial state and drift, where the record supports them.

The plain fits have an offset only.  When the record starts with the sequencer's NOISE
phase at constant u, that phase shows the start stationary (:func:`operating_point`): no
initial state, and a drift only if the sequencer's 3-sigma drift test found one.
Otherwise initial state and drift are tried on the richest model and kept only if BIC
with twice the penalty prefers them and they are plausible (:func:`nuisance_decision`);
then every model is refitted with them (:func:`nuisance_refits`).  Where a noise phase
measured the operating point and the richest model's residual is coloured, every model is
refitted with the offset fixed there (:func:`offset_rule`, :func:`fixed_offset_refits`):
a free offset then absorbs structure error and moves the static gain.
"""

from __future__ import annotations

import numpy as np

from .experiment import Experiment
from .fit import FitResult, refine
from .forms import FIT_CHAIN, nested_from
from .initial import ORDER
from .structure import richest
from .uncertainty import white_factor_se

__all__ = ["NUISANCE_EVAL", "MIN_NOISE_SAMPLES", "OFFSET_COLOUR_Z", "noise_sigma",
           "operating_point", "offset_rule", "colour_limit", "fixed_offset_refits",
           "nuisance_decision", "nuisance_refits"]

NUISANCE_EVAL = 60  # warm-started refit when initial state / drift are added
MIN_NOISE_SAMPLES = 20
OFFSET_COLOUR_Z = 1.0  # offset_rule: coloured = f above 1 by this many std. errors of f


def noise_sigma(exp: Experiment) -> float | None:
    s = exp.meta.get("noise_sigma")
    if s is not None:
        return float(s)
    if exp.phase is not None:
        y = exp.y[np.asarray(exp.phase).astype(str) == "NOISE"]
        if y.size > 3:
            return float(np.std(np.diff(y)) / np.sqrt(2.0))
    return None


def operating_point(ex: Experiment) -> float | None:
    """The output's operating point measured before the relay: the mean of y over the
    leading NOISE phase when it has at least ``MIN_NOISE_SAMPLES`` samples at constant u;
    None otherwise (then the offset is estimated with the model)."""
    if ex.phase is None:
        return None
    ph = np.asarray(ex.phase).astype(str)
    if ph[0] != "NOISE":
        return None
    n = int(np.argmax(ph != "NOISE")) if np.any(ph != "NOISE") else ph.size
    if n < MIN_NOISE_SAMPLES or np.ptp(ex.u[:n]) > 0:
        return None
    return float(np.mean(ex.y[:n]))


def offset_rule(fits: dict[str, FitResult], y_op: float | None,
                 lrf: float, samples: int | None = None) -> tuple[bool, str]:
    """Whether every model is refitted with its offset fixed at the operating point the
    noise phase measured (``y_op``), and why.

    The noise phase holds u constant with the process at rest, so it measures the output's
    operating point independently of any model.  A free offset is one more regressor of the
    fit.  Where the richest model's residual is white (long-run variance factor ``lrf`` =
    1) the structure explains the record and the free offset is the more precise estimate
    of that same level (it uses every sample).  Where the residual is coloured (``lrf`` >
    1: the structure does not explain the record - a high-order or lag process fitted by an
    SOTD), the free offset absorbs structure error instead, and with it the static gain
    moves, the largest term of the nu-gap on a short record (a freedom that lowers the MSE
    but not the model error).  Then the offset is the measured one.  ``samples``:
    the record's length, for the sampling error of ``lrf`` (:func:`colour_limit`); None
    counts any factor above 1 as coloured."""
    if y_op is None:
        return False, "no noise phase at constant u before the relay: the offset is estimated"
    if any(f.fixed_offset is not None for f in fits.values()):
        return False, "the offset is already fixed at the operating point"
    limit = colour_limit(samples) if samples else 1.0
    if lrf <= limit:
        return False, (f"the residual is white (long-run variance factor {lrf:.2f} <= "
                       f"{limit:.2f}): the offset is estimated with the model")
    return True, (f"the residual is coloured (long-run variance factor {lrf:.2f}): the "
                  "structure does not explain the record, so the offset is fixed at the "
                  f"operating point the noise phase measured ({y_op:.6g}) instead of "
                  "absorbing structure error")


def colour_limit(samples: int) -> float:
    """The long-run variance factor above which a residual of ``samples`` samples counts as
    coloured: 1 + ``OFFSET_COLOUR_Z`` standard errors of a white residual's factor
    (:func:`.uncertainty.white_factor_se`; the bound's white tolerance uses ``Z_WHITE`` of
    them)."""
    return 1.0 + OFFSET_COLOUR_Z * white_factor_se(samples)


def fixed_offset_refits(fits: dict[str, FitResult], ex: Experiment, h: float,
                         y_op: float, starts: dict[str, list]) -> dict[str, FitResult]:
    """Every model refitted with the offset fixed at ``y_op`` (same nuisance regressors):
    the full search, with the free-offset optimum and the nested start of the simpler
    refitted model among the starts (so the nesting holds again)."""
    out: dict[str, FitResult] = {}
    for kind in FIT_CHAIN:
        if kind not in fits:
            continue
        f = fits[kind]
        extra = [(f.a, f.L), *nested_from(kind, out, h)]
        out[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts[kind], drift=f.drift_used,
                           initial_state=f.initial_state_used, extra_starts=extra,
                           offset=y_op)
    return out


def _plausible_nuisance(fit: FitResult, y: np.ndarray, duration: float) -> bool:
    """Offset inside the data's range (widened by its span), drift over the record below
    the data's span: anything else is the regressor absorbing model error."""
    span = float(np.ptp(y)) or 1.0
    lo, hi = float(np.min(y)) - span, float(np.max(y)) + span
    return lo <= fit.offset <= hi and abs(fit.drift) * duration <= span


def nuisance_decision(fits: dict[str, FitResult], ex: Experiment, h: float, sigma: float | None,
              requested: tuple[bool | None, bool | None],
              y_op: float | None) -> tuple[bool, bool, str]:
    """Decide initial state and drift on the richest plain fit (see module doc)."""
    want_x0, want_drift = requested
    if want_x0 is not None and want_drift is not None:
        return bool(want_x0), bool(want_drift), "as requested"
    kind = richest(fits)
    plain = fits[kind]
    seq_drift = ex.meta.get("drift")
    if (y_op is not None and want_drift is None and isinstance(seq_drift, (int, float))
            and not (np.isfinite(seq_drift) and seq_drift != 0.0)):
        return bool(want_x0), False, ("the noise phase shows a stationary start and no "
                                      "significant drift (the sequencer's 3-sigma test)")
    N = ex.y.size
    duration = max(float(ex.t[-1] - ex.t[0]), h)
    floor = (1e-9 * float(np.ptp(ex.y))) ** 2
    if sigma is not None and plain.mse <= sigma**2 * (1.0 + 4.0 * np.sqrt(2.0 / N)):
        return bool(want_x0), bool(want_drift), (
            f"{kind} without them fits to the noise level (MSE {plain.mse:.3g} vs "
            f"sigma^2 {sigma**2:.3g}): not supported")
    best = (False, False, plain)
    # a measured operating point (noise phase at constant u) shows the start stationary:
    # no initial state then, a drift only
    options = [(True, False), (True, True)] if y_op is None else [(False, True)]
    if want_x0 is not None:
        options = [(bool(want_x0), True)]
    if want_drift is False:
        options = [(True, False)]
    for x0, dr in options:
        f = refine(kind, ex.t, ex.u, ex.y, h, [], NUISANCE_EVAL, drift=dr, initial_state=x0,
                   warm=(plain.a, plain.L), offset=plain.fixed_offset)
        extra = (x0 * ORDER[kind] + dr) - (best[0] * ORDER[kind] + best[1])
        gain = N * np.log(max(best[2].mse, floor) / max(f.mse, floor))
        if extra > 0 and gain > 2.0 * extra * np.log(N) and _plausible_nuisance(
                f, ex.y, duration):
            best = (x0, dr, f)
    if not (best[0] or best[1]):
        return False, False, "initial state / drift not supported (BIC x2, plausibility)"
    return best[0], best[1], (f"supported by {kind}: MSE {plain.mse:.3g} -> {best[2].mse:.3g}")


def nuisance_refits(kinds: tuple[str, ...], plain: dict[str, FitResult], ex: Experiment,
            h: float, x0: bool, dr: bool, starts: dict[str, list]) -> dict[str, FitResult]:
    """Every model refitted with the nuisance regressors: the full search again (a start
    away from stationarity can move the optimum far), with the plain optimum and the
    nested start of the simpler refitted model among the starts."""
    out: dict[str, FitResult] = {}
    for kind in FIT_CHAIN:
        if kind not in kinds:
            continue
        extra = [(plain[kind].a, plain[kind].L), *nested_from(kind, out, h)]
        out[kind] = refine(kind, ex.t, ex.u, ex.y, h, starts[kind], drift=dr,
                           initial_state=x0, extra_starts=extra,
                           offset=plain[kind].fixed_offset)
    return out
