"""The operator's view: an OPC UA server and a web faceplate, in a process of their own.

The runtime side is one I/O driver (``type: hmi``, :mod:`.driver`): at the end of a scan it
copies a snapshot of the image and of each loop's faceplate into shared memory (a seqlock,
never blocking), and at the start of the next scan it drains the queue of operator writes
(a non-blocking pipe) and applies them.  Everything else, OPC UA (:mod:`.opcua_server`),
HTTP + server-sent events (:mod:`.web`), authentication and the audit log
(:mod:`.security`), runs in the server process (:mod:`.server`), so neither server ever
runs in the scan thread's way.  See docs/HMI.md.
"""

__all__: list[str] = []
