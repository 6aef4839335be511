"""The soft-PLC runtime: clocks, tasks, scan executor, process image, I/O, config, CLI."""

__version__ = "0.1.0"
