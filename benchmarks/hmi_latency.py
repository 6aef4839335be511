"""Scan latency with and without operators attached, in one real-time run.

    nice -n 10 python benchmarks/hmi_latency.py --interval 0.01 --phase 20 \
        --rounds 3 --json benchmarks/results/hmi_latency.json

The double-tank session of configs/double_tank_hmi.yaml runs on the wall clock at
``--interval`` (10 ms; speed-up 1) with its ``hmi`` driver (OPC UA + web server in their own
process).  A client process (started by this script; the runtime's process runs nothing
else) starts headless Chromium on about:blank, then alternates ``--rounds`` times: block A
(``--phase`` s, no client: the browser idle on about:blank, no OPC UA session) and block B
(the faceplate open in the browser, live SSE trend, and an asyncua client with
Basic256Sha256 Sign & Encrypt, user operator, subscribed to every variable of the loop at a
100 ms publishing interval).  Alternating blocks in one run spread the machine's other load
over both conditions.  Figures per condition (blocks pooled): the executor's start
latency (actual - scheduled start) p50/p99/max and the scan's execution time p99, plus
the HMI driver's own cost per scan (latch + housekeeping, timed in the scan).
Timestamps are CLOCK_MONOTONIC in both processes.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]

from plc_runtime.config.registry import build_executor  # noqa: E402
from plc_runtime.config.schema import parse_config  # noqa: E402
from plc_runtime.core.program import Program, ScanContext  # noqa: E402
from plc_runtime.io.can.system import free_port  # noqa: E402

PASSWORD = "benchmark password 123"
TOKEN = "benchmark-token-0123456789abcdef"


class StartTimes(Program):
    """Records the monotonic time of every scan (to split the run into phases)."""

    name = "start_times"

    def __init__(self, capacity: int) -> None:
        self.t = np.zeros(capacity)
        self.n = 0

    def run(self, ctx: ScanContext) -> None:
        if self.n < len(self.t):
            self.t[self.n] = time.monotonic()
            self.n += 1


def _timed(obj: Any, name: str, acc: list[int]) -> None:
    fn = getattr(obj, name)

    def wrapper(*a: Any) -> Any:
        t0 = time.perf_counter_ns()
        try:
            return fn(*a)
        finally:
            acc.append(time.perf_counter_ns() - t0)
    setattr(obj, name, wrapper)


def runtime(args: argparse.Namespace) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="hmi_bench_"))
    data = yaml.safe_load((ROOT / "configs" / "double_tank_hmi.yaml").read_text())
    total = args.rounds * (2 * args.phase + 4.0) + 30.0
    data["runtime"].update(speedup=1.0, duration=total, out=None,
                           rt_priority=args.rt_priority)
    web_port, ua_port = free_port(), free_port()
    hmi = next(d for d in data["io"] if d["type"] == "hmi")
    hmi.update(web={"port": web_port, "token": "env:SOFTPLC_HMI_TOKEN"},
               opcua={"port": ua_port, "anonymous": False, "pki": str(tmp / "pki")},
               audit_log=str(tmp / "audit.log"))
    task = data["tasks"][0]
    task["interval"] = args.interval
    task["watchdog"] = {"max_exec_s": 1.0}
    task["programs"][0]["log"] = None
    os.environ["SOFTPLC_HMI_PASSWORD"] = PASSWORD
    os.environ["SOFTPLC_HMI_TOKEN"] = TOKEN
    ex = build_executor(parse_config(data, "hmi_latency"))
    stamps = StartTimes(int(total / args.interval) + 1000)
    ex.tasks[0].programs.append(stamps)
    driver = next(d for d in ex.tasks[0].drivers if d.name == "hmi")
    cost: list[int] = []
    hk: list[int] = []
    _timed(driver, "latch_inputs", cost)
    _timed(driver, "housekeeping", hk)
    marks = tmp / "client.json"
    client = subprocess.Popen([sys.executable, __file__, "--client", "--phase", str(args.phase),
                               "--rounds", str(args.rounds),
                               "--client-nice", str(args.client_nice),
                               "--web", f"http://127.0.0.1:{web_port}/?token={TOKEN}",
                               "--opcua", f"opc.tcp://127.0.0.1:{ua_port}/softplc/",
                               "--pki", str(tmp / "client_pki"), "--marks", str(marks)])
    try:
        report = ex.run()
    finally:
        try:
            client.wait(30)
        except subprocess.TimeoutExpired:
            client.kill()
    m = json.loads(marks.read_text()) if marks.exists() else {}
    if "connected" not in m:
        raise SystemExit(f"the client process did not attach: {m.get('error', 'no marks')}")
    lat = ex._runs[0].diag.latencies_ns() / 1e6
    exe = np.frombuffer(ex._runs[0].diag._exe_buf, dtype=np.int64)[:len(lat)] / 1e6
    t = stamps.t[:stamps.n]
    n = min(len(t), len(lat))
    t, lat, exe = t[:n], lat[:n], exe[:n]
    out: dict[str, Any] = {"interval_s": args.interval, "phase_s": args.phase,
                           "client_nice": args.client_nice, "rt_priority": args.rt_priority,
                           "rt_priority_set": bool(getattr(ex.clock, "rt_priority_set", False)),
                           "rounds": args.rounds, "cycles": report.tasks[0]["cycles"],
                           "overruns": report.tasks[0]["overruns"],
                           "client": {k: v for k, v in m.items() if k != "blocks"},
                           "phases": {}, "blocks": []}
    hmi_cost = (np.array(cost[:n]) + np.array(hk[:n])) / 1e3
    pooled = {"A": np.zeros(n, bool), "B": np.zeros(n, bool)}
    for kind, a, b in m["blocks"]:
        sel = (t >= a) & (t < b)
        pooled[kind] |= sel
        out["blocks"].append({"kind": kind, "scans": int(sel.sum()),
                              "latency_p99_ms": float(np.percentile(lat[sel], 99))})
    names = {"A": "A_no_client", "B": "B_browser_and_opcua"}
    for kind, sel in pooled.items():
        out["phases"][names[kind]] = {
            "scans": int(sel.sum()),
            "latency_ms": {"p50": float(np.percentile(lat[sel], 50)),
                           "p99": float(np.percentile(lat[sel], 99)),
                           "max": float(lat[sel].max())},
            "exec_ms_p99": float(np.percentile(exe[sel], 99)),
            "hmi_driver_us": {"mean": float(hmi_cost[sel].mean()),
                              "p99": float(np.percentile(hmi_cost[sel], 99))}}
    out["hmi"] = driver.diagnostics()
    shutil.rmtree(tmp, ignore_errors=True)
    return out


# --- the client process ----------------------------------------------------------------------
def client(args: argparse.Namespace) -> None:
    marks: dict[str, Any] = {"client_nice": args.client_nice}
    os.nice(args.client_nice)  # Chromium and the asyncua client inherit it
    try:
        asyncio.run(_client(args, marks))
    except Exception as exc:  # reported by the runtime side
        marks["error"] = f"{type(exc).__name__}: {exc}"
    Path(args.marks).write_text(json.dumps(marks))


async def _client(args: argparse.Namespace, marks: dict[str, Any]) -> None:
    from asyncua import Client
    from asyncua.crypto.cert_gen import setup_self_signed_certificate
    from cryptography.x509.oid import ExtendedKeyUsageOID
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By

    pki = Path(args.pki)
    pki.mkdir(parents=True, exist_ok=True)
    key, cert = pki / "key.pem", pki / "cert.der"
    await setup_self_signed_certificate(key, cert, "urn:bench:client", "localhost",
                                        [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": "b"})
    # wait for the web server, then let the run settle
    host, port = args.web.split("//")[1].split("/")[0].split(":")
    while True:
        try:
            _, w = await asyncio.open_connection(host, int(port))
            w.close()
            break
        except OSError:
            await asyncio.sleep(0.2)
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or "chromium"
    profile = tempfile.mkdtemp(prefix="hmi_bench_chromium_")
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run",
              "--disable-dev-shm-usage", f"--user-data-dir={profile}"):
        opts.add_argument(a)
    drv = webdriver.Chrome(service=Service(shutil.which("chromedriver") or "chromedriver"),
                           options=opts)
    drv.get("about:blank")
    await asyncio.sleep(3.0)
    blocks: list[list[Any]] = []
    marks["blocks"] = blocks
    notifications, trend = 0, 0
    try:
        for _ in range(args.rounds):
            t_a = time.monotonic()
            await asyncio.sleep(args.phase)
            blocks.append(["A", t_a, time.monotonic()])
            ua_client = Client(args.opcua, timeout=10)
            ua_client.application_uri = "urn:bench:client"
            ua_client.set_user("operator")
            ua_client.set_password(PASSWORD)
            await ua_client.set_security_string(f"Basic256Sha256,SignAndEncrypt,{cert},{key}")
            drv.get(args.web)
            await ua_client.connect()
            idx = await ua_client.get_namespace_index("urn:softplc:hmi")
            loop = await ua_client.nodes.objects.get_child(
                [f"{idx}:SoftPLC", f"{idx}:Loops", f"{idx}:lower_tank"])
            nodes = [c for c in await loop.get_children()
                     if (await c.read_node_class()).name == "Variable"]
            counter = {"n": 0}

            class Handler:
                def datachange_notification(self, node: Any, val: Any, data: Any,
                                            counter: dict[str, int] = counter) -> None:
                    counter["n"] += 1

            sub = await ua_client.create_subscription(100, Handler())
            await sub.subscribe_data_change(nodes)
            await asyncio.sleep(2.0)  # the page's first load and the initial notifications
            t_b = time.monotonic()
            await asyncio.sleep(args.phase)
            blocks.append(["B", t_b, time.monotonic()])
            trend = int(drv.find_element(By.ID, "trend-count").text)
            notifications += counter["n"]
            marks["opcua_variables"] = len(nodes)
            await sub.delete()
            await ua_client.disconnect()
            drv.get("about:blank")
            await asyncio.sleep(1.0)
        marks["trend_samples_in_browser_last_block"] = trend
        marks["opcua_notifications"] = notifications
        marks["connected"] = True
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--interval", type=float, default=0.01, help="task interval, s")
    ap.add_argument("--phase", type=float, default=20.0, help="length of each phase, s")
    ap.add_argument("--rounds", type=int, default=3, help="A/B rounds (alternating)")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="run the scan thread in SCHED_FIFO at this priority (runtime.rt_priority)")
    ap.add_argument("--client-nice", type=int, default=0,
                    help="niceness of the clients (browser, OPC UA client) above the runtime's")
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--client", action="store_true", help=argparse.SUPPRESS)
    for a in ("--web", "--opcua", "--pki", "--marks"):
        ap.add_argument(a, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client:
        client(args)
        return
    out = runtime(args)
    print(f"scan latency at {args.interval * 1e3:g} ms, one run, {args.rounds} rounds of "
          f"A/B blocks of {args.phase:g} s ({out['cycles']} scans, {out['overruns']} overruns)")
    print(f"{'phase':24} {'scans':>6} {'lat p50':>9} {'lat p99':>9} {'lat max':>9} "
          f"{'exec p99':>9} {'hmi mean':>9} {'hmi p99':>9}")
    for name, p in out["phases"].items():
        lat = p["latency_ms"]
        print(f"{name:24} {p['scans']:6d} {lat['p50']:7.3f}ms {lat['p99']:7.3f}ms "
              f"{lat['max']:7.3f}ms {p['exec_ms_p99']:7.3f}ms "
              f"{p['hmi_driver_us']['mean']:7.1f}us {p['hmi_driver_us']['p99']:7.1f}us")
    b, a = out["phases"]["B_browser_and_opcua"], out["phases"]["A_no_client"]
    print(f"p99 ratio B/A: {b['latency_ms']['p99'] / a['latency_ms']['p99']:.2f}; "
          f"OPC UA notifications {out['client'].get('opcua_notifications')} on "
          f"{out['client'].get('opcua_variables')} variables, browser trend "
          f"{out['client'].get('trend_samples_in_browser_last_block')} samples; per block p99 "
          + " ".join(f"{b['kind']}:{b['latency_p99_ms']:.2f}" for b in out["blocks"]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
