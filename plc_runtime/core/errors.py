"""The root of the runtime's own exceptions.

``PlcRuntimeError`` is the base of every error ``plc_runtime`` raises on purpose:
``ConfigError`` (an invalid configuration: file, key path, reason), the YAML loader's
limits, the CAN codec's ``FrameError``.  Each of those is a ``ValueError`` as well, so
``except ValueError`` keeps catching them.  (``identification`` has its own root,
``IdentificationError``.)
"""

from __future__ import annotations

__all__ = ["PlcRuntimeError"]


class PlcRuntimeError(Exception):
    """Base class of the runtime's exceptions."""
