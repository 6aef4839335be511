"""How certain the identification is: the chosen model's nu-gap bound against a threshold.

``CERTAIN_THRESHOLD`` = 0.10 times the chordal scale (:func:`.uncertainty.chordal_scale`).
Why 0.10: a controller with generalised stability margin b(P, C) keeps arcsin
b(P_true, C) >= arcsin b(P, C) - arcsin nu(P, P_true) (Vinnicombe); the AMIGO/MIGO
tunings (M_s ~ 1.4) have b ~ 0.3, so a nu-gap below 0.1 keeps at least about two thirds
of that margin.
"""

from __future__ import annotations

from typing import Any

from .forms import CHAIN
from .models import Model
from .uncertainty import chordal_scale

__all__ = ["CERTAIN_THRESHOLD", "certainty", "checkpoint_agreement", "rival_of"]

CERTAIN_THRESHOLD = 0.10


def rival_of(best: str, to_best: dict[str, float]) -> tuple[str, float] | None:
    """The next richer model of the chain after the chosen one and its chordal distance to
    it (None when there is none or it was not fitted)."""
    i = CHAIN.index(best) if best in CHAIN else len(CHAIN)
    nxt = CHAIN[i + 1] if i + 1 < len(CHAIN) else None
    return (nxt, to_best[nxt]) if nxt in to_best else None


def certainty(best: str, bound: float, model: Model,
              rival: tuple[str, float] | None = None,
              parts: dict[str, Any] | None = None) -> dict[str, Any]:
    """Certain: the chosen model's bound within ``CERTAIN_THRESHOLD`` times its chordal
    scale (:func:`.uncertainty.chordal_scale`, 1 wherever |P| crosses 1) *and* the next
    richer model of the chain (``rival``: kind, chordal distance to the chosen one) within
    that threshold of it.

    Why scaled: the chordal metric is not unit-free; for a plant whose gain is small in its
    units (the double tank, 0.03 m/V) every distance and the controller's stability margin
    b(P, C) shrink together (AMIGO PI there: b 0.011 in m and V, 0.24 for the
    gain-normalised plant), so an unscaled 0.10 would call a model with three times the
    true gain certain.

    Why the rival: the bound is the chosen structure's own (its parameters' spread and the
    misfit its residuals show); a structural error that leaves no trace in the residuals
    is invisible to it.  The next richer model contains the chosen one and lost the choice
    only by parsimony (its BIC gain below ``BIC_TIE``): when it fits as well and still lies
    farther from the chosen model than the threshold, the record leaves two materially
    different models standing, and the answer is not certain.  Measured over the 3-seed
    batch (1,197 cases; ``benchmarks/identification_peers.py``): 10 answers were
    certain with a true nu-gap above the threshold, 9 of them process 22 (e^{-s}/(1 +
    0.01 s)^2, a near pure delay: the FOTD's bound 0.03-0.045, its true nu-gap 0.20-0.23,
    the SOTD 0.22 away at the same MSE and 0.002-0.025 from the truth); the rule makes
    those 9 uncertain and one correct answer (0.004) with them.  ``identify_full`` then
    raises the chosen model's bound to the rival's distance (``uncertainty.rival_part``):
    the truth may be where the rival is, and "certain <=> bound <= threshold" stays true
    for a reader of the bound alone (coverage 92.6 -> 93.1 %, median bound unchanged).
    Only the next model counts: two steps up, the SOZTD on a first-order process is a
    pole-zero pair on a flat valley of the MSE (its own bound near 1), whose point
    estimate says nothing (counting it made 45 more correct answers uncertain)."""
    scale = chordal_scale(model)
    threshold = CERTAIN_THRESHOLD * scale
    within = bool(bound <= threshold)
    out: dict[str, Any] = {"model": best, "nugap_bound": float(bound), "certain": within,
                           "threshold": float(threshold), "chordal_scale": scale,
                           "base_threshold": CERTAIN_THRESHOLD}
    if rival is not None:
        kind, dist = rival
        out.update(rival=kind, rival_distance=float(dist))
        if within and not dist <= threshold:
            out["certain"] = False
            out["reason"] = (f"the {kind}, which contains the {best} and fits at least as "
                             f"well, lies {dist:.3g} from it (> threshold {threshold:.3g}): "
                             "the record does not decide between them")
    if "reason" not in out:
        out["reason"] = (f"nu-gap bound {bound:.3g} "
                         f"{'<=' if within else '>'} threshold {threshold:.3g}"
                         + ("" if within else _bound_why(best, parts)))
    return out


def _bound_why(best: str, parts: dict[str, Any] | None) -> str:
    """Which part of the bound (``parts``: the model's uncertainty dict) makes it large,
    in the engineer's terms: what would narrow it."""
    if not parts:
        return ""
    q = parts.get("variance_part")
    c = parts.get("structure_part")
    if not (isinstance(q, float) and isinstance(c, float)):
        return ""
    if c > q:
        return (f", mostly its structure part: the residual is coloured (long-run variance "
                f"factor {parts.get('inflation', float('nan')):.3g}, 1 = white), so the "
                f"record shows dynamics or a nonlinearity the {best} does not explain")
    return (", mostly the parameters' spread: a longer experiment (more switches, a "
            "chirp) narrows it")


def checkpoint_agreement(previous: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    """RelAuto's confirmation of an answer by the previous checkpoint's (``previous``:
    ``{"model": {"num", "den", "delay"}, "nugap_bound"}``): the two chosen models lie
    within the sum of their two nu-gap bounds - else, by the triangle inequality, at least
    one bound is wrong.  The chordal distance is the max over a 200-point log grid between
    the two models' characteristic frequencies (~0.3 ms).  Returns ``{"agrees", "distance",
    "limit", "previous_bound"}``; a model or bound that is missing or not finite never
    agrees (distance and limit None)."""
    import numpy as np

    from .metrics import characteristic_frequencies, chordal
    from .models import as_model

    out: dict[str, Any] = {"agrees": False, "distance": None, "limit": None,
                           "previous_bound": previous.get("nugap_bound")}
    try:
        m0 = as_model(previous["model"])
        m1 = as_model(result["models"][result["best"]])
        b = [float(previous["nugap_bound"]), float(result["certainty"]["nugap_bound"])]
        if m0 is None or m1 is None:
            return out
        lo, hi = characteristic_frequencies(m0, m1)
        w = np.concatenate(([0.0], np.geomspace(lo, hi, 200)))
        d = float(np.max(chordal(m0.freqresp(w), m1.freqresp(w))))
    except (AttributeError, KeyError, TypeError, ValueError):  # a malformed answer
        return out
    out.update(agrees=bool(d <= b[0] + b[1]), distance=d, limit=b[0] + b[1])
    return out
