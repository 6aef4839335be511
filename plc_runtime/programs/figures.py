"""Figures of an autotune run, like the paper's Figures 5-12, for a commissioning report.

Everything here works on plain arrays and result dicts, after the scan loop has stopped
(plotting never runs inside a scan); matplotlib uses the Agg backend. Every axis has its
quantity and unit (``units`` = {"t", "u", "y"}, from the session's ``units``; "1" for a
dimensionless quantity), every curve and shaded phase a legend entry. Each function saves
the PNG and returns the figure's path; :func:`last_figures` keeps the matplotlib figure
objects of the latest calls so that tests can read labels and legends.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from identification.bode_view import bode_curve, bode_view, fold_degenerate
from identification.models import Model

PHASE_COLOURS = {"NOISE": "#dddddd", "RELAY": "#d6e9ff", "CHIRP": "#ffe8c2"}
PHASE_LABELS = {"NOISE": "noise estimation", "RELAY": "relay", "CHIRP": "chirp"}
MODEL_STYLES = {"fotd": "C1", "sotd": "C2", "soztd": "C3", "toztd": "C4"}
PHASE_FLOOR_DEG = -450.0
"""The Bode phase axis stops here: below it the delay's phase says nothing more."""

_FIGURES: dict[str, Any] = {}


def last_figures() -> dict[str, Any]:
    """The matplotlib Figure of the latest call of each plot function (by file name)."""
    return dict(_FIGURES)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _unit(units: dict[str, str] | None, key: str) -> str:
    u = (units or {}).get(key) or ("s" if key == "t" else "1")
    return "" if u == "1" else f" [{u}]"


def _save(fig: Any, path: Path, dpi: int = 110) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _FIGURES[Path(path).name] = fig
    _pyplot().close(fig)
    return path


def _shade_phases(ax, t: np.ndarray, phases: list[str], label: bool) -> None:
    start = 0
    seen: set[str] = set()
    for k in range(1, len(phases) + 1):
        if k == len(phases) or phases[k] != phases[start]:
            name = phases[start]
            colour = PHASE_COLOURS.get(name)
            if colour:
                text = PHASE_LABELS.get(name, name.lower()) + " phase"
                ax.axvspan(t[start], t[min(k, len(t) - 1)], color=colour, lw=0, zorder=0,
                           label=text if label and name not in seen else None)
                seen.add(name)
            start = k


def plot_experiment(experiment: dict[str, Any], path: Path, fits: dict | None = None,
                    title: str = "Autotuner experiment",
                    units: dict[str, str] | None = None,
                    labels: dict[str, str] | None = None) -> Path:
    """The experiment: measured y on top (the filtered y thinner, beneath it), hysteresis
    band, the models' simulated responses when given (overlay; ``labels`` their legend
    entries, default "KIND model"), u below, phases shaded."""
    plt = _pyplot()
    t = np.asarray(experiment["t"], dtype=float)
    y = np.asarray(experiment["y"], dtype=float)
    u = np.asarray(experiment["u"], dtype=float)
    meta = experiment.get("meta", {})
    fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5),
                                     height_ratios=(2, 1))
    phases = [str(p) for p in experiment.get("phase", [])]
    if phases:
        _shade_phases(ax_y, t, phases, label=True)
        _shade_phases(ax_u, t, phases, label=False)
    yf = experiment.get("yf")
    if yf is not None and np.any(np.isfinite(np.asarray(yf, dtype=float))):
        ax_y.plot(t, yf, lw=0.8, color="C0", alpha=0.8, zorder=2, label="filtered y")
    ax_y.plot(t, y, lw=0.9, color="0.15", zorder=3, label="y (measured)")
    y0, hyst = meta.get("y0"), meta.get("hysteresis")
    if y0 is not None and hyst is not None and np.isfinite(hyst):
        ax_y.axhline(y0 + hyst, color="C3", ls="--", lw=0.8, label="hysteresis band")
        ax_y.axhline(y0 - hyst, color="C3", ls="--", lw=0.8)
    for name, yhat in (fits or {}).items():
        ax_y.plot(t[: len(yhat)], yhat, lw=1.2, color=MODEL_STYLES.get(name), zorder=4,
                  label=(labels or {}).get(name, f"{name.upper()} model"))
    switches = meta.get("switch_times", [])
    for k, ts in enumerate(switches):
        ax_y.axvline(ts, color="0.6", lw=0.5, label="relay switch" if k == 0 else None)
    t_end = meta.get("t_end_crossing")
    if isinstance(t_end, (int, float)) and np.isfinite(t_end):  # where switch N+1 would be
        ax_y.axvline(t_end, color="0.6", lw=0.5, ls="--", label="end of experiment")
    ax_y.set_ylabel(f"process value y{_unit(units, 'y')}")
    ax_y.legend(loc="best", fontsize=7, ncols=2)
    ax_y.set_title(title)
    ax_u.step(t, u, where="post", color="C4", lw=1.0, label="u (controller output)")
    ax_u.set_ylabel(f"control signal u{_unit(units, 'u')}")
    ax_u.set_xlabel(f"time since experiment start{_unit(units, 't')}")
    ax_u.legend(loc="best", fontsize=7)
    for ax in (ax_y, ax_u):
        ax.grid(True, alpha=0.3)
    return _save(fig, path)


def plot_bode(models: dict[str, dict], path: Path, true_model=None, w: np.ndarray | None = None,
              title: str = "Bode diagram of the identified models",
              units: dict[str, str] | None = None,
              meta: dict[str, Any] | None = None) -> Path:
    """Bode magnitude and phase of each model (num, den, delay) and of the true process.

    Drawn as every Bode plot of the product (:mod:`identification.bode_view`): over the band
    the experiment excited (a decade either side of the relay's frequency, from ``meta``'s
    ``switch_times``; else of the first model's phase crossover), up to the Nyquist
    frequency (``meta``'s ``h``), with degenerate parts folded away (noted in the plot)
    and the phase continuous; the phase axis ends at :data:`PHASE_FLOOR_DEG`."""
    plt = _pyplot()
    meta = meta or {}
    curves = {name: Model(tuple(m["num"]), tuple(m["den"]), float(m["delay"]), name)
              for name, m in models.items()}
    if true_model is not None:
        num, den, delay = tuple(true_model)[:3]
        curves["true"] = Model(tuple(num), tuple(den), float(delay), "true")
    view = bode_view(curves, h=meta.get("h"), switch_times=meta.get("switch_times"),
                     t_period=meta.get("t_period"), points=600)
    band = view["band"]
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.8))
    lowest = 0.0
    notes: list[str] = []
    for name in ["true", *models] if true_model is not None else list(models):
        if w is not None:
            folded = fold_degenerate(curves[name], meta.get("h"), name=name)
            grid = np.asarray(w, dtype=float)
            mag, phase = bode_curve(folded.model, grid)
            notes += folded.notes
        else:
            c = view["curves"][name]
            grid, mag, phase = np.asarray(c["w"]), np.asarray(c["mag"]), np.asarray(
                c["phase_deg"])
            notes += c["folded"]
        label = "true process" if name == "true" else f"{name.upper()} model"
        style = {"color": "k", "lw": 2.0, "ls": "--"} if name == "true" else {
            "color": MODEL_STYLES.get(name), "lw": 1.2}
        ax_m.loglog(grid, mag, label=label, **style)
        ax_p.semilogx(grid, phase, label=label, **style)
        lowest = min(lowest, float(np.min(phase)))
    centre = {"relay": "relay frequency", "crossover": "phase crossover"}.get(band["source"])
    if centre is not None and w is None:
        for ax in (ax_m, ax_p):
            ax.axvline(band["w_centre"], color="0.4", lw=0.8, ls="-.",
                       label=f"{centre} {band['w_centre']:.3g} rad/s" if ax is ax_m else None)
    gain = _unit(units, "y").strip(" []") or "1"
    inp = _unit(units, "u").strip(" []") or "1"
    ax_m.set_ylabel("|P(jω)|" + ("" if gain == inp == "1" else f" [{gain}/{inp}]"))
    ax_m.legend(fontsize=8)
    ax_m.set_title(title)
    ax_p.set_ylabel("phase [°]")
    ax_p.set_xlabel("frequency ω [rad/s]")
    ax_p.axhline(-180.0, color="0.5", lw=0.6, ls=":")
    bottom = max(PHASE_FLOOR_DEG, 90.0 * np.floor(lowest / 90.0))
    ax_p.set_ylim(bottom, 10.0)
    ax_p.set_yticks(np.arange(bottom, 1.0, 90.0))
    if w is None:
        ax_p.set_xlim(band["w_lo"], band["w_hi"])
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    if notes:
        ax_p.text(0.01, 0.02, "\n".join(notes), transform=ax_p.transAxes, fontsize=6.5,
                  color="0.25", va="bottom", bbox={"facecolor": "white", "alpha": 0.8,
                                                   "lw": 0})
    return _save(fig, path)


def plot_validation(traces: dict[str, dict[str, np.ndarray]], path: Path,
                    title: str | None = None, units: dict[str, str] | None = None,
                    with_load: bool = True) -> Path:
    """Each trace {t, r, y, u[, load]} on a common time axis (time since its validation
    start); with a load test, the load input in a third panel."""
    plt = _pyplot()
    if title is None:
        title = ("Closed-loop validation: setpoint step, then load disturbance" if with_load
                 else "Closed-loop validation: setpoint step")
    rows = 3 if with_load else 2
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(9, 2.6 * rows + 1))
    ax_y, ax_u = axes[0], axes[1]
    for k, (label, tr) in enumerate(traces.items()):
        t = np.asarray(tr["t"]) - tr["t"][0]
        if k == 0:
            ax_y.step(t, tr["r"], where="post", color="k", lw=0.8, ls="--", label="setpoint r")
            if with_load and "load" in tr:
                axes[2].step(t, tr["load"], where="post", color="k", lw=0.9,
                             label="load disturbance")
        ax_y.plot(t, tr["y"], lw=1.1, color=f"C{k}", label=f"y, {label}")
        ax_u.step(t, tr["u"], where="post", lw=1.0, color=f"C{k}", label=f"u, {label}")
    ax_y.set_ylabel(f"process value y{_unit(units, 'y')}")
    ax_y.legend(fontsize=8)
    ax_y.set_title(title)
    ax_u.set_ylabel(f"control signal u{_unit(units, 'u')}")
    ax_u.legend(fontsize=8)
    if with_load:
        axes[2].set_ylabel(f"load{_unit(units, 'load')}")
        axes[2].legend(fontsize=8)
    axes[-1].set_xlabel(f"time since validation start{_unit(units, 't')}")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return _save(fig, path)


__all__ = ["PHASE_COLOURS", "PHASE_LABELS", "MODEL_STYLES", "PHASE_FLOOR_DEG",
           "last_figures", "plot_experiment", "plot_bode", "plot_validation"]
