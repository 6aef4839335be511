"""Function-block base in IEC 61131-3 Structured-Text style.

A block declares its variables like an ST declaration, one annotated class attribute per
variable, so that type checkers and IDEs see each one with its type::

    class TON(FunctionBlock):
        IN: bool = var_input(False)
        PT: float = var_input(0.0)      # s
        Q: bool = var_output(False)
        ET: float = var_output(0.0)
        running: bool = var_internal(False)

        def execute(self, dt: float) -> None:
            ...

The annotation is the variable's type (``float`` is REAL, ``bool`` BOOL, ``int`` INT,
``str`` STRING, ``list[float]`` a variable-length ARRAY, a FunctionBlock subclass a nested
instance); ``var_input``/``var_output``/``var_internal`` give the section (VAR_INPUT,
VAR_OUTPUT, VAR), the initial value, ``retain`` and ``doc``.  The section dicts
``VAR_INPUT = {"IN": Var(bool, False)}`` etc. are the equivalent older spelling and keep
working; either way ``declarations()``, ``inputs()``, ``outputs()`` and the class's
``VAR_INPUT``/``VAR_OUTPUT``/``VAR`` dicts list every variable, and ``st_declaration()``
renders them as ST (the docstring header is checked against it by the tests).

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

import builtins
import copy
import math
import sys
import typing
from dataclasses import dataclass
from typing import Any, ClassVar

__all__ = ["FunctionBlock", "Var", "iec_type", "var_input", "var_internal", "var_output"]

SECTIONS = ("VAR_INPUT", "VAR_OUTPUT", "VAR")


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

    element: builtins.type | None = None  # the item type of a list (for its IEC ARRAY type)
    iec: str | None = None  # the IEC type where it is not the default one (TIME, LINT)

    def initial(self) -> Any:
        if isinstance(self.type, type) and issubclass(self.type, FunctionBlock):
            return self.type(**(self.init or {}))
        if self.init is None:
            return self.type()
        return copy.copy(self.init)


@dataclass(frozen=True)
class _Field:
    """What ``var_input``/``var_output``/``var_internal`` put in the class body; the base
    turns it into a ``Var`` of the annotated type in the section's dict."""

    section: str
    init: Any
    retain: bool
    doc: str
    iec: str | None


def var_input(init: Any = None, *, retain: bool = False, doc: str = "",
              iec: str | None = None) -> Any:
    """Declare a VAR_INPUT: ``name: T = var_input(initial)`` in a block's class body.

    ``iec`` names the IEC type where the annotation's default one is not meant (``TIME``
    for a duration in seconds, ``LINT`` for a 64-bit counter)."""
    return _Field("VAR_INPUT", init, retain, doc, iec)


def var_output(init: Any = None, *, retain: bool = False, doc: str = "",
               iec: str | None = None) -> Any:
    """Declare a VAR_OUTPUT: ``name: T = var_output(initial)``."""
    return _Field("VAR_OUTPUT", init, retain, doc, iec)


def var_internal(init: Any = None, *, retain: bool = False, doc: str = "",
                 iec: str | None = None) -> Any:
    """Declare an internal VAR (instance state): ``name: T = var_internal(initial)``.

    For a nested block, ``T`` is the block class and ``init`` a dict of its constructor's
    keyword arguments (or None)."""
    return _Field("VAR", init, retain, doc, iec)


_IEC = {bool: "BOOL", int: "INT", float: "REAL", str: "STRING"}


def iec_type(decl: Var) -> str:
    """The IEC 61131-3 type of a declaration: BOOL, INT, REAL, STRING, the block's name
    for a nested instance, ``ARRAY[*] OF <item>`` for a list or tuple (variable length);
    ``decl.iec`` where the declaration names one."""
    if decl.iec is not None:
        return decl.iec
    if decl.type in _IEC:
        return _IEC[decl.type]
    if isinstance(decl.type, type) and issubclass(decl.type, FunctionBlock):
        return decl.type.__name__
    if decl.type in (list, tuple):
        item = _IEC.get(decl.element) if decl.element is not None else None
        return f"ARRAY[*] OF {item or 'REAL'}"
    return decl.type.__name__.upper()


def _resolve(cls: type, name: str, annotation: Any) -> tuple[type, type | None]:
    """The runtime type (and a list's item type) of a field's annotation."""
    if isinstance(annotation, str):
        namespace = dict(vars(sys.modules[cls.__module__]))
        namespace.update(vars(cls))
        try:
            annotation = eval(annotation, namespace)  # noqa: S307 - our own class body
        except NameError as exc:
            raise TypeError(f"{cls.__name__}.{name}: cannot resolve its type "
                            f"annotation {annotation!r} ({exc})") from exc
    origin = typing.get_origin(annotation)
    if isinstance(annotation, type) and origin is None:
        return annotation, None
    if isinstance(origin, type):
        args = [a for a in typing.get_args(annotation) if isinstance(a, type)]
        return origin, (args[0] if args else None)
    raise TypeError(f"{cls.__name__}.{name}: annotate a field with a class "
                    f"(float, bool, int, str, list[float], a block), got {annotation!r}")


def _own_fields(cls: type) -> dict[str, dict[str, Var]]:
    """The fields declared in ``cls``'s own body, by section (removed from the class, so
    the instance attribute is the only one)."""
    own: dict[str, dict[str, Var]] = {section: {} for section in SECTIONS}
    annotations = cls.__dict__.get("__annotations__", {})
    for name, value in list(cls.__dict__.items()):
        if not isinstance(value, _Field):
            continue
        if name not in annotations:
            raise TypeError(f"{cls.__name__}.{name}: a declared variable needs a type "
                            f"annotation ({name}: float = ...)")
        typ, element = _resolve(cls, name, annotations[name])
        own[value.section][name] = Var(typ, value.init, value.retain, value.doc, element,
                                       value.iec)
        delattr(cls, name)
    return own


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
        own = _own_fields(cls)
        for section in SECTIONS:  # the section dicts list the fields too
            if own[section]:
                setattr(cls, section, {**cls.__dict__.get(section, {}), **own[section]})
        sections: dict[str, dict[str, Var]] = {section: {} for section in SECTIONS}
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

    @classmethod
    def internals(cls) -> dict[str, Var]:
        """The internal VAR section (instance state, nested blocks)."""
        return cls._decl_cache["VAR"]

    @classmethod
    def st_declaration(cls) -> str:
        """The block's declaration in Structured Text, generated from its variables."""
        lines = [f"FUNCTION_BLOCK {cls.__name__}"]
        for section in SECTIONS:
            decls = cls._decl_cache[section]
            if not decls:
                continue
            lines.append(section)
            for name, decl in decls.items():
                text = f"    {name} : {iec_type(decl)}"
                init = _st_value(decl.init)
                if init is not None:
                    text += f" := {init}"
                text += ";"
                notes = ["RETAIN"] if decl.retain else []
                notes += [decl.doc] if decl.doc else []
                if notes:
                    text += f"  (* {'; '.join(notes)} *)"
                lines.append(text)
            lines.append("END_VAR")
        lines.append("END_FUNCTION_BLOCK")
        return "\n".join(lines)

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


def _st_value(value: Any) -> str | None:
    """An initial value as ST text (None: the type's default, not written)."""
    if isinstance(value, bool):
        return "TRUE" if value else "FALSE"
    if isinstance(value, (int, float)):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return f"'{value}'"
    return None


FunctionBlock._decl_cache = {"VAR_INPUT": {}, "VAR_OUTPUT": {}, "VAR": {}, "ALL": {}}
