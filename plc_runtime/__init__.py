"""The soft-PLC runtime: clocks, tasks, scan executor, process image, I/O, config, CLI.

Layers (each imports only its own and those below): ``core`` < ``config`` < ``io`` <
``programs`` < ``apps``.  The Python API is loaded on first use:
``autotune(process_or_config, design="Rel2Ch2", ...) -> AutotuneResult``
(``plc_runtime.apps.api``).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {"autotune": "plc_runtime.apps.api", "AutotuneResult": "plc_runtime.apps.api",
            "PlcRuntimeError": "plc_runtime.core.errors",
            "ConfigError": "plc_runtime.config.schema"}
__all__ = ["AutotuneResult", "ConfigError", "PlcRuntimeError", "__version__", "autotune"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
