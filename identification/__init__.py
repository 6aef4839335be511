"""Identification worker: FOTD/SOTD/SOZTD fits, metrics, tuning (never imports plc_runtime).

Light on import: the public names are loaded on first use.

- ``Experiment``, ``read_log(path)``, ``register_reader(ext, fn)``
- ``identify(exp, models=("fotd","sotd","soztd"), true_model=None) -> dict``,
  ``write_result(path, result)``
- ``run_job(payload)``, ``identify_many(logs, executor=None)``
- ``LogError``
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "Experiment": "experiment", "read_log": "readers", "register_reader": "readers",
    "identify": "identify", "identify_full": "identify", "write_result": "identify",
    "run_job": "worker", "identify_many": "worker", "LogError": "errors",
    "IdentificationError": "errors", "Model": "models",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
