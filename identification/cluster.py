"""A Dask cluster as a ``concurrent.futures.Executor``, for the identification of many logs.

``dask_executor(address, jobs)`` is a context manager: ``None`` gives ``None`` (the caller
uses its local process pool); ``"local"`` starts a ``LocalCluster`` of ``jobs``
single-threaded worker processes on 127.0.0.1 (closed afterwards); anything else is a
scheduler address (``tcp://10.0.0.5:8786``) the client connects to (``timeout``, 10 s). Dask
is imported only here, and only when asked for, so ``softplc replay`` starts light.

On a real cluster: ``dask scheduler`` on one machine, ``dask worker tcp://HOST:8786`` on
the others, each with this package installed (``pip install 'softplc-autotuner[dask]'``).
The workers need not see the client's files: ``softplc replay`` ships each log's bytes.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from concurrent.futures import Executor

__all__ = ["DaskUnavailable", "dask_executor"]


class DaskUnavailable(RuntimeError):
    """--dask was asked for but cannot be used (not installed, scheduler unreachable)."""


@contextlib.contextmanager
def dask_executor(address: str | None, jobs: int | None = None,
                  timeout: float = 10.0) -> Iterator[Executor | None]:
    """The cluster's executor (``Client.get_executor()``) while the block runs (see module);
    ``timeout``: s to reach a scheduler."""
    if not address:
        yield None
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise DaskUnavailable("dask.distributed is not installed "
                              "(pip install 'softplc-autotuner[dask]')") from None
    cluster = None
    quiet = logging.getLogger("distributed")  # its INFO lines (scheduler, nanny, comms)
    level = quiet.level  # would drown the summary: warnings and errors only
    quiet.setLevel(logging.WARNING)
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=jobs or os.cpu_count() or 1, threads_per_worker=1,
                                   host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(address, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - unreachable scheduler, bad address
        if cluster is not None:
            cluster.close()
        quiet.setLevel(level)
        raise DaskUnavailable(f"cannot connect to {address!r}: {exc}") from None
    try:
        yield client.get_executor()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        quiet.setLevel(level)
