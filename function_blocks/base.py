"""Function-block base in IEC 61131-3 Structured-Text style.

A block declares its variables like an ST declaration::

    class TON(FunctionBlock):
        VAR_INPUT = {"IN": Var(bool, False), "PT": Var(float, 0.0)}
        VAR_OUTPUT = {"Q": Var(bool, False), "ET": Var(float, 0.0)}
        VAR = {"running": Var(bool, False)}

        def execute(self, dt: float) -> None:
            ...

Every declared variable is an instance attribute that persists between calls.
A block is called once per scan, ``fb(dt, IN=True, PT=2.0)``: the keyword inputs
are assigned, then ``execute(dt)`` runs the body; the outputs are read as
attributes afterwards (``fb.Q``).  A block never reads a clock, never sleeps and
never does I/O: time comes in as the scan's ``dt`` (seconds), I/O through the
process image.  That is what makes the same block run in simulated and real time.

``cold_start()`` resets every variable to its initial value, ``snapshot()`` /
``restore()`` save and reload the state (all of it, or only the variables
declared ``retain=True`` for a warm restart).  A variable whose type is itself a
FunctionBlock holds a nested instance; its state is snapshotted recursively.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar


@dataclass(frozen=True)
class Var:
    """Declaration of one variable: its type, initial value, and RETAIN flag.

    For a nested block, ``type`` is the FunctionBlock subclass and ``init`` a dict
    of constructor keyword arguments (or None).
    """

    type: type
    init: Any = None
    retain: bool = False
    doc: str = ""

    def initial(self) -> Any:
        if isinstance(self.type, type) and issubclass(self.type, FunctionBlock):
            return self.type(**(self.init or {}))
        if self.init is None:
            return self.type()
        return copy.copy(self.init)


class FunctionBlock:
    """Base class: declared VAR_INPUT / VAR_OUTPUT / VAR, one ``execute`` per scan."""

    VAR_INPUT: ClassVar[dict[str, Var]] = {}
    VAR_OUTPUT: ClassVar[dict[str, Var]] = {}
    VAR: ClassVar[dict[str, Var]] = {}

    def __init__(self, **initial: Any) -> None:
        """Create an instance at its declared initial values; ``initial`` overrides them."""
        self.cold_start()
        self._initial_overrides = dict(initial)
        self._apply(initial, where="constructor")

    # --- declarations -------------------------------------------------------------
    _decl_cache: ClassVar[dict[str, dict[str, Var]]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        sections: dict[str, dict[str, Var]] = {"VAR_INPUT": {}, "VAR_OUTPUT": {}, "VAR": {}}
        for klass in reversed(cls.__mro__):
            for section, merged in sections.items():
                merged.update(klass.__dict__.get(section, {}))
        seen: dict[str, str] = {}
        for section, merged in sections.items():
            for name in merged:
                if name in seen and seen[name] != section:
                    raise TypeError(
                        f"{cls.__name__}: {name!r} declared in {seen[name]} and {section}"
                    )
                seen[name] = section
        sections["ALL"] = {**sections["VAR_INPUT"], **sections["VAR_OUTPUT"], **sections["VAR"]}
        cls._decl_cache = sections

    @classmethod
    def declarations(cls) -> dict[str, Var]:
        """All declared variables: inputs, outputs and internal VAR, in that order."""
        return cls._decl_cache["ALL"]

    @classmethod
    def inputs(cls) -> dict[str, Var]:
        return cls._decl_cache["VAR_INPUT"]

    @classmethod
    def outputs(cls) -> dict[str, Var]:
        return cls._decl_cache["VAR_OUTPUT"]

    # --- the call -----------------------------------------------------------------
    def __call__(self, dt: float = 0.0, **inputs: Any) -> FunctionBlock:
        """Assign the given inputs, run one scan of the body, return self."""
        if inputs:
            self._apply(inputs, where="call")
        self.execute(dt)
        return self

    def execute(self, dt: float) -> None:  # pragma: no cover - abstract
        """The block's body: one scan, ``dt`` seconds since the previous call."""
        raise NotImplementedError

    def _apply(self, values: dict[str, Any], where: str) -> None:
        allowed = self._decl_cache["VAR_INPUT"]
        for name, value in values.items():
            if name not in allowed:
                raise TypeError(
                    f"{type(self).__name__}: {name!r} is not a VAR_INPUT "
                    f"(inputs: {', '.join(allowed) or 'none'}) [{where}]"
                )
            setattr(self, name, value)

    # --- lifecycle ----------------------------------------------------------------
    def cold_start(self) -> None:
        """Reset every declared variable to its initial value (IEC cold restart).

        Values given to the constructor count as initial values and are re-applied.
        """
        for name, decl in self.declarations().items():
            setattr(self, name, decl.initial())
        for name, value in getattr(self, "_initial_overrides", {}).items():
            setattr(self, name, value)

    def snapshot(self, retain_only: bool = False) -> dict[str, Any]:
        """The state as a plain dict (deep copy); nested blocks become nested dicts."""
        state: dict[str, Any] = {}
        for name, decl in self.declarations().items():
            value = getattr(self, name)
            if isinstance(value, FunctionBlock):
                state[name] = value.snapshot(retain_only)
            elif decl.retain or not retain_only:
                state[name] = copy.deepcopy(value)
        return state

    def restore(self, state: dict[str, Any]) -> None:
        """Reload a snapshot; variables missing from it keep their current value."""
        decls = self.declarations()
        for name, value in state.items():
            if name not in decls:
                raise KeyError(f"{type(self).__name__}: snapshot has unknown variable {name!r}")
            current = getattr(self, name)
            if isinstance(current, FunctionBlock):
                current.restore(value)
            else:
                setattr(self, name, copy.deepcopy(value))

    def warm_start(self, retained: dict[str, Any]) -> None:
        """IEC warm restart: cold start, then reload the RETAIN variables."""
        self.cold_start()
        self.restore(retained)

    def __repr__(self) -> str:
        outs = ", ".join(f"{n}={getattr(self, n)!r}" for n in self.outputs())
        return f"{type(self).__name__}({outs})"


FunctionBlock._decl_cache = {"VAR_INPUT": {}, "VAR_OUTPUT": {}, "VAR": {}, "ALL": {}}
