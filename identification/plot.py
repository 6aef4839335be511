"""The replay figure: the fit in time and the Bode diagrams (like the paper's Figs 5-7)."""

from __future__ import annotations

import os

import numpy as np

from .identify import Identification
from .metrics import characteristic_frequencies


def plot_identification(ident: Identification, path: str | os.PathLike[str]) -> None:
    """Save a PNG: y and the fitted models over time, u below, Bode magnitude and phase of
    the models (and of the true process when known).  Matplotlib with the Agg backend."""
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
    all_models = list(models.values()) + ([ident.true_model] if ident.true_model else [])
    lo, hi = characteristic_frequencies(*all_models)
    w = np.geomspace(lo * 10, hi / 10, 600)
    curves = list(models.items())
    if ident.true_model is not None:
        curves.append(("true", ident.true_model))
    for name, m in curves:
        P = m.freqresp(w)
        ph = np.unwrap(np.angle(np.polyval(m.num, 1j * w) / np.polyval(m.den, 1j * w)))
        style = {"color": "k", "ls": "--"} if name == "true" else {}
        ax_m.loglog(w, np.abs(P), label=name.upper() if name != "true" else "true", **style)
        ax_p.semilogx(w, np.degrees(ph - w * m.delay), **style)
    ax_m.set_ylabel("|P(jw)|")
    ax_m.legend(fontsize=8)
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("w [rad/s]")
    ax_p.set_ylim(-540, 90)
    for ax in (ax_y, ax_u, ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=90)
    plt.close(fig)


__all__ = ["plot_identification"]
