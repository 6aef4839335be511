"""The replay figure: the fit in time and the Bode diagrams (like the paper's Figs 5-7)."""

from __future__ import annotations

import os

import numpy as np

from .bode_view import bode_view
from .identify import Identification
from .result import IdentifyResult


def plot_identification(ident: Identification, path: str | os.PathLike[str]) -> None:
    """Save a PNG: y and the fitted models over time, u below, Bode magnitude and phase of
    the models (and of the true process when known) as :mod:`.bode_view` draws them (the
    excited band, degenerate parts folded, continuous phase).  Matplotlib, Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    exp = ident.experiment
    models = {k: f.model for k, f in ident.fits.items()}
    fig = plt.figure(figsize=(11, 7.5))
    grid = fig.add_gridspec(3, 2, height_ratios=(2, 1, 1))
    ax_y = fig.add_subplot(grid[0:2, 0])
    ax_u = fig.add_subplot(grid[2, 0], sharex=ax_y)
    ax_m = fig.add_subplot(grid[0, 1])
    ax_p = fig.add_subplot(grid[1:, 1], sharex=ax_m)
    ax_y.plot(exp.t, exp.y, color="0.6", lw=0.7, label="y (measured)")
    for k, f in ident.fits.items():
        ax_y.plot(exp.t, f.yhat, lw=1.2, label=f"{k.upper()} (MSE {f.mse:.3g})")
    ax_y.set_ylabel("y")
    ax_y.legend(fontsize=8)
    ax_y.set_title(os.path.basename(exp.source or "experiment"))
    ax_u.step(exp.t, exp.u, where="post", color="k", lw=0.8)
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("t [s]")
    curves = dict(models)
    if ident.true_model is not None:
        curves["true"] = ident.true_model
    best = IdentifyResult.from_dict(ident.result).best
    if best in curves:  # the chosen model centres the band when the record has no switches
        curves = {best: curves[best], **curves}
    view = bode_view(curves, h=exp.h if exp.samples > 1 else None,
                     switch_times=exp.meta.get("switch_times"),
                     t_period=exp.meta.get("t_period"), points=600)
    notes: list[str] = []
    for name in [*models, *(["true"] if ident.true_model is not None else [])]:
        c = view["curves"][name]
        style = {"color": "k", "ls": "--"} if name == "true" else {}
        ax_m.loglog(c["w"], c["mag"], label=name.upper() if name != "true" else "true", **style)
        ax_p.semilogx(c["w"], c["phase_deg"], **style)
        notes += c["folded"]
    band = view["band"]
    if band["source"] in ("relay", "crossover"):
        what = "relay frequency" if band["source"] == "relay" else "phase crossover"
        for ax in (ax_m, ax_p):
            ax.axvline(band["w_centre"], color="0.4", lw=0.8, ls="-.",
                       label=f"{what} {band['w_centre']:.3g} rad/s" if ax is ax_m else None)
    ax_m.set_xlim(band["w_lo"], band["w_hi"])
    if notes:
        ax_p.text(0.01, 0.02, "\n".join(notes), transform=ax_p.transAxes, fontsize=6,
                  color="0.25", va="bottom")
    ax_m.set_ylabel("|P(jω)|")
    ax_m.legend(fontsize=8)
    ax_p.set_ylabel("phase [°]")
    ax_p.set_xlabel("frequency ω [rad/s]")
    lowest = min(min(c["phase_deg"]) for c in view["curves"].values())
    ax_p.set_ylim(max(-540.0, 90.0 * np.floor(lowest / 90.0)), 10.0)
    for ax in (ax_y, ax_u, ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=90)
    plt.close(fig)


__all__ = ["plot_identification"]
