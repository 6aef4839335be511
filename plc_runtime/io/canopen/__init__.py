"""CANopen I/O (CiA 301 communication, CiA 401 generic I/O) on the ``canopen`` library.

- ``driver.CanopenIO`` (driver type ``canopen_io``): the runtime as NMT master; each module
  a ``canopen.RemoteNode`` from its EDS; PDO mapping by SDO at start-up (or as configured);
  SYNC produced every scan; heartbeats consumed (stale -> sensor fault); EMCY counted;
  raw INTEGER16 <-> engineering units.
- ``slave.CanopenSlave``: a plant_sim plant as a CiA 401 module (``canopen.LocalNode`` from
  the shipped ``cia401_io.eds``), served by ``softplc io-node`` with ``protocol: canopen``.
- ``settings``: the strictly checked configuration of both.
"""

__all__: list[str] = []
