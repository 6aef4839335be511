"""The executor core: clocks, tasks, the scan executor, the process image, the program and
driver bases, diagnostics and the job hand-off.  Imports nothing else of ``plc_runtime``."""

__all__: list[str] = []
