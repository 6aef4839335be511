"""A scripted relay (+ chirp) experiment on an LTI process, for tests and benchmarks.

This is the identification package's own stand-in for the sequencer
(``function_blocks.autotuner.Autotuner``) driving ``plant_sim``: it follows the paper's
design (noise phase at u0, asymmetric relay with hysteresis around y0 for a number of
switches, then a chirp from 0 Hz to 1/(4 T_period) lasting x T_period) but it is *not* the
product's sequencer (no exponential start, no variance estimator).  The process is simulated
independently of the identification code: ``scipy.signal.cont2discrete`` (ZOH) on a
sub-step h/m with the delay a whole number of sub-steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.signal import cont2discrete, tf2ss


class _Process:
    def __init__(self, num, den, delay: float, h: float, substeps: int):
        self.m = substeps
        dt = h / substeps
        self.nd = int(round(delay / dt))
        if abs(self.nd * dt - delay) > 1e-9 * max(1.0, delay):
            raise ValueError("delay must be a whole number of sub-steps h/m")
        A, B, C, D = tf2ss(num, den)
        self.Ad, self.Bd, self.C, self.D, _ = cont2discrete((A, B, C, D), dt, method="zoh")
        self.x = np.zeros(A.shape[0])
        self.buf = [0.0] * self.nd

    def reset(self, u0: float) -> None:
        n = self.x.size
        try:
            self.x = np.linalg.solve(np.eye(n) - self.Ad, self.Bd[:, 0] * u0)
        except np.linalg.LinAlgError:
            self.x = np.zeros(n)
        self.buf = [u0] * self.nd

    def output(self) -> float:
        return float(self.C[0] @ self.x)

    def step(self, u: float) -> float:
        for _ in range(self.m):
            self.buf.append(u)
            ud = self.buf.pop(0)
            self.x = self.Ad @ self.x + self.Bd[:, 0] * ud
        return self.output()


def relay_experiment(num, den, delay: float, h: float, design: str = "Rel2Ch2",
                     low: float = -2.0, high: float = 1.0, u0: float = 0.0,
                     noise_sigma: float = 0.0, hysteresis: float | None = None,
                     noise_time: float | None = None, seed: int = 0,
                     substeps: int = 1, max_time: float = 1e5) -> dict[str, Any]:
    """Run the scripted experiment; returns the sequencer-shaped dict (t,u,y,phase,meta).

    ``design`` "RelNChX": N relay switches, chirp of X T_period (X may be 0).
    Relay levels are u0 + low / u0 + high; the hysteresis defaults to 3 sigma (at least
    1e-3 for noise-free runs).
    """
    up = design.upper()
    switches = int(up.split("REL")[1].split("CH")[0])
    chirp_len = float(up.split("CH")[1]) if "CH" in up else 0.0
    rng = np.random.default_rng(seed)
    proc = _Process(num, den, delay, h, substeps)
    proc.reset(u0)
    y0 = proc.output()
    hyst = hysteresis if hysteresis is not None else max(3.0 * noise_sigma, 1e-3)
    t_noise = noise_time if noise_time is not None else 20 * h
    ts, us, ys, ph, yfs = [], [], [], [], []
    k = 0
    y = y0 + noise_sigma * rng.standard_normal()
    c = (1.0 - 0.01) / (1.0 + 0.01)  # the paper's low-pass (x = 0.01) for the switching
    yf = y0

    def record(u: float, phase: str) -> None:
        nonlocal y, k, yf
        yf = c * yf + (1.0 - c) * y
        yfs.append(yf)
        ts.append(k * h)
        us.append(u)
        ys.append(y)
        ph.append(phase)
        y = proc.step(u) + noise_sigma * rng.standard_normal()
        k += 1

    while k * h < t_noise:
        record(u0, "NOISE")
    u = u0 + high
    sw_times: list[float] = [k * h]
    nsw = 0
    while k * h < max_time:
        if u > u0 and yf > y0 + hyst:
            u, nsw = u0 + low, nsw + 1
            sw_times.append(k * h)
        elif u < u0 and yf < y0 - hyst:
            u, nsw = u0 + high, nsw + 1
            sw_times.append(k * h)
        if nsw > switches:
            break
        record(u, "RELAY")
    t_period = float(np.max(np.diff(sw_times)))
    if chirp_len > 0:
        t_ch = chirp_len * t_period
        f_max = 1.0 / (4.0 * t_period)
        t_start = k * h
        while k * h < t_start + t_ch:
            tc = k * h - t_start
            record(u0 + high * np.sin(np.pi * f_max * tc * tc / t_ch), "CHIRP")
    meta = {"h": h, "y0": y0, "u0": u0, "noise_sigma": noise_sigma, "hysteresis": hyst,
            "relay_high": u0 + high, "relay_low": u0 + low,
            "switch_times": sw_times[1:switches + 1], "t_period": t_period, "design": design,
            "generator": "identification.synthetic (scripted relay, not the FB sequencer)"}
    return {"t": ts, "u": us, "y": ys, "yf": yfs, "phase": ph, "meta": meta}


__all__ = ["relay_experiment"]
