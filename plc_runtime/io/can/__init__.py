"""CAN I/O: the managed python-can bus, the DBC codec, the ``can_io`` driver, the simulated
plant as an I/O node, the loopback system (server + node) and the experiment recorder."""

__all__: list[str] = []
