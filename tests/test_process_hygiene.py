"""SIGKILL of the runtime leaves no process of ours: the
hand-off's forkserver, pool worker and resource tracker are gone within 5 s."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc, Linux")

RUNTIME = r"""
import sys, time
from plc_runtime.core.handoff import JobHandoff

h = JobHandoff()                    # the default: a forkserver process pool
h.warm_up()                         # forkserver, worker and resource tracker now run
t = h.submit(time.sleep, 60)        # and the worker is busy with a job
print("ready", flush=True)
time.sleep(120)
"""


def _session_members(sid: int) -> list[tuple[int, str]]:
    """(pid, command) of every live process in session ``sid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            found.append((int(entry.name), cmd[:120]))
    return found


def _wait_gone(sid: int, timeout: float) -> list[tuple[int, str]]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        left = _session_members(sid)
        if not left:
            return []
        time.sleep(0.1)
    return _session_members(sid)


def test_no_process_of_ours_survives_a_sigkill_of_the_runtime():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", RUNTIME], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    sid = proc.pid
    try:
        assert proc.stdout.readline().strip() == "ready"
        members = _session_members(sid)
        kinds = " ".join(cmd for _, cmd in members)
        assert "forkserver" in kinds and "resource_tracker" in kinds, members
        assert len(members) >= 4, members  # runtime, tracker, forkserver, worker
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        left = _wait_gone(sid, 5.0)
        assert left == [], f"still running 5 s after the SIGKILL: {left}"
    finally:
        for pid, _ in _session_members(sid):  # never leave anything behind
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_the_lifeline_is_inert_in_the_runtime_itself():
    """Importing the module in the runtime (or a CAN child inheriting the env) watches
    nothing: only the forkserver and pool workers are tied."""
    code = ("import os, threading; os.environ['SOFTPLC_LIFELINE_PID'] = '1'; "
            "import plc_runtime.core.lifeline; "
            "print(sorted(t.name for t in threading.enumerate()))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=60)
    assert out.stdout.strip() == "['MainThread']", out.stderr
