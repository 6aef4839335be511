"""Per-call cost of the function blocks (the batch runs millions of scans).

    python benchmarks/fb_speed.py [--json OUT]

Prints the median over repeats of µs per call for the PID, standard blocks and the
autotuner sequencer in its relay phase; for the blocks that exist as Structured Text too
(function_blocks/st/sources, compiled), the compiled ST block's cost beside the Python
block's, and their ratio (target: ST <= 2x Python), measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from function_blocks.pid import PID  # noqa: E402
from function_blocks.standard import CTU, R_TRIG, TON  # noqa: E402


def median_us(fn, n: int = 20000, reps: int = 7) -> float:
    out = []
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        fn(n)
        out.append((time.perf_counter_ns() - t0) / n / 1e3)
    return statistics.median(out)


def pid_call(n: int, cls: type = PID) -> None:
    c = cls(K=2.0, Ti=4.0, Td=1.0, u_min=-10.0, u_max=10.0, rate_limit=5.0)
    y = 0.0
    for _ in range(n):
        c(0.01, r=1.0, y=y)
        y += 0.001 * (c.u - y)


def lowpass_call(n: int, cls: type | None = None) -> None:
    from function_blocks.lowpass import LowPass

    f = (cls or LowPass)()
    for k in range(n):
        f(0.01, y=0.001 * (k & 15))


def variance_call(n: int, cls: type | None = None) -> None:
    from function_blocks.variance import VarianceEstimator

    f = (cls or VarianceEstimator)()
    for k in range(n):
        f(0.01, y=0.001 * (k & 15))


def relay_call(n: int, cls: type | None = None) -> None:
    from function_blocks.relay import Relay

    r = (cls or Relay)(hysteresis=0.05, ramp_time=0.5, n_switches=1000)
    y = 0.0
    for _ in range(n):
        r(0.01, y=y)
        y += 0.05 * (r.u - y)


def chirp_call(n: int, cls: type | None = None) -> None:
    from function_blocks.chirp import Chirp

    c = (cls or Chirp)()
    for k in range(n):
        c(0.01, t_period=1e6, reset=k == 0)


def ton_call(n: int) -> None:
    t = TON(PT=1.0)
    for _ in range(n):
        t(0.01, IN=True)


def rtrig_call(n: int) -> None:
    t = R_TRIG()
    for k in range(n):
        t(0.01, CLK=k & 1)


def ctu_call(n: int) -> None:
    t = CTU(PV=100)
    for k in range(n):
        t(0.01, CU=k & 1)


def autotuner_call(n: int, cls: type | None = None) -> None:
    from function_blocks.autotuner import Autotuner

    at = (cls or Autotuner)(design="Rel3Ch2", noise_samples=50)
    y = 0.0
    for k in range(n):
        at(0.01, start=k == 0, y=y, u0=0.0)
        y += 0.02 * (at.u - y)
        if at.done or at.aborted:
            at(0.01, start=False, y=y, u0=0.0)


def st_classes() -> dict[str, type]:
    """The compiled ST blocks (compiling the library once if not cached)."""
    from function_blocks.st.blocks import st_autotuner_class, st_block

    return {"pid": st_block("PID"), "lowpass": st_block("LowPass"),
            "variance": st_block("VarianceEstimator"), "relay": st_block("Relay"),
            "chirp": st_block("Chirp"), "autotuner": st_autotuner_class()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-st", action="store_true", help="only the Python blocks")
    args = ap.parse_args()
    benches = {"pid": (pid_call, 20000), "lowpass": (lowpass_call, 20000),
               "variance": (variance_call, 20000), "relay": (relay_call, 20000),
               "chirp": (chirp_call, 20000), "autotuner": (autotuner_call, 5000)}
    st = {} if args.no_st else st_classes()
    rows: dict[str, float] = {}
    print(f"{'block':12s} {'Python':>10s} {'ST':>10s} {'ST/Python':>10s}   (µs/call, median)")
    for name, (fn, n) in benches.items():
        py_us = median_us(fn, n=n)
        rows[f"{name}_us"] = py_us
        if name in st:
            st_us = median_us(lambda k, f=fn, c=st[name]: f(k, c), n=n)
            rows[f"{name}_st_us"] = st_us
            rows[f"{name}_st_ratio"] = st_us / py_us
            print(f"{name:12s} {py_us:10.2f} {st_us:10.2f} {st_us / py_us:9.2f}x")
        else:
            print(f"{name:12s} {py_us:10.2f}")
    for name, fn in (("ton", ton_call), ("r_trig", rtrig_call), ("ctu", ctu_call)):
        rows[f"{name}_us"] = median_us(fn)
        print(f"{name:12s} {rows[f'{name}_us']:10.2f} {'(ST calls these Python blocks)':>32s}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
