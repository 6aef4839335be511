"""Identification worker: FOTD/SOTD/SOZTD/TOZTD fits, metrics, tuning (never imports
plc_runtime).

Light on import: the public names are loaded on first use.

- ``identify(log_or_arrays, models=..., true_model=None) -> Identification`` (typed:
  ``ModelFit``, ``Tuning``; see ``identification.api``)
- ``Experiment``, ``read_log(path)``, ``register_reader(ext, fn)``
- ``identify_result(exp, ...) -> dict`` (the worker's result JSON), ``identify_full``,
  ``write_result(path, result)``
- ``run_job(payload)``, ``identify_many(logs, executor=None)``
- ``IdentificationError`` (the root of this package's exceptions), ``LogError``
- ``atomic_write``, ``write_json``, ``json_safe`` (``identification.fileio``)
- ``clear_caches()``: empties the per-model memo caches (for timing a fresh record)

``identification.identify`` is the *function* (the module of the same name, where the
algorithm lives, stays importable as ``from identification.identify import ...``): the
package's module type keeps the attribute from being replaced by the submodule when that
is imported.
"""

from __future__ import annotations

import sys
import types
from importlib import import_module
from typing import Any

_EXPORTS = {
    "identify": "api", "Identification": "api", "ModelFit": "api", "Tuning": "api",
    "Experiment": "experiment", "read_log": "readers", "register_reader": "readers",
    "identify_full": "identify", "write_result": "identify",
    "run_job": "worker", "identify_many": "worker", "LogError": "errors",
    "IdentificationError": "errors", "Model": "models",
    "atomic_write": "fileio", "write_json": "fileio", "json_safe": "fileio",
}
__all__ = sorted([*_EXPORTS, "identify_result", "clear_caches"])

# the per-model memo caches (module -> functions), see clear_caches
MEMO_CACHES = {
    "metrics": ("_characteristic_frequencies_cached",),
    "models": ("_ultimate_cached",),
    "tuning": ("_fotd_equivalent_cached", "_grid_response_cached"),
    "uncertainty": ("_chordal_scale_cached",),
}


def clear_caches() -> None:
    """Empty the per-model memo caches (ultimate point, FOTD equivalent, the tuning's grid
    response, chordal scale, characteristic frequencies) of the modules loaded so far.

    They save work only when a model recurs, as when one record is identified again; the
    results never depend on them.  A benchmark that repeats one record calls this between
    repeats, so that each repeat costs what a fresh record costs."""
    for name, functions in MEMO_CACHES.items():
        module = sys.modules.get(f"{__name__}.{name}")
        if module is not None:
            for function in functions:
                getattr(module, function).cache_clear()


def __getattr__(name: str) -> Any:
    if name == "identify_result":
        return import_module(f"{__name__}.identify").identify
    if name in _EXPORTS:
        return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _Package(types.ModuleType):
    """``identify`` is always the API function: importing the submodule
    ``identification.identify`` would otherwise set the package attribute to the module."""

    @property
    def identify(self) -> Any:
        return import_module(f"{__name__}.api").identify

    @identify.setter
    def identify(self, value: Any) -> None:
        pass  # the import system binding the submodule; it stays in sys.modules


sys.modules[__name__].__class__ = _Package
