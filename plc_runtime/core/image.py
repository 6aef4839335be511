"""The process image: named, typed variables shared by drivers and programs.

Data flows one way each scan: drivers latch inputs into the image, programs read
and write it, drivers publish the outputs from it.  Only the scan thread touches
the image, so every program of a scan sees one consistent snapshot of the inputs.
Writes are coerced to the declared type; an undeclared name is an error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

_TYPES: dict[str, type] = {"BOOL": bool, "INT": int, "DINT": int, "REAL": float, "LREAL": float}


@dataclass(frozen=True)
class ImageVar:
    """Declaration of one image variable.

    ``direction`` is ``input`` (latched from a driver), ``output`` (published to a
    driver; ``safe`` is the value the watchdog drives it to) or ``memory``.
    """

    name: str
    type: str = "REAL"
    initial: Any = 0.0
    direction: str = "memory"
    safe: Any = None

    def __post_init__(self) -> None:
        if self.type not in _TYPES:
            raise ValueError(f"image variable {self.name!r}: unknown type {self.type!r} "
                             f"(one of {', '.join(_TYPES)})")
        if self.direction not in ("input", "output", "memory"):
            raise ValueError(f"image variable {self.name!r}: direction must be input, output "
                             f"or memory, not {self.direction!r}")


class ProcessImage:
    """Typed variable store; ``image["y"]`` reads, ``image["u"] = 1.0`` writes."""

    def __init__(self, variables: list[ImageVar] | tuple[ImageVar, ...] = ()) -> None:
        self._decl: dict[str, ImageVar] = {}
        self._cast: dict[str, type] = {}
        self._values: dict[str, Any] = {}
        for var in variables:
            self.declare(var)

    def declare(self, var: ImageVar) -> None:
        if var.name in self._decl:
            raise ValueError(f"image variable {var.name!r} declared twice")
        self._decl[var.name] = var
        self._cast[var.name] = _TYPES[var.type]
        self._values[var.name] = _TYPES[var.type](var.initial)

    def __getitem__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            raise KeyError(f"process image has no variable {name!r}") from None

    def __setitem__(self, name: str, value: Any) -> None:
        try:
            cast = self._cast[name]
        except KeyError:
            raise KeyError(f"process image has no variable {name!r}") from None
        self._values[name] = cast(value)

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def get(self, name: str, default: Any = None) -> Any:
        return self._values.get(name, default)

    def names(self, direction: str | None = None) -> list[str]:
        return [n for n, d in self._decl.items() if direction is None or d.direction == direction]

    def declaration(self, name: str) -> ImageVar:
        return self._decl[name]

    def snapshot(self) -> dict[str, Any]:
        """A copy of all values (for diagnostics and logs)."""
        return dict(self._values)

    def real_block(self, names: Sequence[str]) -> RealBlock:
        """Many REAL/LREAL variables read and written as one array (a bank of loops)."""
        for name in names:
            if name not in self._decl:
                raise KeyError(f"process image has no variable {name!r}")
            if self._cast[name] is not float:
                raise TypeError(f"image variable {name!r} is {self._decl[name].type}, "
                                f"not REAL or LREAL")
        return RealBlock(self._values, tuple(names))

    def drive_safe(self) -> None:
        """Set every output that has a safe value to it (the watchdog's reaction)."""
        for name, decl in self._decl.items():
            if decl.direction == "output" and decl.safe is not None:
                self._values[name] = self._cast[name](decl.safe)


class RealBlock:
    """A fixed list of REAL variables of one image, read and written as a float array.

    Made by :meth:`ProcessImage.real_block`, which has checked the names and types, so a
    write stores Python floats without a per-variable cast: the cost of one C-level
    dictionary update for the whole block."""

    def __init__(self, values: dict[str, Any], names: tuple[str, ...]) -> None:
        self._values = values
        self.names = names
        self._get = itemgetter(*names) if len(names) > 1 else None

    def read(self) -> np.ndarray:
        """The variables' values, in the order of ``names``."""
        import numpy as np  # here, not at import: the image stays light for the CLI

        if self._get is None:
            return np.array([self._values[n] for n in self.names], dtype=float)
        return np.array(self._get(self._values), dtype=float)

    def write(self, values: np.ndarray) -> None:
        """Store one value per variable (converted to Python floats)."""
        import numpy as np

        self._values.update(zip(self.names, np.asarray(values, dtype=float).tolist(),
                                strict=True))


def is_finite(value: float) -> bool:
    """True for a finite number; used by drivers to reject NaN/inf readings."""
    return isinstance(value, (int, float)) and math.isfinite(value)


__all__ = ["ImageVar", "ProcessImage", "RealBlock", "is_finite"]
