"""``lfilter`` without importing ``scipy.signal``: scipy's own C kernel, loaded alone.

The identification filters every candidate model's response with scipy's IIR kernel
(``scipy.signal.lfilter``'s ``_linear_filter``, in the extension ``scipy.signal._sigtools``).
Importing ``scipy.signal`` to reach it loads scipy.stats, scipy.interpolate and the rest of
the signal package: about 0.9 s of CPU, more than a whole identification of 10,000
samples, so ``softplc replay`` would wait mostly on an import. The extension itself needs
only numpy; it is loaded here from scipy's installation without running
``scipy/signal/__init__.py``. Where that is not possible (another scipy layout), the
public ``scipy.signal.lfilter`` is used: the same kernel, the same numbers.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

_NAME = "scipy.signal._sigtools"


def _load_kernel() -> Callable[..., Any] | None:
    """scipy's ``_linear_filter`` from its extension file, or None."""
    module = sys.modules.get(_NAME)
    if module is None:
        try:
            spec = importlib.util.find_spec("scipy")
            if spec is None or not spec.submodule_search_locations:
                return None
            folder = Path(next(iter(spec.submodule_search_locations))) / "signal"
            suffixes = importlib.machinery.EXTENSION_SUFFIXES
            path = next((folder / f"_sigtools{s}" for s in suffixes
                         if (folder / f"_sigtools{s}").is_file()), None)
            if path is None:
                return None
            loader = importlib.machinery.ExtensionFileLoader(_NAME, str(path))
            ext_spec = importlib.util.spec_from_loader(_NAME, loader)
            if ext_spec is None:
                return None
            module = importlib.util.module_from_spec(ext_spec)
            loader.exec_module(module)
        except (ImportError, OSError, StopIteration):
            return None
    return getattr(module, "_linear_filter", None)


linear_filter = _load_kernel()
"""scipy's raw kernel ``_linear_filter(b, a, x, axis[, zi])`` (None where it could not be
loaded); for callers that have checked their arguments already."""


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray,
            zi: np.ndarray | None = None) -> Any:
    """``scipy.signal.lfilter(b, a, x[, zi=zi])`` for 1-d float arrays with a[0] = 1
    (normalised denominators, as every caller here has): y, or (y, zf) with ``zi``."""
    if linear_filter is not None and np.size(a) > 1:
        b = np.asarray(b, dtype=float)
        a = np.asarray(a, dtype=float)
        x = np.asarray(x, dtype=float)
        if zi is None:
            return linear_filter(b, a, x, -1)
        return linear_filter(b, a, x, -1, np.asarray(zi, dtype=float))
    from scipy.signal import lfilter as scipy_lfilter

    return scipy_lfilter(b, a, x) if zi is None else scipy_lfilter(b, a, x, zi=zi)


__all__ = ["lfilter", "linear_filter"]
