"""Closing a ``canopen.Network`` whose bus may be dead, without hanging or tracebacks.

``canopen.Network.disconnect`` stops the notifier and calls ``bus.shutdown()``; over
python-can-remote a dead connection makes that shutdown wait for a close frame that never
comes, then raise (and python-can tries again, with a traceback, when the bus object is
collected).  ``disconnect_quietly`` bounds it in time and marks the bus shut down.
"""

from __future__ import annotations

from typing import Any

from plc_runtime.io.can.bus import shutdown_quietly


def disconnect_quietly(network: Any, timeout: float = 1.0) -> None:
    """Stop ``network``'s notifier and shut its bus down within about ``timeout`` s."""
    try:
        if network.notifier is not None:
            network.notifier.stop(timeout / 2)
    except Exception:  # noqa: BLE001 - already stopped
        pass
    bus = network.bus
    if bus is not None:
        shutdown_quietly(bus, timeout)
    network.bus = None


__all__ = ["disconnect_quietly"]
