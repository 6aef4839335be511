"""Figures of an autotune run, like the paper's Figures 5-12.

Everything here works on plain arrays and result dicts, after the scan loop has
stopped (plotting never runs inside a scan). matplotlib uses the Agg backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from identification.models import freqresp  # exact P(jw), delay included (no Pade)

PHASE_COLOURS = {"NOISE": "#dddddd", "RELAY": "#d6e9ff", "CHIRP": "#ffe8c2"}
MODEL_STYLES = {"fotd": "C1", "sotd": "C2", "soztd": "C3"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade_phases(ax, t: np.ndarray, phases: list[str]) -> None:
    start = 0
    for k in range(1, len(phases) + 1):
        if k == len(phases) or phases[k] != phases[start]:
            colour = PHASE_COLOURS.get(phases[start])
            if colour:
                ax.axvspan(t[start], t[min(k, len(t) - 1)], color=colour, lw=0, zorder=0)
            start = k


def plot_experiment(experiment: dict[str, Any], path: Path, fits: dict | None = None,
                    title: str = "Autotuner experiment") -> Path:
    """The experiment: y, filtered y, hysteresis band, u, phases shaded; model fits if given."""
    plt = _pyplot()
    t = np.asarray(experiment["t"], dtype=float)
    y = np.asarray(experiment["y"], dtype=float)
    u = np.asarray(experiment["u"], dtype=float)
    meta = experiment.get("meta", {})
    fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    phases = list(experiment.get("phase", []))
    if phases:
        _shade_phases(ax_y, t, phases)
        _shade_phases(ax_u, t, phases)
    ax_y.plot(t, y, lw=0.8, color="0.3", label="y (measured)")
    if "yf" in experiment:
        ax_y.plot(t, experiment["yf"], lw=1.0, color="C0", label="filtered y")
    y0, hyst = meta.get("y0"), meta.get("hysteresis")
    if y0 is not None and hyst is not None and np.isfinite(hyst):
        ax_y.axhline(y0 + hyst, color="C3", ls="--", lw=0.8, label="HystHigh")
        ax_y.axhline(y0 - hyst, color="C3", ls=":", lw=0.8, label="HystLow")
    for name, yhat in (fits or {}).items():
        ax_y.plot(t[: len(yhat)], yhat, lw=1.0, color=MODEL_STYLES.get(name), label=name.upper())
    for ts in meta.get("switch_times", []):
        ax_y.axvline(ts, color="0.6", lw=0.5)
    t_end = meta.get("t_end_crossing")
    if isinstance(t_end, (int, float)) and np.isfinite(t_end):  # where switch N+1 would be
        ax_y.axvline(t_end, color="0.6", lw=0.5, ls="--")
    ax_y.set_ylabel("process value")
    ax_y.legend(loc="best", fontsize=8)
    ax_y.set_title(title)
    ax_u.step(t, u, where="post", color="C4", lw=1.0, label="u")
    ax_u.set_ylabel("control signal")
    ax_u.set_xlabel("time since experiment start (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_bode(models: dict[str, dict], path: Path, true_model=None, w: np.ndarray | None = None,
              title: str = "Bode diagram of the identified models") -> Path:
    """Bode magnitude and phase of each model (num, den, delay) and of the true process."""
    plt = _pyplot()
    curves = {name: (m["num"], m["den"], m["delay"]) for name, m in models.items()}
    if true_model is not None:
        curves = {"true": tuple(true_model), **curves}
    if w is None:
        w = np.logspace(-4, 2, 600)
        wc = _crossover_band(curves)
        if wc is not None:
            w = np.logspace(np.log10(wc) - 2.5, np.log10(wc) + 1.5, 600)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for name, (num, den, delay) in curves.items():
        g = freqresp(num, den, delay, w)
        style = {"color": "k", "lw": 2.0, "ls": "--"} if name == "true" else {
            "color": MODEL_STYLES.get(name), "lw": 1.2}
        ax_m.loglog(w, np.abs(g), label=name.upper() if name != "true" else "true", **style)
        ax_p.semilogx(w, np.degrees(np.unwrap(np.angle(g))), **style)
    ax_m.set_ylabel("|P(jω)|")
    ax_m.legend(fontsize=8)
    ax_m.set_title(title)
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (rad/s)")
    ax_p.set_ylim(bottom=max(ax_p.get_ylim()[0], -720))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _crossover_band(curves: dict) -> float | None:
    """A frequency near the -180 degree crossing of the first curve (centres the plot)."""
    num, den, delay = next(iter(curves.values()))
    w = np.logspace(-6, 3, 4000)
    phase = np.unwrap(np.angle(freqresp(num, den, delay, w)))
    below = np.nonzero(phase <= -np.pi)[0]
    return float(w[below[0]]) if below.size else None


def plot_validation(traces: dict[str, dict[str, np.ndarray]], path: Path,
                    title: str = "Closed-loop validation: setpoint step and load disturbance"
                    ) -> Path:
    """Each trace {t, r, y, u} on a common time axis (time since its validation start)."""
    plt = _pyplot()
    fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for k, (label, tr) in enumerate(traces.items()):
        t = np.asarray(tr["t"]) - tr["t"][0]
        if k == 0:
            ax_y.plot(t, tr["r"], color="k", lw=0.8, ls="--", label="setpoint")
        ax_y.plot(t, tr["y"], lw=1.1, color=f"C{k}", label=label)
        ax_u.step(t, tr["u"], where="post", lw=1.0, color=f"C{k}", label=label)
    ax_y.set_ylabel("process value")
    ax_y.legend(fontsize=8)
    ax_y.set_title(title)
    ax_u.set_ylabel("control signal")
    ax_u.set_xlabel("time since validation start (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
