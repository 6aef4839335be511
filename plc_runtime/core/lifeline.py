"""Tie the runtime's multiprocessing children to its life: none outlives a SIGKILL.

A SIGKILLed runtime runs no clean-up, so the process pool of the job hand-off used to stay:
the forkserver, the pool worker (a child of the forkserver, not of the runtime) and
multiprocessing's resource tracker were still alive 30 s later.  Each of them now has a
lifeline to the runtime:

- the **forkserver** imports this module as a preload (``arm_forkserver``); on import it
  starts a daemon thread that polls the runtime's pid (``SOFTPLC_LIFELINE_PID``) every
  ``POLL_S`` and ends the forkserver with ``os._exit`` when the runtime is gone;
- a **pool worker** runs :func:`worker_init` as the pool's initializer: the same watch
  thread, and on Linux ``PR_SET_PDEATHSIG = SIGKILL`` when its parent is the forkserver,
  so it dies with the forkserver even while a job holds the GIL in C code;
- the **resource tracker** exits by itself once every process holding its pipe (the
  runtime, the forkserver, the workers) is gone.

So at most ``POLL_S`` plus the kernel's clean-up after a SIGKILL, no process of ours is
left (tests/test_process_hygiene.py checks 5 s).  The CAN children (bus server, I/O node,
recorder) are tied by ``plc_runtime.io.can.system`` with PR_SET_PDEATHSIG.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

ENV = "SOFTPLC_LIFELINE_PID"
POLL_S = 0.5
PR_SET_PDEATHSIG = 1
PRELOAD = "plc_runtime.core.lifeline"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else (cannot be ours, but exists)
        return True
    return True


def watch(pid: int, poll_s: float = POLL_S) -> threading.Thread:
    """A daemon thread that ends this process (``os._exit(1)``) once ``pid`` is gone."""

    def loop() -> None:
        while _alive(pid) and os.getppid() != 1:
            time.sleep(poll_s)
        os._exit(1)

    th = threading.Thread(target=loop, name="softplc-lifeline", daemon=True)
    th.start()
    return th


def _death_signal() -> None:
    """Linux: SIGKILL this process when its parent (thread) dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def worker_init(runtime_pid: int) -> None:
    """Initializer of a pool worker: die with the runtime (and with the forkserver)."""
    if os.getppid() != runtime_pid:  # forked by the forkserver: die with it, at once
        _death_signal()
    if not _alive(runtime_pid):
        os._exit(1)
    watch(runtime_pid)


def arm_forkserver(ctx: object) -> None:
    """Before a forkserver context starts its server: tell it whom to watch and make it
    import this module (the ``__main__`` preload multiprocessing uses stays first)."""
    os.environ[ENV] = str(os.getpid())
    set_preload = getattr(ctx, "set_forkserver_preload", None)
    if set_preload is not None:
        set_preload(["__main__", PRELOAD])


def _on_import() -> None:
    """In the forkserver (imported as a preload): watch the runtime named in the env."""
    value = os.environ.get(ENV, "")
    in_forkserver = "multiprocessing.forkserver" in sys.modules and sys.argv[:1] == ["-c"]
    if value.isdigit() and int(value) != os.getpid() and in_forkserver:
        watch(int(value))


_on_import()


__all__ = ["ENV", "POLL_S", "PR_SET_PDEATHSIG", "PRELOAD", "watch", "worker_init",
           "arm_forkserver"]
