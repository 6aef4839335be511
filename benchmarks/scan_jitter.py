"""Scan-timing benchmark: the executor on the real-time clock against a naive sleep loop.

    python benchmarks/scan_jitter.py --interval 0.01 --cycles 10000 --json out/jitter.json

One task with a representative program - a PID on a simulated first-order plant (the
``sim_plant`` driver, stepped by wall time) plus a TON, an R_TRIG and a CTU - runs
``--cycles`` scans in real time.  In the same run, the same program runs in a naive loop
``work(); time.sleep(interval)`` (the baseline), and the same task runs in simulated time
(``sim_scans_per_s``), as does a task with one trivial program (``sim_trivial_*``, the
≥ 100,000 scans/s target).  ``--log-frames`` runs the real-time task a second time
with experiment logging on: every scan enqueues one experiment sample (three CAN frames
of configs/softplc.dbc) to the product's recorder (``plc_runtime.io.can.recorder``, a
child process writing a BLF file with python-can's logger), and reports the same figures
prefixed ``log_`` - logging must not raise the scan latency.

Definitions (seconds): start latency = actual start − scheduled start t₀ + k·T (for the
baseline, the ideal grid it should have kept); drift = (t_last − t_first) − (N − 1)·T of
the actual start times; overruns = the executor's count (a scan that lost its slot), for
the baseline the number of periods ≥ 2T.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from function_blocks.pid import PID  # noqa: E402
from function_blocks.standard import CTU, R_TRIG, TON  # noqa: E402
from plant_sim.factory import make_plant  # noqa: E402
from plc_runtime.core.clock import RealTimeClock, SimClock  # noqa: E402
from plc_runtime.core.executor import Executor, RuntimeScanContext  # noqa: E402
from plc_runtime.core.image import ImageVar, ProcessImage  # noqa: E402
from plc_runtime.core.program import Program  # noqa: E402
from plc_runtime.core.task import Task  # noqa: E402
from plc_runtime.io.sim_plant import SimPlantDriver  # noqa: E402


class Representative(Program):
    """PID loop + a few standard blocks: what a small control task does each scan."""

    name = "representative"

    def __init__(self, recorder: object = None) -> None:
        self.pid = PID(K=0.6, Ti=7.0, u_min=-5.0, u_max=5.0)
        self.ton = TON(PT=1.0)
        self.trig = R_TRIG()
        self.ctu = CTU(PV=1_000_000)
        self.recorder = recorder

    def run(self, ctx) -> None:
        image = ctx.image
        dt = ctx.dt
        y = image["y"]
        u = self.pid(dt, r=image["sp"], y=y).u
        image["u"] = u
        self.ton(dt, IN=y > 0.5)
        self.trig(dt, CLK=self.ton.Q)
        self.ctu(dt, CU=self.trig.Q)
        image["alarm"] = self.ton.Q
        image["count"] = self.ctu.CV
        if self.recorder is not None:  # enqueue only; the recorder's process writes
            self.recorder.sample(ctx.cycle, y, u, y, "RELAY")


class Trivial(Program):
    name = "trivial"

    def run(self, ctx) -> None:
        ctx.image["count"] = ctx.cycle


def make_image() -> ProcessImage:
    return ProcessImage([ImageVar("y", "REAL", 0.0, "input"),
                         ImageVar("sp", "REAL", 1.0, "memory"),
                         ImageVar("u", "REAL", 0.0, "output", safe=0.0),
                         ImageVar("alarm", "BOOL", False, "output", safe=False),
                         ImageVar("count", "INT", 0, "memory")])


def make_task(interval: float, recorder: object = None, trivial: bool = False) -> Task:
    if trivial:
        return Task("trivial", interval, [Trivial()])
    plant = make_plant({"type": "tf", "num": [2.0], "den": [10.0, 1.0], "delay": 2.0},
                       interval, seed=0)
    driver = SimPlantDriver(plant, {"y": "y"}, "u")
    return Task("main", interval, [Representative(recorder)], drivers=[driver])


def stats(lat_ns: np.ndarray) -> dict[str, float]:
    # (t_last - t_first) - (scheduled_last - scheduled_first) = lat_last - lat_first
    drift = (int(lat_ns[-1]) - int(lat_ns[0])) * 1e-9
    return {"latency_p50_s": float(np.percentile(lat_ns, 50)) * 1e-9,
            "latency_p99_s": float(np.percentile(lat_ns, 99)) * 1e-9,
            "latency_max_s": float(lat_ns.max()) * 1e-9,
            "drift_s": drift}


def run_realtime(interval: float, cycles: int, recorder: object,
                 rt_priority: int | None) -> dict[str, float]:
    task = make_task(interval, recorder)
    clock = RealTimeClock(rt_priority=rt_priority)
    ex = Executor(make_image(), [task], clock, max_scans=cycles,
                  diagnostics_capacity=max(cycles, 1024))
    report = ex.run()
    diag = ex._runs[0].diag
    out = stats(diag.latencies_ns())
    t = report.tasks[0]
    out.update(overruns=t["overruns"], skipped_slots=t["skipped_slots"],
               exec_p50_s=t["exec_s"]["p50"], exec_p99_s=t["exec_s"]["p99"],
               timer_slack_lowered=clock.timer_slack_lowered,
               rt_priority_set=clock.rt_priority_set)
    return out


def run_baseline(interval: float, cycles: int) -> dict[str, float]:
    """``work(); time.sleep(interval)`` with the same program and driver."""
    task = make_task(interval)
    image = make_image()
    prog, driver = task.programs[0], task.drivers[0]
    ctx = RuntimeScanContext(image=image, dt=interval, now=0.0, cycle=0, task="baseline")
    starts = np.zeros(cycles, dtype=np.int64)
    driver.open()
    mono = time.monotonic_ns
    t0 = mono()
    last = t0
    for k in range(cycles):
        now_ns = mono()
        starts[k] = now_ns - t0
        ctx.dt = (now_ns - last) / 1e9 if k else interval
        ctx.now = (now_ns - t0) / 1e9
        ctx.cycle = k
        last = now_ns
        driver.latch_inputs(image, ctx.now, ctx.dt)
        prog.run(ctx)
        driver.publish_outputs(image, ctx.now)
        time.sleep(interval)
    driver.close()
    interval_ns = round(interval * 1e9)
    lat = starts - np.arange(cycles, dtype=np.int64) * interval_ns
    out = stats(lat)
    periods = np.diff(starts)
    out["overruns"] = int(np.count_nonzero(periods >= 2 * interval_ns))
    out["period_jitter_p99_s"] = float(np.percentile(np.abs(periods - interval_ns), 99)) * 1e-9
    return out


def sim_rate(interval: float, scans: int, trivial: bool) -> float:
    task = make_task(interval, None, trivial)
    ex = Executor(make_image(), [task], SimClock(), max_scans=scans, safe_on_stop=False)
    t0 = time.perf_counter()
    ex.run()
    return scans / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--interval", type=float, default=0.01, help="scan interval (s)")
    ap.add_argument("--cycles", type=int, default=1000, help="real-time scans to measure")
    ap.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    ap.add_argument("--log-frames", action="store_true",
                    help="also run with experiment logging (CAN frames to BLF) and compare")
    ap.add_argument("--sim-scans", type=int, default=200_000,
                    help="scans for the simulated-time rates")
    ap.add_argument("--no-baseline", action="store_true", help="skip the naive loop")
    ap.add_argument("--rt-priority", type=int, metavar="N",
                    help="run the executor's scan thread SCHED_FIFO at priority N "
                         "(needs the privilege; default: normal priority)")
    a = ap.parse_args(argv)
    if not a.interval > 0 or a.cycles < 2:
        ap.error("need --interval > 0 and --cycles >= 2")

    sim_rep = max(a.sim_scans // 4, 1000)
    res: dict[str, object] = {"interval_s": a.interval, "cycles": a.cycles}
    res["sim_scans_per_s"] = sim_rate(a.interval, sim_rep, trivial=False)
    triv = sim_rate(a.interval, a.sim_scans, trivial=True)
    res["sim_trivial_scans_per_s"] = triv
    res["sim_trivial_us_per_scan"] = 1e6 / triv
    rt = run_realtime(a.interval, a.cycles, None, a.rt_priority)
    res["rt_priority"] = a.rt_priority
    res.update({k: v for k, v in rt.items()})
    if a.log_frames:
        import tempfile

        from plc_runtime.io.can.recorder import make_recorder

        with tempfile.TemporaryDirectory() as tmp:
            rec = make_recorder(Path(tmp) / "jitter.blf").start()
            try:
                logged = run_realtime(a.interval, a.cycles, rec, a.rt_priority)
            finally:
                rec.stop()
            res["log_frames_written"] = rec.diagnostics()
        res.update({f"log_{k}": v for k, v in logged.items()})
    if not a.no_baseline:
        base = run_baseline(a.interval, a.cycles)
        res.update({f"baseline_{k}": v for k, v in base.items()})
    res["load_average_1min"] = os.getloadavg()[0]

    def f(v: object, scale: float = 1e3) -> str:
        return "-" if v is None else f"{v * scale:10.4f}" if isinstance(v, float) else f"{v:>10}"

    print(f"scan jitter: interval {a.interval * 1e3:g} ms, {a.cycles} cycles, "
          f"timer slack lowered: {rt['timer_slack_lowered']}, "
          f"SCHED_FIFO: {rt['rt_priority_set']}, "
          f"load avg {res['load_average_1min']:.2f}")
    print(f"{'':<22}{'executor':>12}{'with logging':>14}{'naive sleep':>14}")
    for key, label in (("latency_p50_s", "latency p50 (ms)"), ("latency_p99_s",
                       "latency p99 (ms)"), ("latency_max_s", "latency max (ms)"),
                       ("drift_s", "drift (ms)"), ("overruns", "overruns"),
                       ("exec_p50_s", "execution p50 (ms)")):
        scale = 1.0 if key == "overruns" else 1e3
        print(f"{label:<22}{f(res[key], scale):>12}{f(res.get('log_' + key), scale):>14}"
              f"{f(res.get('baseline_' + key), scale):>14}")
    print(f"sim: representative task {res['sim_scans_per_s']:,.0f} scans/s, trivial task "
          f"{triv:,.0f} scans/s ({res['sim_trivial_us_per_scan']:.2f} us/scan)")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
