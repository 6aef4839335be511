"""Test support: the double-tank HMI configuration in real time, run in a thread.

Ports are free ones on 127.0.0.1, the PKI and the audit log in the test's tmp directory,
the session's settle and validation windows short so that the experiment starts soon.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import yaml

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import parse_config
from plc_runtime.core.program import Program, ScanContext
from plc_runtime.io.can.system import free_port

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "double_tank_hmi.yaml"
PASSWORD = "correct horse battery staple"
VIEWER_PASSWORD = "viewer-only password"


class ScanRecorder(Program):
    """After the session in the same task: the image's CV and the PID's K, Ti each scan."""

    name = "scan_recorder"

    def __init__(self, session: Any, cv: str) -> None:
        self.session, self.cv = session, cv
        self.rows: list[tuple[float, float, float, float]] = []

    def run(self, ctx: ScanContext) -> None:
        pid = self.session.pid
        self.rows.append((ctx.now, ctx.image[self.cv], pid.K, pid.Ti))


class HmiRun:
    """Build the runtime from configs/double_tank_hmi.yaml (adapted), run it in a thread."""

    def __init__(self, tmp: Path, *, speedup: float = 20.0, anonymous: Any = "read",
                 settle: float = 3.0, window: float = 3.0, web: bool = True,
                 opcua: bool = True, stale_s: float | None = None) -> None:
        data = yaml.safe_load(CONFIG.read_text())
        data["runtime"].update(speedup=speedup, out=str(tmp / "out"), duration=5000.0)
        hmi = next(d for d in data["io"] if d["type"] == "hmi")
        self.web_port, self.opcua_port = free_port(), free_port()
        hmi["web"] = {"port": self.web_port, "token": "auto"} if web else None
        hmi["opcua"] = ({"port": self.opcua_port, "anonymous": anonymous,
                         "pki": str(tmp / "pki")} if opcua else None)
        hmi["users"]["viewer"] = {"password_env": "SOFTPLC_HMI_VIEWER_PASSWORD",
                                  "role": "viewer"}
        hmi["audit_log"] = str(tmp / "audit.log")
        if stale_s is not None:
            hmi["stale_s"] = stale_s
        task = data["tasks"][0]
        # the test is about the HMI, not the watchdog: a loaded CI machine must not fault it
        task["watchdog"] = {"max_exec_s": 1.0}
        session_cfg = task["programs"][0]
        session_cfg["validation"].update(settle=settle, window=window)
        # the fixed-length noise phase (100 samples, 0.5 s of wall time at x20): the page's
        # phase sequence NOISE -> RELAY must be observable by a 0.1 s poll on a loaded
        # machine; the statistical stop (default noise_min) can end it after 30 samples
        session_cfg["autotune"]["noise_min"] = 0
        session_cfg["log"] = None
        # the worker shares a loaded CI machine with the real-time run: at x20 the default
        # 600 s of task time can be 30 s of wall time, less than one identification there
        session_cfg["identify_timeout"] = 6000.0
        self.config = parse_config(data, str(CONFIG))
        self.executor = build_executor(self.config)
        self.task = self.executor.tasks[0]
        self.session = self.task.programs[0]
        self.driver = next(d for d in self.task.drivers if d.name == "hmi")
        self.recorder = ScanRecorder(self.session, "pump")
        self.task.programs.append(self.recorder)
        self.audit_path = tmp / "audit.log"
        self.report: Any = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="runtime", daemon=True)

    def _run(self) -> None:
        try:
            self.report = self.executor.run()
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            self.error = exc

    def __enter__(self) -> HmiRun:
        self._thread.start()
        deadline = time.monotonic() + 60
        while not self.driver.urls:
            if self.error is not None:
                raise self.error
            if time.monotonic() > deadline or not self._thread.is_alive() and not self.report:
                raise RuntimeError("the runtime did not start its HMI")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.executor.request_stop("test finished")
        self._thread.join(60)

    @property
    def web_url(self) -> str:
        return self.driver.urls["web"]

    @property
    def opcua_url(self) -> str:
        return self.driver.urls["opcua"]

    def wait(self, predicate: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if self.error is not None:
                raise self.error
            if not self._thread.is_alive():
                raise AssertionError(f"the run ended while waiting for {what}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what} "
                                     f"(session at {self.session.plan[0]})")
            time.sleep(0.05)

    def audit(self) -> list[str]:
        return self.audit_path.read_text().splitlines() if self.audit_path.exists() else []
