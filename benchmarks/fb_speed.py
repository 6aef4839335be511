"""Per-call cost of the function blocks (the batch runs millions of scans).

    python benchmarks/fb_speed.py [--json OUT] [--only-loop-checks]

Prints the median over repeats of µs per call for the PID, standard blocks and the
autotuner sequencer in its relay phase; for the blocks that exist as Structured Text too
(function_blocks/st/sources, compiled), the compiled ST block's cost beside the Python
block's, and their ratio (target: ST <= 2x Python), measured in the same run.

Then the cost of the watchdog's loop checks (a deadline check on every loop back-edge):
each ST block compiled with and without them, timed alternately in the same run (target:
the checks cost <= 5 % of the ST blocks' call time), and a loop-bound block (a FOR loop
over 100 array elements per call) where the check runs 100 times per call.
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


LOOP_BLOCK = """
FUNCTION_BLOCK SumLoop
VAR_INPUT x : LREAL; END_VAR
VAR_OUTPUT s : LREAL; END_VAR
VAR a : ARRAY[0..99] OF LREAL; i : DINT; END_VAR
s := 0.0;
FOR i := 0 TO 99 DO
    a[i] := a[i] * 0.5 + x;
    s := s + a[i];
END_FOR
END_FUNCTION_BLOCK
"""


def loop_call(n: int, cls: type) -> None:
    f = cls()
    for k in range(n):
        f(0.01, x=0.001 * (k & 15))


def _checks_in(python: str, cls: str) -> int:
    """How many loop checks the generated code of class ``cls`` holds (0: the code is the
    same with and without checks, so their cost is nil by construction)."""
    text = python.split(f"\nclass {cls}(", 1)[1]
    text = text.split("\nclass ", 1)[0].split("\ndef ", 1)[0]
    scan = text.split("    def _scan(", 1)[1].split("\n    def ", 1)[0]  # the body, once
    return scan.count("_wc -= 1")


def loop_check_cost(benches: dict, reps: int = 9) -> dict[str, float]:
    """µs per call of each ST block with and without the loop checks, and the overhead."""
    from function_blocks.st.blocks import wrap_autotuner
    from function_blocks.st.cache import compile_source, library

    on, off = library(loop_checks=True), library(loop_checks=False)
    pairs = {"pid": "PID", "lowpass": "LowPass", "variance": "VarianceEstimator",
             "relay": "Relay", "chirp": "Chirp"}
    classes = {k: (on[v], off[v]) for k, v in pairs.items()}
    classes["autotuner"] = (wrap_autotuner(on["Autotuner"]), wrap_autotuner(off["Autotuner"]))
    lo_on = compile_source(LOOP_BLOCK, "sum_loop.st", loop_checks=True)["SumLoop"]
    lo_off = compile_source(LOOP_BLOCK, "sum_loop.st", loop_checks=False)["SumLoop"]
    rows: dict[str, float] = {}
    checks = {k: _checks_in(on.python, v) for k, v in {**pairs, "autotuner": "Autotuner"}.items()}
    checks["sum_loop_100"] = 1
    print(f"\n{'loop checks':12s} {'with':>10s} {'without':>10s} {'cost':>8s} {'checks':>7s}"
          "   (µs/call, median of alternating runs; checks: back-edges with a check in the "
          "block's code)")
    total_on = total_off = 0.0
    runs = [(name, benches[name][0], benches[name][1], c) for name, c in classes.items()]
    runs.append(("sum_loop_100", loop_call, 5000, (lo_on, lo_off)))
    for name, fn, n, (c_on, c_off) in runs:
        t_on, t_off = [], []
        for _ in range(reps):  # alternate, so load drifts hit both alike
            t_on.append(median_us(lambda k, f=fn, c=c_on: f(k, c), n=n, reps=1))
            t_off.append(median_us(lambda k, f=fn, c=c_off: f(k, c), n=n, reps=1))
        a, b = statistics.median(t_on), statistics.median(t_off)
        rows[f"{name}_with_us"], rows[f"{name}_without_us"] = a, b
        rows[f"{name}_cost"] = a / b - 1.0
        rows[f"{name}_checks_in_code"] = checks[name]
        if name != "sum_loop_100":
            total_on += a
            total_off += b
        print(f"{name:12s} {a:10.2f} {b:10.2f} {a / b - 1.0:+8.1%} {checks[name]:7d}")
    rows["st_blocks_cost"] = total_on / total_off - 1.0
    print(f"{'ST blocks':12s} {total_on:10.2f} {total_off:10.2f} "
          f"{rows['st_blocks_cost']:+8.1%}   (sum over the six; target <= +5 %)")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="the figures (loop checks under 'loop_checks')")
    ap.add_argument("--no-st", action="store_true", help="only the Python blocks")
    ap.add_argument("--only-loop-checks", action="store_true",
                    help="only the loop-check cost section")
    args = ap.parse_args()
    benches = {"pid": (pid_call, 20000), "lowpass": (lowpass_call, 20000),
               "variance": (variance_call, 20000), "relay": (relay_call, 20000),
               "chirp": (chirp_call, 20000), "autotuner": (autotuner_call, 5000)}
    if args.only_loop_checks:
        costs = loop_check_cost(benches)
        if args.json:
            args.json.write_text(json.dumps({"loop_checks": costs}, indent=2))
        return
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
    out: dict[str, object] = dict(rows)
    if not args.no_st:
        out["loop_checks"] = loop_check_cost(benches)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
