"""I/O drivers bound to the process image: the simulated plant (``sim_plant``), CAN
(``can/``: bus, codec, driver, I/O node, multi-process system, experiment recorder), CANopen
(``canopen/``), the operator servers (``hmi/``); ``references``: the files a driver entry
references, checked when the configuration is built."""

__all__: list[str] = []
