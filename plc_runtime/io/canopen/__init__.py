"""CANopen I/O (CiA 301 communication, CiA 401 generic I/O) on the ``canopen`` library.

- ``driver.CanopenIO`` (driver type ``canopen_io``): the runtime as NMT master; each module
  a ``canopen.RemoteNode`` from its EDS or DCF, commissioned by SDO (identity, fail-safe
  objects 0x1016/0x1029/0x6443/0x6444 read back, PDO mapping configured or read); SYNC and
  the runtime's own heartbeat produced by the scan; module heartbeats consumed (stale ->
  sensor fault, an I/O-lost event); EMCY shown and mapped to its channel; NMT stop at the
  end; raw INTEGER16 <-> engineering units.
- ``slave.CanopenSlave``: a plant_sim plant as a CiA 401 module (``canopen.LocalNode`` from
  the shipped ``cia401_io.eds``) that goes safe by its heartbeat consumer, served by
  ``softplc io-node`` with ``protocol: canopen`` (``plc_runtime.io.can.node``).
- ``settings``: the strictly checked configuration of both.
"""

__all__: list[str] = []
