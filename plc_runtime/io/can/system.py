"""Multi-process CAN set-up on one machine: python-can-remote server + I/O node processes.

``run_can_system(node_config, out_dir)`` starts (or, given ``server_url``, connects to) a
python-can-remote server bound to 127.0.0.1 on a free port serving a virtual channel, then
``python -m plc_runtime.io.can.node`` with the node configuration and the server's URL, and
returns a ``CanSystem`` with ``bus_config`` (what the runtime's CanIO and recorder use:
``{interface: remote, channel: ws://127.0.0.1:PORT/}``) and ``stop()``.  Every process it
started is stopped in ``stop()`` (terminate, then kill after ``timeout``); ``stop`` is also
registered with atexit and, when called from the main thread, on SIGTERM/SIGINT; on Linux
the children started from the main thread also get SIGTERM if this process dies without
stopping them (SIGKILL).  Output of each process goes to ``out_dir/<name>.log``.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[3]  # the directory holding plc_runtime/


def have_remote() -> bool:
    """True if python-can-remote is importable (tests skip without it)."""
    try:
        import can_remote  # noqa: F401
    except ImportError:
        return False
    return True


def free_port(host: str = "127.0.0.1") -> int:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def wait_port(host: str, port: int, timeout: float, proc: subprocess.Popen | None = None) -> None:
    """Wait until something accepts TCP connections on host:port (RuntimeError on timeout)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"process exited with {proc.returncode} before listening on "
                               f"{host}:{port}")
        with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as sock:
            sock.settimeout(0.2)
            if sock.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"nothing listening on {host}:{port} after {timeout} s")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


# Run a child under PR_SET_PDEATHSIG = SIGTERM (then exec the real command): if the process
# that started it dies, even by SIGKILL, the child is terminated instead of left running.
_GUARD = ("import ctypes, os, signal, sys; "
          "ctypes.CDLL(None).prctl(1, int(signal.SIGTERM)); "
          "os.getppid() == int(sys.argv[1]) or sys.exit(0); "
          "os.execv(sys.executable, [sys.executable, *sys.argv[2:]])")


def _command(args: list[str]) -> list[str]:
    """``python ARGS``, tied to our lifetime on Linux when started from the main thread (the
    death signal follows the starting thread, so another thread's children are not tied)."""
    if sys.platform.startswith("linux") and _in_main_thread():
        return [sys.executable, "-c", _GUARD, str(os.getpid()), *args]
    return [sys.executable, *args]


def start_remote_server(channel: str = "softplc", port: int | None = None,
                        host: str = "127.0.0.1", log_path: str | Path | None = None,
                        timeout: float = 10.0) -> tuple[subprocess.Popen, str]:
    """Start ``python -m can_remote -i virtual -c CHANNEL -H 127.0.0.1 -p PORT``.

    Returns the process and the client URL ``ws://127.0.0.1:PORT/`` once it listens.
    """
    port = port or free_port(host)
    out = open(log_path, "ab") if log_path else subprocess.DEVNULL   # noqa: SIM115
    try:
        proc = subprocess.Popen(_command(["-m", "can_remote", "-i", "virtual", "-c",
                                          channel, "-H", host, "-p", str(port)]), stdout=out,
                                stderr=subprocess.STDOUT, env=_env())
    finally:
        if not isinstance(out, int):  # our log file, not DEVNULL
            out.close()
    try:
        wait_port(host, port, timeout, proc)
    except RuntimeError:
        stop_process(proc)
        raise
    return proc, f"ws://{host}:{port}/"


def start_io_node(config_path: str | Path, bus_url: str, log_path: str | Path | None = None,
                  extra_args: list[str] | None = None) -> subprocess.Popen:
    """Start ``python -m plc_runtime.io.can.node CONFIG --interface remote --channel URL``."""
    out = open(log_path, "ab") if log_path else subprocess.DEVNULL   # noqa: SIM115
    try:
        return subprocess.Popen(_command(["-m", "plc_runtime.io.can.node", str(config_path),
                                          "--interface", "remote", "--channel", bus_url,
                                          *(extra_args or [])]), stdout=out,
                                stderr=subprocess.STDOUT,
                                env=_env(), cwd=str(ROOT))
    finally:
        if not isinstance(out, int):  # our log file, not DEVNULL
            out.close()


def stop_process(proc: subprocess.Popen, timeout: float = 3.0) -> int | None:
    """Terminate, wait ``timeout``, then kill; returns the exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)
    return proc.returncode


@dataclass
class CanSystem:
    """Handles of the processes started by ``run_can_system``."""

    url: str
    server: subprocess.Popen | None = None
    nodes: list[subprocess.Popen] = field(default_factory=list)
    out_dir: Path | None = None
    _stopped: bool = False
    _old_handlers: dict[int, Any] = field(default_factory=dict)

    @property
    def bus_config(self) -> dict[str, Any]:
        return {"interface": "remote", "channel": self.url}

    @property
    def processes(self) -> list[subprocess.Popen]:
        return [*self.nodes, *([self.server] if self.server else [])]

    def alive(self) -> list[int]:
        return [p.pid for p in self.processes if p.poll() is None]

    def stop(self, timeout: float = 3.0) -> dict[str, int | None]:
        """Stop the nodes, then the server; returns their exit codes by pid."""
        codes: dict[str, int | None] = {}
        for proc in self.processes:   # nodes first: they shut their bus down cleanly
            codes[str(proc.pid)] = stop_process(proc, timeout)
        if not self._stopped:
            self._stopped = True
            for sig, handler in self._old_handlers.items():
                with contextlib.suppress(ValueError):
                    signal.signal(sig, handler)
            with contextlib.suppress(Exception):
                atexit.unregister(self.stop)
        return codes

    def __enter__(self) -> CanSystem:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def run_can_system(config_path: str | Path, out_dir: str | Path, *, server_url: str | None = None,
                   channel: str = "softplc", node_args: list[str] | None = None,
                   ready_timeout: float = 30.0, install_signal_handlers: bool = True) -> CanSystem:
    """Start (or connect to) the bus server and the I/O node for ``config_path``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    system = CanSystem(url=server_url or "", out_dir=out)
    try:
        if server_url is None:
            system.server, system.url = start_remote_server(
                channel, log_path=out / "can_server.log", timeout=ready_timeout)
        log = out / "io_node.log"
        offset = log.stat().st_size if log.exists() else 0   # the log is appended to
        node = start_io_node(config_path, system.url, log, node_args)
        system.nodes.append(node)
        _wait_node(node, log, ready_timeout, offset)
    except BaseException:
        system.stop()
        raise
    atexit.register(system.stop)
    if install_signal_handlers and _in_main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            old = signal.getsignal(sig)
            system._old_handlers[sig] = old

            def handler(signum: int, frame: Any, old: Any = old) -> None:
                system.stop()
                if callable(old):
                    old(signum, frame)
                elif signum == signal.SIGINT:
                    raise KeyboardInterrupt
                else:
                    raise SystemExit(128 + signum)

            signal.signal(sig, handler)
    return system


def _wait_node(node: subprocess.Popen, log: Path, timeout: float, offset: int = 0) -> None:
    """Wait for the node's 'running' line (it prints it once its bus is open), looking only
    at what was written after byte ``offset`` (the log of an earlier run is appended to)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if node.poll() is not None:
            raise RuntimeError(f"io-node exited with {node.returncode}: "
                               f"{log.read_bytes()[offset:][-2000:].decode(errors='replace')}")
        if log.exists() and b"io-node: running" in log.read_bytes()[offset:]:
            return
        time.sleep(0.05)
    raise RuntimeError(f"io-node not running after {timeout} s (see {log})")


def _in_main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


__all__ = ["ROOT", "have_remote", "free_port", "wait_port", "start_remote_server",
           "start_io_node", "stop_process", "CanSystem", "run_can_system"]
