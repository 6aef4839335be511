"""``identification.clear_caches`` empties every per-model memo cache of the package."""

from __future__ import annotations

import functools
import importlib
import pkgutil

import identification
from identification.models import Model

NOT_PER_MODEL = {("report", "schema")}  # the result schema read from its file


def _memo_caches() -> dict[tuple[str, str], functools._lru_cache_wrapper]:
    """Every lru_cache wrapper defined at the top level of an identification module."""
    found = {}
    for info in pkgutil.iter_modules(identification.__path__):
        if info.name.startswith("_"):
            continue  # __main__ runs the command line
        module = importlib.import_module(f"identification.{info.name}")
        for name, value in vars(module).items():
            if (isinstance(value, functools._lru_cache_wrapper)
                    and getattr(value, "__module__", "") == module.__name__):
                found[(info.name, name)] = value
    return found


def test_the_list_names_every_per_model_cache():
    listed = {(m, f) for m, fs in identification.MEMO_CACHES.items() for f in fs}
    assert set(_memo_caches()) - NOT_PER_MODEL == listed


def test_clear_caches_empties_them():
    m = Model((1.0,), (1.0, 30.0, 200.0), 2.0, "sotd")
    m.ultimate()
    caches = _memo_caches()
    assert caches[("models", "_ultimate_cached")].cache_info().currsize > 0
    identification.clear_caches()
    for key, cache in caches.items():
        if key not in NOT_PER_MODEL:
            assert cache.cache_info().currsize == 0, key
