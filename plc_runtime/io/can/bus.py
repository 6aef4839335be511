"""A python-can bus that survives: receive thread, listeners, reconnect with back-off.

``bus_kwargs(config)`` turns a configuration mapping (``{interface: virtual, channel: softplc}``,
``{interface: remote, channel: "ws://127.0.0.1:54701/"}``, ``{interface: socketcan, channel:
can0}``, pcan/kvaser/slcan with their own keys) into ``can.Bus`` keyword arguments, passed
through unchanged apart from defaults.  ``ManagedBus`` owns one connection: its receive thread
calls every listener with each frame; when the connection breaks (python-can-remote's server
goes away: the websocket raises) it is shut down and reopened with exponential back-off while
``connected`` is False.  ``send`` never raises: it returns False and counts the failure, so the
scan thread can call it every scan.

A bus that cannot be opened or is lost is loud: one WARNING log line at once per outage
(``can_io: cannot open bus {...}: OSError(97, ...); retrying every <= 5 s, inputs stale``),
and ``ever_connected`` / ``last_error`` let the driver summarise at the end of the run.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from plc_runtime.config.schema import Key, Section, declare, fail, key_path, show

LOG = logging.getLogger(__name__)

DEFAULT_BUS = {"interface": "virtual", "channel": "softplc"}

#: Errors that mean the configuration itself is wrong (raised at open, not retried).
_CONFIG_ERRORS = (can.CanInterfaceNotImplementedError, ImportError, TypeError)


#: The buses of the run's open CAN drivers (``register_bus``), for ``log: {bus: true}``.
_OPEN_BUSES: list[dict[str, Any]] = []


def register_bus(kwargs: dict[str, Any]) -> None:
    """A CAN driver opened ``kwargs``: the experiment log may publish on the same bus."""
    _OPEN_BUSES.append(dict(kwargs))


def unregister_bus(kwargs: dict[str, Any]) -> None:
    if dict(kwargs) in _OPEN_BUSES:
        _OPEN_BUSES.remove(dict(kwargs))


def registered_bus() -> dict[str, Any] | None:
    """The bus of the first open CAN driver of this process, or None."""
    return dict(_OPEN_BUSES[0]) if _OPEN_BUSES else None


BUS = declare("bus (can_io, canopen_io, io-node)", Section("bus", (
    Key("interface", "string", None, "python-can interface (virtual, socketcan, pcan, kvaser, "
        "slcan, remote, ... as python-can lists them); default virtual"),
    Key("bustype", "string", None, "older python-can spelling of interface"),
    Key("channel", "any", None, "the interface's channel: text (can0, a remote bus's "
        "ws:// URL) or an integer (a PCAN/Kvaser channel number); default softplc on "
        "virtual, required otherwise"),
    Key("bitrate", "integer", None, "nominal bit rate", units="bit/s", min=1, max=20_000_000),
    Key("data_bitrate", "integer", None, "CAN FD data-phase bit rate", units="bit/s", min=1,
        max=20_000_000),
    Key("fd", "bool", False, "CAN FD"),
    Key("receive_own_messages", "bool", False, "receive the frames this bus sends"),
    Key("can_filters", "list", None, "python-can receive filters ([{can_id, can_mask}])"),
    Key("app_name", "string", None, "Vector: the application name"),
    Key("serial", "integer", None, "the adapter's serial number (Vector, Kvaser, ...)",
        min=0),
    Key("options", "mapping", None, "interface-specific keyword arguments, passed to can.Bus "
        "unchanged"),
), doc="A python-can bus: the keys `can.Bus` takes for every interface, checked when the "
       "file is loaded; an interface python-can does not know, a null interface or a "
       "channel of the wrong type is a configuration error, not a failure when the bus "
       "opens."))


def check_bus(config: Any, where: str) -> dict[str, Any] | None:
    """A ``bus:`` mapping checked at configuration time against :data:`BUS` (None: the
    default bus); returns the mapping as given.

    A misspelt key, a bitrate that is no positive integer, an interface python-can does
    not know or a channel that is neither text nor an integer is one configuration error
    naming the key: python-can itself would ignore some of them silently and fail on the
    others only when the bus opens."""
    if config is None:
        return None
    values = BUS.check(config, where)
    for key in ("interface", "bustype"):
        if key in config:
            _check_interface(config[key], key_path(where, key))
    channel = values["channel"]
    cw = key_path(where, "channel")
    if "channel" in config and (channel is None or isinstance(channel, bool)
                                or not isinstance(channel, (str, int))):
        raise fail(cw, f"must be text or an integer, got {show(channel)}")
    interface = config.get("interface", config.get("bustype"))
    if interface == "remote" and channel is not None and not isinstance(channel, str):
        raise fail(cw, f"interface remote needs the server's URL (ws://HOST:PORT/), got "
                       f"{show(channel)}")
    try:
        bus_kwargs(config)
    except ValueError as exc:
        raise fail(where, str(exc)) from None
    return dict(config)


def _check_interface(name: Any, where: str) -> None:
    if not isinstance(name, str) or name not in can.interfaces.VALID_INTERFACES:
        raise fail(where, f"must name a python-can interface (virtual, socketcan, pcan, "
                          f"kvaser, slcan, remote, ...), got {show(name)}")


def bus_kwargs(config: dict[str, Any] | None) -> dict[str, Any]:
    """Keyword arguments for ``can.Bus`` from a ``bus:`` mapping (defaults: virtual/softplc)."""
    kwargs: dict[str, Any] = dict(DEFAULT_BUS if not config else config)
    options: dict[str, Any] = kwargs.pop("options", None) or {}
    kwargs.update(options)
    if "bustype" in kwargs and "interface" not in kwargs:
        kwargs["interface"] = kwargs.pop("bustype")
    kwargs.setdefault("interface", "virtual")
    if kwargs["interface"] == "virtual":
        kwargs.setdefault("channel", "softplc")
    if "channel" not in kwargs:
        raise ValueError(f"bus {kwargs['interface']!r}: a channel is required")
    return kwargs


class ManagedBus:
    """One python-can connection with a receive thread and reconnect with back-off."""

    def __init__(self, config: dict[str, Any] | None = None, *, name: str = "can",
                 backoff_initial: float = 0.1, backoff_max: float = 5.0,
                 recv_timeout: float = 0.05,
                 bus_factory: Callable[..., can.BusABC] | None = None,
                 on_lost: Callable[[str], None] | None = None) -> None:
        self.kwargs = bus_kwargs(config)
        self.name = name
        self.backoff_initial = float(backoff_initial)
        self.backoff_max = float(backoff_max)
        self.recv_timeout = float(recv_timeout)
        self._factory = bus_factory or can.Bus
        #: called (receive thread) with the reason when an open connection breaks; it then
        #: reports the loss instead of this class's own WARNING line
        self.on_lost = on_lost
        self._bus: can.BusABC | None = None
        self._listeners: list[Callable[[can.Message], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stats = {"connects": 0, "disconnects": 0, "connect_failures": 0, "rx": 0, "tx": 0,
                      "tx_errors": 0, "listener_errors": 0}
        self.last_error = ""
        self.backoff = self.backoff_initial
        self._outage_warned = False

    # --- public -------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._bus is not None

    @property
    def ever_connected(self) -> bool:
        """True once a connection was opened (the I/O came up at least once)."""
        return self.stats["connects"] > 0

    def add_listener(self, fn: Callable[[can.Message], None]) -> None:
        """``fn(msg)`` is called in the receive thread for every received frame."""
        self._listeners.append(fn)

    def start(self, wait_connected: float = 0.0) -> None:
        """Start the receive thread; a bad interface name raises here, an absent server not.

        ``wait_connected`` > 0 waits up to that long for the first connection.
        """
        if self._thread is not None:
            return
        self._stop.clear()   # a stopped bus can be started again
        try:
            self._connect()
        except _CONFIG_ERRORS as exc:
            raise ValueError(f"bus {self.kwargs}: {exc}") from exc
        except Exception as exc:  # noqa: BLE001 - any transport failure is retried
            self._note_failure(exc)
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-rx", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + wait_connected
        while not self.connected and time.monotonic() < deadline:
            time.sleep(0.01)

    def send(self, msg: can.Message) -> bool:
        """Send one frame; False (counted) when disconnected or the send failed."""
        bus = self._bus
        if bus is None:
            self.stats["tx_errors"] += 1
            return False
        try:
            bus.send(msg, timeout=0.01)
        except Exception as exc:  # noqa: BLE001 - never raise into the scan
            self.stats["tx_errors"] += 1
            self.last_error = f"send: {exc!r}"
            return False
        self.stats["tx"] += 1
        return True

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the receive thread and shut the connection down (bounded in time)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        bus, self._bus = self._bus, None
        if bus is not None:
            shutdown_quietly(bus, timeout)

    def diagnostics(self) -> dict[str, Any]:
        return {**self.stats, "connected": self.connected,
                "ever_connected": self.ever_connected, "last_error": self.last_error,
                "interface": self.kwargs.get("interface"),
                "channel": str(self.kwargs.get("channel"))}

    # --- internals ----------------------------------------------------------------
    def _connect(self) -> None:
        bus = self._factory(**self.kwargs)
        if self._stop.is_set():   # stop() came while connecting (its join may have timed out)
            shutdown_quietly(bus, 1.0)
            return
        self._bus = bus
        self.stats["connects"] += 1
        self.backoff = self.backoff_initial
        level = logging.WARNING if self._outage_warned else logging.INFO
        LOG.log(level, "%s: connected to %s", self.name, getattr(bus, "channel_info",
                                                                  self.kwargs))
        self._outage_warned = False

    def _note_failure(self, exc: BaseException) -> None:
        self.stats["connect_failures"] += 1
        self.last_error = f"connect: {exc!r}"
        if not self._outage_warned:   # once per outage, at once
            self._outage_warned = True
            LOG.warning("%s: cannot open bus %s: %r; retrying every <= %g s, inputs stale "
                        "until it opens", self.name, self.kwargs, exc, self.backoff_max)

    def _drop(self, bus: can.BusABC, exc: BaseException) -> None:
        if self._bus is bus:
            self._bus = None
            self.stats["disconnects"] += 1
            self.last_error = f"recv: {exc!r}"
            self._outage_warned = True
            if self.on_lost is not None:
                self.on_lost(self.last_error)
            else:
                LOG.warning("%s: connection lost (%r), reconnecting", self.name, exc)
        threading.Thread(target=shutdown_quietly, args=(bus, 1.0), daemon=True).start()

    def _run(self) -> None:
        while not self._stop.is_set():
            bus = self._bus
            if bus is None:
                if self._stop.wait(self.backoff):
                    break
                try:
                    self._connect()
                except Exception as exc:  # noqa: BLE001 - retried with back-off
                    self._note_failure(exc)
                    self.backoff = min(self.backoff * 2.0, self.backoff_max)
                continue
            try:
                msg = bus.recv(self.recv_timeout)
            except Exception as exc:  # noqa: BLE001 - a broken connection is reopened
                self._drop(bus, exc)
                continue
            if msg is None:
                continue
            self.stats["rx"] += 1
            for fn in self._listeners:
                try:
                    fn(msg)
                except Exception as exc:  # noqa: BLE001 - a listener bug must not stop rx
                    self.stats["listener_errors"] += 1
                    self.last_error = f"listener: {exc!r}"


class ReceiveErrors(can.Listener):
    """A listener for a ``can.Notifier`` (the one of a ``canopen.Network``) that takes the
    exceptions of its receive thread: ``on_error(exc)`` is called instead of the thread
    dying with a traceback on stderr, and the thread pauses ``pause`` s before it tries the
    bus again (until its owner stops the notifier)."""

    def __init__(self, on_error: Callable[[Exception], None], pause: float = 0.1) -> None:
        self._callback = on_error
        self.pause = pause

    def on_message_received(self, msg: can.Message) -> None:
        """Frames are the other listeners' business."""

    def on_error(self, exc: Exception) -> None:
        try:
            self._callback(exc)
        finally:
            time.sleep(self.pause)


def shutdown_quietly(bus: can.BusABC, timeout: float) -> None:
    """Shut a bus down without hanging (python-can-remote waits for the server's close)."""
    done = threading.Event()

    def target() -> None:
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001 - the connection is already gone
            bus._is_shutdown = True   # python-can would retry (and fail again) in __del__
        done.set()

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    if not done.wait(timeout):
        sock = getattr(bus, "socket", None)
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass


__all__ = ["LOG", "DEFAULT_BUS", "register_bus", "unregister_bus", "registered_bus",
           "BUS", "check_bus", "bus_kwargs", "ManagedBus", "ReceiveErrors", "shutdown_quietly"]
