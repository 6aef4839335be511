"""I/O drivers bound to the process image: the simulated plant (``sim_plant``) and CAN
(``can/``: bus, codec, driver, I/O node, multi-process system, experiment recorder)."""

__all__: list[str] = []
