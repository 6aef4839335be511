"""Applications on top of the runtime: the ``softplc`` command line and the AMIGO batch.
Nothing inside ``plc_runtime`` imports this layer."""

__all__: list[str] = []
