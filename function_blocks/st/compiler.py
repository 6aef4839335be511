"""Compile IEC 61131-3 Structured Text (parsed by blark) to FunctionBlock subclasses.

The compiler walks blark's syntax tree (``blark.parse_source_code(...).transform()``) and
writes one Python module: a ``FunctionBlock`` subclass per FUNCTION_BLOCK or PROGRAM, a
Python function per FUNCTION, a slotted class per STRUCT. The module is executed once
and cached (see ``function_blocks.st.cache``). Statements and expressions are generated
by ``function_blocks.st.codegen``; what the two share is in ``function_blocks.st.model``.

Semantics (what a PLC does, not what Python does):

- BOOL → bool; SINT … LINT, USINT … ULINT, BYTE … LWORD → int, kept in their IEC width:
  a value stored (assignment, FB input, function argument and result, conversion) wraps
  in two's complement as on CODESYS and TwinCAT; intermediate results are exact. ``NOT``
  on a bit string or unsigned integer complements within its width (``NOT BYTE#16#0F`` =
  240). REAL, LREAL → float (both computed in 64 bits); STRING → str; TIME → integer
  milliseconds, LTIME → integer nanoseconds (exact: ``T#100MS * 3 = T#300MS``); DATE, DT
  → integer seconds since 1970-01-01, TOD → integer milliseconds since midnight
  (CODESYS' representations); enumerations → their integer values.
- Real division and the mathematical functions are IEEE 754 with traps masked
  (x/0 = ±inf, 0/0 = NaN, SQRT(−1) = NaN), integer ``/`` and MOD truncate towards zero.
- Arrays keep their declared bounds; an index outside them is a run-time error
  (``STRuntimeError``), never a silent wrap-around. Structures and arrays are values
  (assignment copies). Every initial value (variables, STRUCT members, arrays, FB
  instances ``tmr : TON := (PT := T#1S)``) is honoured or is a compile error.
- FB instances are persistent members; ``inst(IN := x, Q => q)`` assigns the inputs,
  runs the instance, copies the outputs; VAR_IN_OUT is passed by reference (arrays and
  structures) or copied in and back (elementary values). The standard FBs (TON, TOF,
  TP, R_TRIG, F_TRIG, CTU, CTD, CTUD, SR, RS) are ours from ``function_blocks.standard``;
  their time base is the scan's dt.
- Cycle time: a VAR_INPUT named ``dt`` (REAL/LREAL seconds, or TIME) receives the scan's
  dt when the block is called from Python (``fb(dt, ...)``); ST callers pass it.
- Watchdog: every loop back-edge (WHILE, REPEAT, FOR) and the entry of a recursive
  FUNCTION check the deadline in ``runtime.WATCHDOG`` (set by the caller, e.g. the ``st``
  program type from its task's ``max_exec_s``): a runaway loop raises
  ``STWatchdogExpired`` instead of hanging the scan.

- METHOD and ACTION (after the FB they belong to) are Python methods ``m_<name>(self, _dt,
  inputs...)``; EXTENDS is class inheritance; ``THIS^`` is ``self``, ``SUPER^()`` the base
  class's body.

Pragmas and attributes are ignored (a note per pragma in ``CompiledUnit.notes``). What is
not supported (pointers, references, PROPERTY/INTERFACE/IMPLEMENTS, UNION, VAR_GLOBAL,
JMP, ...) is an ``STError`` naming file, line, column and construct; docs/ST.md lists them.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
from typing import Any

from blark import transform as tf

from function_blocks.st import types as T
from function_blocks.st.codegen import Scope
from function_blocks.st.errors import STError
from function_blocks.st.model import (
    CYCLE_TIME_INPUT,
    MATH1,
    POINTER_REASON,
    POU,
    Symbol,
    py_attr,
    std_fb_members,
)
from function_blocks.st.parsing import parse
from function_blocks.st.runtime import idiv
from function_blocks.st.types import FBT, ArrayT, Elem, EnumT, Method, StructT, STType

COMPILER_VERSION = "2"

OO_REASON = ("PROPERTY, INTERFACE and IMPLEMENTS are not supported by the softplc ST "
             "compiler (METHOD, ACTION, EXTENDS, THIS^ and SUPER^ are); use a METHOD or the "
             "block's inputs and outputs instead")
_DATE_TYPES = {"DATE": "DATE", "D": "DATE", "TIME_OF_DAY": "TOD", "TOD": "TOD",
               "DATE_AND_TIME": "DT", "DT": "DT"}


class Compiler:
    """One compilation unit: the POUs and types of all given sources.

    ``library`` is how many of the leading ``sources`` are the shipped library: a user
    declaration that reuses one of its names is an error naming both places.
    ``loop_checks=False`` leaves out the watchdog's deadline checks (to measure their
    cost; a block compiled so cannot be stopped mid-scan)."""

    def __init__(self, sources: list[tuple[str, str]], library: int = 0,
                 loop_checks: bool = True) -> None:
        self.sources = sources
        self.library_count = library
        self.loop_checks = loop_checks  # the watchdog's deadline checks (off: benchmarks)
        self.structs: dict[str, StructT] = {}
        self.struct_nodes: dict[str, tuple[Any, str]] = {}
        self.enums: dict[str, EnumT] = {}
        self.aliases: dict[str, tuple[Any, str]] = {}
        self.pous: dict[str, POU] = {}
        self.declared: dict[str, tuple[str, bool, str]] = {}  # lower → (where, library?, kind)
        self.out: list[str] = []
        self.notes: list[str] = []
        self.file = "<st>"
        self.line: int | None = None
        self.column: int | None = None
        self.counter = 0
        self.consts: dict[str, Symbol] = {}  # VAR CONSTANTs of the POU being compiled
        self.in_library = False
        self.last_fb: POU | None = None  # the FB a following METHOD / ACTION belongs to
        self.signed: set[str] = set()

    # --- errors -------------------------------------------------------------------
    def position(self, node: Any) -> tuple[int | None, int | None]:
        meta = getattr(node, "meta", None)
        for src in (meta, node):
            line = getattr(src, "line", None)
            if isinstance(line, int) and line > 0:
                col = getattr(src, "column", None)
                return line, col if isinstance(col, int) and col > 0 else None
        return self.line, self.column

    def error(self, construct: str, reason: str, node: Any = None) -> STError:
        line, col = self.position(node)
        return STError(self.file, line, construct, reason, col)

    def unsupported(self, node: Any, what: str | None = None) -> STError:
        construct = what or type(node).__name__
        return self.error(construct, "not supported by the softplc ST compiler", node)

    def where(self, node: Any) -> str:
        line, col = self.position(node)
        return f"{self.file}:{line}:{col}" if col else f"{self.file}:{line}"

    # --- entry --------------------------------------------------------------------
    def compile(self) -> str:
        trees = [(file, parse(file, text)) for file, text in self.sources]
        for k, (file, tree) in enumerate(trees):
            self.file = file
            self.in_library = k < self.library_count
            self.last_fb = None
            for item in tree.items:
                self.line, self.column = self.position(item)
                self.note_pragmas(item)
                self.collect(item, file)
        for lname, (node, file) in list(self.struct_nodes.items()):
            self.file = file
            self.build_struct(lname, node)
        for pou in self.pous.values():
            self.signature(pou)
        self.out = [
            "# generated by function_blocks.st.compiler - do not edit",
            "import copy as _copy",
            "import math",
            "from function_blocks.base import FunctionBlock, Var",
            "from function_blocks import standard as _std",
            "from function_blocks.st import runtime as _rt",
            "_NAN = _rt.NAN",
            "_sqrt = math.sqrt",
            "_WD = _rt.WATCHDOG",
            "_clock = _rt.clock",
            "",
        ]
        for st in self.structs.values():
            self.file = self.struct_nodes[st.name.lower()][1]
            self.emit_struct(st)
        functions = [p for p in self.pous.values() if p.kind == "FUNCTION"]
        emitted: dict[str, tuple[int, int]] = {}
        for pou in functions:
            self.file = pou.file
            start = len(self.out)
            self.emit_function(pou)
            emitted[pou.name.lower()] = (start, len(self.out))
        if self.loop_checks:
            self.guard_recursion(functions, emitted)
        for pou in self.fb_order():
            self.file = pou.file
            self.emit_fb(pou)
        names = ", ".join(f"{p.name!r}: {self.pyname(p)}" for p in self.pous.values())
        self.out.append(f"POUS = {{{names}}}")
        return "\n".join(self.out) + "\n"

    def note_pragmas(self, item: Any) -> None:
        """Pragmas and attributes have no effect here: one note each (never the text)."""
        seen: set[int] = set()
        for node in _walk(item):
            for tok in getattr(getattr(node, "meta", None), "comments", None) or []:
                if getattr(tok, "type", "") != "PRAGMA" or id(tok) in seen:
                    continue
                seen.add(id(tok))
                words = str(tok).strip("{} \t\r\n").split()
                kind = words[0] if words and words[0].isidentifier() else "pragma"
                self.notes.append(f"{self.file}:{tok.line}:{tok.column}: note: pragma "
                                  f"{{{kind} ...}} ignored (no effect in the softplc runtime)")

    def collect(self, item: Any, file: str) -> None:
        if isinstance(item, tf.DataTypeDeclaration):
            self.collect_type(item.declaration, file)
            return
        if isinstance(item, (tf.Method, tf.Action)):
            what = type(item).__name__.upper()
            if self.last_fb is None:
                raise self.error(what, f"{what} {item.name} belongs to the FUNCTION_BLOCK or "
                                 "PROGRAM before it, and none precedes it in this file", item)
            self.last_fb.methods.append(item)
            return
        if isinstance(item, (tf.Property, tf.Interface)):
            raise self.error(type(item).__name__.upper(), OO_REASON, item)
        base = None
        if isinstance(item, tf.FunctionBlock):
            if item.implements:
                raise self.error("FUNCTION_BLOCK IMPLEMENTS", OO_REASON, item)
            if item.extends:
                if len(item.extends.interfaces) != 1:
                    raise self.error("FUNCTION_BLOCK EXTENDS", "a FUNCTION_BLOCK extends one "
                                     "base block", item)
                base = str(item.extends.interfaces[0])
            kind = "FUNCTION_BLOCK"
        elif isinstance(item, tf.Program):
            kind = "PROGRAM"
        elif isinstance(item, tf.Function):
            if item.access:
                raise self.unsupported(item, "FUNCTION access specifier")
            kind = "FUNCTION"
        elif isinstance(item, tf.GlobalVariableDeclarations):
            raise self.error("VAR_GLOBAL", "global variables are not supported by the softplc "
                             "ST compiler; wire them through the process image instead", item)
        else:
            raise self.unsupported(item, type(item).__name__.upper())
        name = str(item.name)
        self.check_new_name(name, item, kind)
        pou = POU(kind, name, item, file, base=base)
        self.pous[name.lower()] = pou
        self.last_fb = pou if kind != "FUNCTION" else None

    def collect_type(self, decl: Any, file: str) -> None:
        name = str(decl.name)
        if isinstance(decl, tf.StructureTypeDeclaration):
            if decl.extends:
                raise self.error("STRUCT EXTENDS", OO_REASON, decl)
            if decl.indirection:
                raise self.error("POINTER TO STRUCT", POINTER_REASON, decl)
            self.check_new_name(name, decl, "STRUCT")
            self.struct_nodes[name.lower()] = (decl, file)
        elif isinstance(decl, tf.EnumeratedTypeDeclaration):
            self.check_new_name(name, decl, "ENUM")
            self.enums[name.lower()] = self.build_enum(name, decl)
        elif isinstance(decl, (tf.SimpleTypeDeclaration, tf.ArrayTypeDeclaration)):
            if getattr(decl, "extends", None):
                raise self.error("TYPE EXTENDS", OO_REASON, decl)
            if getattr(decl.init, "value", None) is not None:
                raise self.error("TYPE", f"{name}: an initial value in a type declaration is "
                                 "not supported by the softplc ST compiler; give it in each "
                                 "variable's declaration", decl)
            self.check_new_name(name, decl, "TYPE")
            self.aliases[name.lower()] = (decl, file)
        elif isinstance(decl, tf.UnionTypeDeclaration):
            raise self.error("UNION", "unions (several types over one memory) are not "
                             "supported by the softplc ST compiler", decl)
        else:
            what = type(decl).__name__.replace("TypeDeclaration", "").upper()
            raise self.unsupported(decl, f"TYPE {what or 'declaration'}")

    def build_enum(self, name: str, decl: Any) -> EnumT:
        spec = decl.init.spec
        base = T.Elem(str(spec.type_name).upper()) if spec.type_name else T.Elem("INT")
        if not base.is_int:
            raise self.error("ENUM", f"{name}: base type {base} is not an integer type", decl)
        enum = EnumT(name, base)
        nxt = 0
        for ev in spec.values or []:
            vname = str(ev.name).split(".")[-1]
            if ev.value is not None:
                nxt = self.const_int(ev.value)
            lo, hi = base.int_range or (0, 0)
            if not lo <= nxt <= hi:
                raise self.error("ENUM", f"{name}.{vname} = {nxt} is outside {base}", ev)
            if vname.lower() in enum.values:
                raise self.error("ENUM", f"{name}.{vname} is declared twice", ev)
            enum.values[vname.lower()] = (vname, nxt)
            nxt += 1
        if not enum.values:
            raise self.error("ENUM", f"{name} has no values", decl)
        enum.default = next(iter(enum.values.values()))[1]
        if decl.init.value is not None:
            enum.default = self.enum_value(enum, decl.init.value)
        return enum

    def enum_value(self, enum: EnumT, node: Any) -> int:
        """The value of ``node`` (``E.X``, ``X`` or an EnumeratedValue) in ``enum``."""
        text = str(getattr(node, "name", node)) if isinstance(node, tf.EnumeratedValue) \
            else str(node)
        parts = text.replace("#", ".").split(".")
        if len(parts) == 2 and parts[0].lower() != enum.name.lower():
            raise self.error("ENUM", f"{text} is not a value of {enum.name}", node)
        found = enum.values.get(parts[-1].lower())
        if found is None:
            raise self.error("ENUM", f"{enum.name} has no value {parts[-1]}", node)
        return found[1]

    def check_new_name(self, name: str, node: Any, kind: str) -> None:
        low = name.lower()
        here = self.where(node)
        if low in self.declared:
            other, lib, other_kind = self.declared[low]
            if lib and not self.in_library:
                raise self.error("declaration", (
                    f"{kind} {name} has the name of the shipped library's {other_kind} {name} "
                    f"({other}); rename it, or compile without the library "
                    f"('library: false' in the program's configuration, 'softplc st check "
                    f"--no-library')"), node)
            raise self.error("declaration", f"{name} is declared twice (first at {other})",
                             node)
        if name.upper() in std_fb_members() or name.upper() in MATH1:
            raise self.error("declaration", f"{name} is a standard POU name", node)
        self.declared[low] = (here, self.in_library, kind)

    def pyname(self, pou: POU) -> str:
        return ("F_" if pou.kind == "FUNCTION" else "") + pou.name

    # --- types --------------------------------------------------------------------
    def build_struct(self, lname: str, node: Any) -> StructT:
        if lname in self.structs:
            return self.structs[lname]
        st = StructT(str(node.name), f"S_{node.name}")
        self.structs[lname] = st  # recursion guard (a struct containing itself fails below)
        self.consts = {}
        for el in node.declarations:
            self.line, self.column = self.position(el)
            typ, value = self.resolve_decl(el.init, el)
            if typ is st:
                raise self.error("STRUCT", f"{st.name} contains itself", el)
            for dv in el.variables:
                fname = str(dv.variable.name)
                attr = py_attr(fname)
                if fname.lower() in st.fields:
                    raise self.error("STRUCT", f"{st.name}.{fname} is declared twice", el)
                st.fields[fname.lower()] = (attr, typ)
                code = self.initial_value(typ, value, el)
                if code is not None:
                    st.inits[fname.lower()] = code
        return st

    def type_by_name(self, name: str, node: Any) -> STType:
        up = name.upper()
        if up in T.ELEMENTARY:
            return T.Elem("STRING" if up == "WSTRING" else up)
        if up in _DATE_TYPES:
            return T.Elem(_DATE_TYPES[up])
        low = name.lower()
        if low in self.structs:
            return self.structs[low]
        if low in self.struct_nodes:
            return self.build_struct(low, self.struct_nodes[low][0])
        if low in self.enums:
            return self.enums[low]
        if low in self.aliases:
            decl, _ = self.aliases.pop(low)  # a self-referencing alias is then unknown
            typ, _ = self.resolve_decl(decl.init, decl)
            self.aliases[low] = (decl, typ)  # type: ignore[assignment]
            return typ
        if up in std_fb_members():
            return FBT(up, f"_std.{up}", False, std_fb_members()[up])
        pou = self.pous.get(low)
        if pou is not None and pou.kind in ("FUNCTION_BLOCK", "PROGRAM"):
            if pou.fbt is None:
                pou.fbt = FBT(pou.name, pou.name, True)
            return pou.fbt
        if pou is not None:
            raise self.error("type", f"{name} is a FUNCTION, not a type", node)
        raise self.error("type", f"unknown type {name}", node)

    def resolve_decl(self, init: Any, node: Any) -> tuple[STType, Any]:
        """(type, initial value node or None) of a declaration's ``init``."""
        if isinstance(init, tf.TypeInitialization):
            spec = init.spec
            if isinstance(spec, tf.IndirectSimpleSpecification):
                if spec.indirection is not None and spec.indirection.is_indirect:
                    raise self.error("POINTER/REFERENCE", POINTER_REASON, node)
                spec = spec.type
            typ = spec.type
            if isinstance(typ, tf.StringTypeSpecification):
                return self.string_type(typ), init.value
            return self.type_by_name(str(typ), node), init.value
        if isinstance(init, tf.StringTypeInitialization):
            return self.string_type(getattr(init, "spec", None)), getattr(init, "value", None)
        if isinstance(init, tf.ArrayTypeInitialization):
            if init.indirection is not None and init.indirection.is_indirect:
                raise self.error("POINTER TO ARRAY", POINTER_REASON, node)
            return self.array_type(init.spec, node), init.value
        if isinstance(init, tf.InitializedStructure):
            return self.type_by_name(str(init.name), node), init.init
        if isinstance(init, tf.EnumeratedTypeInitialization):
            raise self.error("ENUM", "an anonymous enumeration in a declaration is not "
                             "supported; declare it as TYPE ... END_TYPE", node)
        if isinstance(init, tf.SubrangeTypeInitialization):
            raise self.unsupported(node, "subrange type")
        raise self.unsupported(node, type(init).__name__)

    def array_type(self, spec: Any, node: Any) -> ArrayT:
        dims = []
        for sr in spec.subranges:
            if not isinstance(sr, tf.PartialSubrange):
                raise self.unsupported(node, "ARRAY[*]")
            lo, hi = self.const_int(sr.start), self.const_int(sr.stop)
            if hi < lo:
                raise self.error("ARRAY", f"empty range {lo}..{hi}", node)
            dims.append((lo, hi))
        et = spec.type
        elem: STType
        if isinstance(et, tf.ArraySpecification):
            elem = self.array_type(et, node)
        elif isinstance(et, tf.DataType):
            if et.indirection is not None and et.indirection.is_indirect:
                raise self.error("ARRAY OF POINTER", POINTER_REASON, node)
            tn = et.type_name
            elem = self.string_type(tn) if isinstance(tn, tf.StringTypeSpecification) else \
                self.type_by_name(str(tn), node)
        elif isinstance(et, tf.StringTypeSpecification):
            elem = self.string_type(et)
        else:
            raise self.unsupported(node, f"ARRAY OF {type(et).__name__}")
        return ArrayT(dims, elem)

    def string_type(self, spec: Any) -> Elem:
        """STRING or STRING(n) / STRING[n] (a store keeps at most n characters)."""
        length = getattr(spec, "length", None)
        if length is None:
            return T.STRING
        expr = getattr(length, "length", length)
        expr = getattr(expr, "expr", None) or getattr(expr, "expression", None) or expr
        n = self.const_int(expr)
        if n < 1:
            raise self.error("STRING", f"length {n} must be at least 1", spec)
        return T.Elem("STRING", n)

    # --- constants ----------------------------------------------------------------
    def const_int(self, expr: Any) -> int:
        value, typ = self.const_expr(expr)
        if not isinstance(value, int) or isinstance(value, bool) or \
                not (isinstance(typ, Elem) and typ.is_int):
            raise self.error("constant", f"{expr} is not a constant integer", expr)
        return value

    def const_value(self, expr: Any) -> Any:
        return self.const_expr(expr)[0]

    def const_expr(self, expr: Any) -> tuple[Any, STType]:
        """(value, type) of a constant expression: literals, VAR CONSTANTs, enum values,
        + - * / and unary minus."""
        if isinstance(expr, tf.Literal):
            _, value, typ = self.literal(expr)
            return value, typ
        if isinstance(expr, tf.EnumeratedValue):
            return self.const_name(str(expr.name), expr)
        if isinstance(expr, tf.SimpleVariable):
            return self.const_name(str(expr.name), expr)
        if isinstance(expr, tf.MultiElementVariable) and len(expr.elements) == 1 and \
                isinstance(expr.elements[0], tf.FieldSelector):
            return self.const_name(f"{expr.name.name}.{expr.elements[0].field.name}", expr)
        if isinstance(expr, tf.ParenthesizedExpression):
            return self.const_expr(expr.expr)
        if isinstance(expr, tf.UnaryOperation) and str(expr.op) in "-+":
            v, t = self.const_expr(expr.expr)
            if not isinstance(t, Elem) or not (t.is_num or t.is_time):
                raise self.error("constant", f"{expr} is not a number", expr)
            return (-v if str(expr.op) == "-" else v), t
        if isinstance(expr, tf.BinaryOperation) and str(expr.op) in ("+", "-", "*", "/"):
            return self.const_binary(expr)
        raise self.error("constant", f"{expr} is not a constant expression", expr)

    def const_binary(self, expr: Any) -> tuple[Any, STType]:
        (a, ta), (b, tb) = self.const_expr(expr.left), self.const_expr(expr.right)
        if not (isinstance(ta, Elem) and isinstance(tb, Elem) and ta.is_num and tb.is_num):
            raise self.error("constant", f"{expr} is not a numeric constant", expr)
        op = str(expr.op)
        typ = T.common_numeric(ta, tb)
        if op == "+":
            return a + b, typ
        if op == "-":
            return a - b, typ
        if op == "*":
            return a * b, typ
        if typ.is_int:
            if b == 0:
                raise self.error("constant", "division by zero", expr)
            return idiv(a, b), typ
        return (a / b if b else float("nan")), typ

    def const_name(self, text: str, node: Any) -> tuple[Any, STType]:
        parts = text.split(".")
        if len(parts) == 1:
            sym = self.consts.get(text.lower())
            if sym is not None:
                return sym.const_value, sym.type
            found = self.bare_enum_value(text)
            if found is not None:
                return found[1], found[0]
            raise self.error("constant", f"{text} is not a constant", node)
        enum = self.enums.get(parts[0].lower())
        if enum is None or len(parts) != 2:
            raise self.error("constant", f"{text} is not a constant", node)
        return self.enum_value(enum, text), enum

    def bare_enum_value(self, name: str) -> tuple[EnumT, int] | None:
        """An unqualified enum value (``Running`` for ``E_State.Running``), if unique."""
        hits = [(e, e.values[name.lower()][1]) for e in self.enums.values()
                if name.lower() in e.values]
        return hits[0] if len(hits) == 1 else None

    # --- declarations -------------------------------------------------------------
    def declarations(self, pou: POU) -> list[tuple[str, Symbol, Any, bool]]:
        """(section, symbol, initial value node, retain) of every declared variable."""
        return self.block_declarations(pou.node.declarations, pou.name)

    def block_declarations(self, declared: list[Any], owner: str
                           ) -> list[tuple[str, Symbol, Any, bool]]:
        out = []
        self.consts = {}

        def is_const(block: Any) -> bool:
            return "CONSTANT" in str(getattr(block, "attrs", None) or "").upper()

        # constants first: array bounds may use a constant declared further down
        blocks = sorted(declared or [], key=lambda b: not is_const(b))
        attrs_seen: dict[str, str] = {}
        for block in blocks:
            self.line, self.column = self.position(block)
            section = self.section(block)
            flags = str(getattr(block, "attrs", None) or "").upper()
            retain = "RETAIN" in flags or "PERSISTENT" in flags
            for item in block.items:
                self.line, self.column = self.position(item)
                typ, names, init = self.declared_item(item)
                for name in names:
                    attr = py_attr(name)
                    if attr.lower() in attrs_seen:
                        raise self.error("declaration", f"{name} is declared twice in "
                                         f"{owner} (first at {attrs_seen[attr.lower()]})",
                                         item)
                    attrs_seen[attr.lower()] = self.where(item)
                    if section == "CONSTANT":
                        sym = self.constant(name, typ, init, item)
                        self.consts[name.lower()] = sym
                    else:
                        sym = Symbol(name, typ, f"self.{attr}", section)
                    out.append((section, sym, init, retain))
        return out

    def section(self, block: Any) -> str:
        flags = str(getattr(block, "attrs", None) or "").upper()
        if isinstance(block, tf.InputDeclarations):
            return "VAR_INPUT"
        if isinstance(block, tf.OutputDeclarations):
            return "VAR_OUTPUT"
        if isinstance(block, tf.InputOutputDeclarations):
            return "VAR_IN_OUT"
        if isinstance(block, (tf.VariableDeclarations, tf.FunctionVariableDeclarations)):
            return "CONSTANT" if "CONSTANT" in flags else "VAR"
        if isinstance(block, tf.TemporaryVariableDeclarations):
            return "TEMP"
        if isinstance(block, tf.ExternalVariableDeclarations):
            raise self.error("VAR_EXTERNAL", "global variables are not supported by the "
                             "softplc ST compiler; wire them through the process image", block)
        raise self.unsupported(block, block.block_header)

    def declared_item(self, item: Any) -> tuple[STType, list[str], Any]:
        """(type, names, initial value node) of one declaration line."""
        if isinstance(item, tf.FunctionBlockNameDeclaration):
            return (self.type_by_name(str(item.spec), item), [str(v) for v in item.variables],
                    item.init)
        if isinstance(item, tf.FunctionBlockInvocationDeclaration):
            raise self.unsupported(item, "FB instance with constructor arguments")
        if isinstance(item, tf.EdgeDeclaration):
            raise self.unsupported(item, "R_EDGE/F_EDGE declaration (use R_TRIG/F_TRIG)")
        if isinstance(item, (tf.VariableOneInitDeclaration, tf.ArrayVariableInitDeclaration,
                             tf.StructuredVariableInitDeclaration)):
            typ, value = self.resolve_decl(item.init, item)
            for dv in item.variables:
                if dv.location is not None:
                    raise self.unsupported(item, "AT located variable (map the variable "
                                           "through the program's inputs/outputs)")
            return typ, [str(dv.variable.name) for dv in item.variables], value
        raise self.unsupported(item, type(item).__name__)

    def constant(self, name: str, typ: STType, init: Any, item: Any) -> Symbol:
        if init is None:
            raise self.error("VAR CONSTANT", f"{name} needs a value", item)
        if isinstance(typ, EnumT):
            value: Any = self.enum_value(typ, _enum_text(init))
        elif isinstance(typ, Elem):
            value, vt = self.const_expr(init)
            value = self.check_scalar(typ, value, vt, init)
        else:
            raise self.unsupported(item, f"VAR CONSTANT of type {typ}")
        return Symbol(name, typ, repr(value), "CONSTANT", value)

    def check_scalar(self, typ: Elem, value: Any, vt: STType, node: Any) -> Any:
        """``value`` (of type ``vt``) as an initial value of ``typ``, or an error."""
        if not isinstance(vt, Elem):
            raise self.error("initial value", f"a {vt} value cannot initialise a {typ}", node)
        if typ.is_real and vt.is_num:
            return float(value)
        if typ.is_int and vt.is_int:
            lo, hi = typ.int_range or (0, 0)
            if not lo <= value <= hi:
                raise self.error("initial value", f"{value} is outside {typ} ({lo}..{hi})",
                                 node)
            return value
        if typ.is_bool and vt.is_bool:
            return bool(value)
        if typ.is_string and vt.is_string:
            if typ.length is not None and len(value) > typ.length:
                raise self.error("initial value", f"{value!r} is longer than "
                                 f"STRING({typ.length})", node)
            return str(value)
        if typ.name == vt.name:  # TIME, LTIME, DATE, TOD, DT
            return value
        raise self.error("initial value", f"a {vt} value cannot initialise a {typ}", node)

    def initial_value(self, typ: STType, init: Any, node: Any) -> str | None:
        """Python code of the initial value ``init`` (a syntax-tree node) for a variable of
        type ``typ``; None when there is none (the type's default)."""
        if init is None:
            return None
        if isinstance(typ, Elem):
            value, vt = self.const_expr(init)
            return repr(self.check_scalar(typ, value, vt, init))
        if isinstance(typ, EnumT):
            return repr(self.enum_value(typ, _enum_text(init)))
        if isinstance(typ, ArrayT):
            if not isinstance(init, tf.ArrayInitialization):
                raise self.error("initial value", f"an array needs [..] values, not {init}",
                                 node)
            return self.array_init(typ, init, node)
        if isinstance(typ, StructT):
            return f"{typ.pyname}({self.struct_args(typ, init, node)})"
        raise self.error("initial value", f"an instance of {typ} takes (input := ..) values",
                         node)

    def struct_args(self, typ: StructT, init: Any, node: Any) -> str:
        if not isinstance(init, tf.StructureInitialization):
            raise self.error("initial value", f"a {typ} needs (member := ..) values", node)
        args = []
        for el in init.elements:
            if el.name is None:
                raise self.error("initial value", f"{typ}: members must be named", el)
            f = typ.fields.get(str(el.name).lower())
            if f is None:
                raise self.error("initial value", f"{typ} has no member {el.name}", el)
            args.append(f"{f[0]}={self.initial_value(f[1], el.value, el)}")
        return ", ".join(args)

    def fb_init(self, typ: FBT, init: Any, node: Any) -> dict[str, str]:
        """``inst : FB := (input := value, ...)``: input name → Python code of the value."""
        if not isinstance(init, tf.StructureInitialization):
            raise self.error("initial value", f"an instance of {typ} takes (input := ..)",
                             node)
        values = {}
        for el in init.elements:
            m = typ.members.get(str(el.name).lower()) if el.name is not None else None
            if m is None or m[2] != "VAR_INPUT":
                raise self.error("initial value", f"{typ} has no input {el.name}", el)
            mtype = m[1]
            if mtype == T.TIME_S:  # a standard block's seconds
                value, vt = self.const_expr(el.value)
                ms = self.check_scalar(T.TIME, value, vt, el)
                values[m[0]] = repr(ms / 1000.0)
            elif isinstance(mtype, (Elem, EnumT)):
                code = self.initial_value(mtype, el.value, el)
                assert code is not None
                values[m[0]] = code
            else:
                raise self.error("initial value", f"{typ}.{el.name} is {mtype}: give its "
                                 f"initial value in {typ}'s own declaration", el)
        return values

    def signature(self, pou: POU) -> None:
        if pou.name.lower() in self.signed:
            return
        self.signed.add(pou.name.lower())
        self.file = pou.file
        decls = self.declarations(pou)
        if pou.kind == "FUNCTION":
            self.function_signature(pou, decls)
            return
        if pou.fbt is None:
            pou.fbt = FBT(pou.name, pou.name, True)
        if pou.base is not None:
            self.inherit(pou)
        for sec, sym, _, _ in decls:
            if sec in ("VAR_INPUT", "VAR_OUTPUT", "VAR", "VAR_IN_OUT"):
                low = sym.name.lower()
                if pou.base is not None and low in pou.fbt.members:
                    raise self.error("declaration", f"{sym.name} is declared in the base "
                                     f"block {pou.base} already", pou.node)
                pou.fbt.members[low] = (py_attr(sym.name), sym.type, sec)
        for node in pou.methods:
            self.method_signature(pou, node)

    def function_signature(self, pou: POU, decls: list[tuple[str, Symbol, Any, bool]]) -> None:
        pou.return_type = self.return_type(pou.node, pou.name)
        if pou.return_type is None:
            raise self.error("FUNCTION", f"{pou.name} needs a return type", pou.node)
        pou.params = [(s.name, s.type, sec) for sec, s, _, _ in decls
                      if sec in ("VAR_INPUT", "VAR_IN_OUT", "VAR_OUTPUT")]
        for sec, sym, init, _ in decls:
            if sec == "VAR_INPUT" and init is not None:
                code = self.initial_value(sym.type, init, sym)
                assert code is not None
                pou.defaults[sym.name.lower()] = code

    def inherit(self, pou: POU) -> None:
        """EXTENDS: the base block's variables and methods become the block's own."""
        assert pou.base is not None and pou.fbt is not None
        base = self.pous.get(pou.base.lower())
        if base is None or base.kind != "FUNCTION_BLOCK" or base is pou:
            raise self.error("EXTENDS", f"{pou.base} is not a FUNCTION_BLOCK of the "
                             "sources", pou.node)
        self.signature(base)
        self.file = pou.file
        assert base.fbt is not None
        pou.fbt.base = base.fbt
        pou.fbt.members.update(base.fbt.members)
        pou.fbt.methods.update(base.fbt.methods)
        self.declarations(pou)  # this block's constants again

    def method_signature(self, pou: POU, node: Any) -> None:
        assert pou.fbt is not None
        self.line, self.column = self.position(node)
        name = str(node.name)
        params = []
        if isinstance(node, tf.Method):
            for sec, sym, _, _ in self.block_declarations(node.declarations, name):
                if sec in ("VAR_OUTPUT", "VAR_IN_OUT"):
                    raise self.unsupported(node, f"METHOD with {sec}")
                if sec == "VAR_INPUT":
                    params.append((sym.name, sym.type))
        low = name.lower()
        own = pou.fbt.methods.get(low)
        if low in pou.fbt.members or (own is not None and own.owner == pou.name):
            raise self.error("declaration", f"{name} is declared twice in {pou.name}", node)
        returns = self.return_type(node, name) if isinstance(node, tf.Method) else None
        pou.fbt.methods[low] = Method(name, f"m_{name}", pou.name, returns, params)

    def return_type(self, node: Any, name: str) -> STType | None:
        rt = node.return_type
        if rt is None:
            return None
        if isinstance(rt, tf.TypeInitialization):
            rt = rt.spec
        if isinstance(rt, tf.IndirectSimpleSpecification):
            if rt.indirection is not None and rt.indirection.is_indirect:
                raise self.error("POINTER/REFERENCE", POINTER_REASON, node)
            rt = rt.type
        return self.type_by_name(str(rt.type), node)

    def fb_order(self) -> list[POU]:
        """FB classes in dependency order (a nested instance's class first)."""
        done: list[POU] = []
        state: dict[str, int] = {}

        def visit(pou: POU) -> None:
            low = pou.name.lower()
            if state.get(low) == 2:
                return
            if state.get(low) == 1:
                raise STError(pou.file, self.position(pou.node)[0], "FUNCTION_BLOCK",
                              f"{pou.name} contains an instance of itself (recursion)",
                              self.position(pou.node)[1])
            state[low] = 1
            if pou.base is not None:
                visit(self.pous[pou.base.lower()])
            for _, typ, sec in (pou.fbt.members.values() if pou.fbt else ()):
                if sec == "VAR_IN_OUT":
                    continue
                for t in _contained(typ):
                    if isinstance(t, FBT) and t.st:
                        visit(self.pous[t.name.lower()])
            state[low] = 2
            done.append(pou)

        for pou in self.pous.values():
            if pou.kind != "FUNCTION":
                visit(pou)
        return done

    def guard_recursion(self, functions: list[POU], emitted: dict[str, tuple[int, int]]) -> None:
        """A FUNCTION on a call cycle checks the watchdog's deadline at its entry."""
        graph = {p.name.lower(): {c for c in p.calls if c in emitted} for p in functions}
        for name in graph:
            seen, todo = set(), list(graph[name])
            while todo:
                c = todo.pop()
                if c not in seen:
                    seen.add(c)
                    todo.extend(graph.get(c, ()))
            if name in seen:
                start, _ = emitted[name]
                pou = self.pous[name]
                line, _ = self.position(pou.node)
                self.out.insert(start + 2, f"    if _clock() > _WD.deadline: "
                                f"_rt.watchdog_expired({pou.file!r}, {line}, "
                                f"'recursive call of {pou.name}')")
                shift = 1
                for k, (s, e) in list(emitted.items()):
                    if s > start:
                        emitted[k] = (s + shift, e + shift)

    # --- emitting declarations ------------------------------------------------------
    def emit_struct(self, st: StructT) -> None:
        attrs = [a for a, _ in st.fields.values()]
        slots = ", ".join(repr(a) for a in attrs)
        params = []
        body = []
        for low, (attr, typ) in st.fields.items():
            init = st.inits.get(low)
            if isinstance(typ, (Elem, EnumT)):
                params.append(f"{attr}={init or self.default_value(typ)}")
                body.append(f"        self.{attr} = {attr}")
            else:
                params.append(f"{attr}=None")
                body.append(f"        self.{attr} = ({init or self.default_value(typ)}) "
                            f"if {attr} is None else {attr}")
        self.out.append(f"class {st.pyname}:")
        self.out.append(f"    __slots__ = ({slots},)")
        self.out.append(f"    def __init__(self, {', '.join(params)}):")
        self.out.extend(body)
        self.out.append("    def _copy(self):")
        self.out.append(f"        o = {st.pyname}.__new__({st.pyname})")
        for attr, typ in st.fields.values():
            self.out.append(f"        o.{attr} = {self.copy_code(f'self.{attr}', typ)}")
        self.out.append("        return o")
        self.out.append("    __copy__ = _copy")
        self.out.append("    def __deepcopy__(self, memo):")
        self.out.append("        return self._copy()")
        self.out.append("    def __eq__(self, other):")
        self.out.append(f"        return isinstance(other, {st.pyname}) and all(")
        self.out.append("            getattr(self, n) == getattr(other, n)")
        self.out.append("            for n in self.__slots__)")
        self.out.append("    def __repr__(self):")
        self.out.append(f"        return '{st.name}(' + ', '.join(")
        self.out.append("            f'{n}={getattr(self, n)!r}' for n in self.__slots__) + ')'")
        self.out.append("")

    def default_value(self, typ: STType, init_code: str | None = None) -> str:
        if init_code is not None:
            return init_code
        if isinstance(typ, Elem):
            return typ.default_code()
        if isinstance(typ, EnumT):
            return repr(typ.default)
        if isinstance(typ, StructT):
            return f"{typ.pyname}()"
        if isinstance(typ, FBT):
            return f"{typ.pyname}()"
        return self.array_new(typ)

    def array_new(self, typ: ArrayT) -> str:
        def level(k: int) -> str:
            lo, hi = typ.dims[k]
            n = hi - lo + 1
            if k == len(typ.dims) - 1:
                elem = typ.elem
                if isinstance(elem, (Elem, EnumT)):
                    return f"[{self.default_value(elem)}] * {n}"
                return f"[{self.default_value(elem)} for _ in range({n})]"
            return f"[{level(k + 1)} for _ in range({n})]"

        return level(0)

    def copy_code(self, code: str, typ: STType) -> str:
        if isinstance(typ, (Elem, EnumT)):
            return code
        if isinstance(typ, StructT):
            return f"{code}._copy()"
        if isinstance(typ, ArrayT):
            if len(typ.dims) == 1 and isinstance(typ.elem, (Elem, EnumT)):
                return f"list({code})"
            return f"_copy.deepcopy({code})"
        raise self.error("assignment", f"an instance of {typ} cannot be assigned (copied)")

    def array_init(self, typ: ArrayT, init: Any, node: Any) -> str:
        """``[1, 2, 3(0)]`` → Python code of the nested lists (row-major, the rest default)."""
        sizes = [hi - lo + 1 for lo, hi in typ.dims]
        n = 1
        for s in sizes:
            n *= s
        values: list[str] = []

        def flatten(ai: Any) -> None:  # blark nests "1, 2, 3" as [1, (2, 3)]
            for el in ai.elements:
                count = 1 if el.count is None else self.const_int(el.count)
                if isinstance(el.element, tf.ArrayInitialization):
                    for _ in range(count):
                        flatten(el.element)
                    continue
                code = self.initial_value(typ.elem, el.element, el) if el.element is not None \
                    else None
                values.extend([code or self.default_value(typ.elem)] * count)

        flatten(init)
        if len(values) > n:
            raise self.error("ARRAY", f"{len(values)} initial values for {n} elements", node)
        default = self.default_value(typ.elem)
        values.extend([default] * (n - len(values)))

        def nest(k: int, flat: list[str]) -> str:
            if k == len(sizes) - 1:
                return "[" + ", ".join(flat) + "]"
            step = len(flat) // sizes[k]
            return "[" + ", ".join(nest(k + 1, flat[i * step:(i + 1) * step])
                                   for i in range(sizes[k])) + "]"

        return nest(0, values)

    def emit_fb(self, pou: POU) -> None:
        decls = self.declarations(pou)
        helpers: list[str] = []
        sections: dict[str, list[str]] = {"VAR_INPUT": [], "VAR_OUTPUT": [], "VAR": []}
        temps: list[tuple[Symbol, Any]] = []
        for sec, sym, init, retain in decls:
            if sec == "CONSTANT":
                continue
            if sec == "TEMP":
                temps.append((sym, init))
                continue
            self.line, self.column = self.position(init) if init is not None else \
                (self.line, self.column)
            var = self.member_var(pou, sym, init, retain, helpers)
            sections["VAR_INPUT" if sec == "VAR_IN_OUT" else sec].append(
                f"        {py_attr(sym.name)!r}: {var},")
        self.out.extend(helpers)
        doc = f"{pou.kind} {pou.name}, compiled from {self.file}."
        self.out.append(f"class {pou.name}({pou.base or 'FunctionBlock'}):")
        self.out.append(f"    {doc!r}")
        self.out.append(f"    ST_FILE = {self.file!r}")
        self.out.append(f"    ST_KIND = {pou.kind!r}")
        for sec, lines in sections.items():
            self.out.append(f"    {sec} = {{")
            self.out.extend(lines)
            self.out.append("    }")
        body = self.body(pou, decls, temps)
        dt_set = None
        for sec, sym, _, _ in decls:
            if sec == "VAR_INPUT" and sym.name == CYCLE_TIME_INPUT and isinstance(sym.type, Elem):
                if sym.type.is_real:
                    dt_set = f"self.{CYCLE_TIME_INPUT} = _dt"
                elif sym.type.name == "TIME":
                    dt_set = f"self.{CYCLE_TIME_INPUT} = round(_dt * 1000.0)"
        self.out.append("    def execute(self, _dt):")
        if dt_set:
            self.out.append(f"        {dt_set}")
        self.out.extend("        " + ln for ln in body)
        self.out.append("    def _scan(self, _dt):")
        self.out.extend("        " + ln for ln in body)
        for node in pou.methods:
            self.emit_method(pou, node)
        self.out.append("")

    def member_symbols(self, pou: POU, scope: Scope) -> None:
        """The block's own and inherited variables, visible in its body and methods."""
        assert pou.fbt is not None
        for low, (attr, typ, sec) in pou.fbt.members.items():
            scope.add(Symbol(low, typ, f"self.{attr}", sec))

    def emit_method(self, pou: POU, node: Any) -> None:
        """A METHOD (ACTION) as a Python method ``m_<name>(self, _dt, inputs...)``."""
        assert pou.fbt is not None
        sig = pou.fbt.methods[str(node.name).lower()]
        decls = self.block_declarations(getattr(node, "declarations", None) or [], sig.name)
        scope = Scope(self, pou)
        self.member_symbols(pou, scope)
        for sec, s, _, _ in decls:
            if sec == "CONSTANT":
                scope.add(s)
        params = []
        for name, typ in sig.params:
            params.append(f"v_{py_attr(name)}")
            scope.add(Symbol(name, typ, f"v_{py_attr(name)}", "VAR_INPUT"))
        lines = []
        if sig.returns is not None:
            scope.add(Symbol(sig.name, sig.returns, "_ret", "RETURN"))
            lines.append(f"_ret = {self.default_value(sig.returns)}")
        else:
            lines.append("_ret = None")
        scope.return_code = "_ret"
        temps = [(s, init) for sec, s, init, _ in decls if sec in ("VAR", "TEMP")]
        lines += self.temp_lines(scope, temps)
        body = scope.statements(node.body)
        lines += scope.prologue() + body
        lines.append("return _ret")
        self.out.append(f"    def {sig.pyname}(self, _dt{''.join(', ' + p for p in params)}):")
        self.out.extend("        " + ln for ln in lines)

    def member_var(self, pou: POU, sym: Symbol, init: Any, retain: bool,
                   helpers: list[str]) -> str:
        """The ``Var(...)`` declaring one member of an FB class (helper classes for arrays
        and initialised structures go to ``helpers``)."""
        typ = sym.type
        ret = ", retain=True" if retain else ""
        if isinstance(typ, Elem):
            code = self.initial_value(typ, init, sym) or typ.default_code()
            return f"Var({typ.py_type()}, {code}{ret})"
        if isinstance(typ, EnumT):
            code = self.initial_value(typ, init, sym) or repr(typ.default)
            return f"Var(int, {code}{ret})"
        if isinstance(typ, FBT):
            if init is None:
                return f"Var({typ.pyname})"
            values = self.fb_init(typ, init, sym)
            kw = ", ".join(f"{k!r}: {v}" for k, v in values.items())
            return f"Var({typ.pyname}, {{{kw}}})"
        if isinstance(typ, StructT):
            scode = self.initial_value(typ, init, sym)
            return f"Var({typ.pyname}{', ' + scode if scode else ''}{ret})"
        init_code = self.initial_value(typ, init, sym)
        cname = f"_A_{pou.name}_{py_attr(sym.name)}"
        helpers.append(f"class {cname}(list):")
        helpers.append("    def __init__(self, *values):")
        helpers.append("        list.__init__(self, *values) if values else "
                       f"list.__init__(self, {init_code or self.array_new(typ)})")
        return f"Var({cname}{ret})"

    def emit_function(self, pou: POU) -> None:
        decls = self.declarations(pou)
        params = [s for sec, s, _, _ in decls if sec in ("VAR_INPUT", "VAR_IN_OUT")]
        outs = [s for sec, s, _, _ in decls if sec in ("VAR_IN_OUT", "VAR_OUTPUT")]
        args = ", ".join(f"v_{py_attr(s.name)}" for s in params)
        self.out.append(f"def {self.pyname(pou)}({args}):")
        self.out.append(f"    {('FUNCTION ' + pou.name + ', compiled from ' + self.file)!r}")
        assert pou.return_type is not None
        temps = [(s, init) for sec, s, init, _ in decls if sec in ("VAR", "TEMP", "VAR_OUTPUT")]
        scope = Scope(self, pou)
        for s in params:
            scope.add(Symbol(s.name, s.type, f"v_{py_attr(s.name)}", "VAR_INPUT"))
        for sec, s, _, _ in decls:
            if sec == "CONSTANT":
                scope.add(s)
        scope.add(Symbol(pou.name, pou.return_type, "_ret", "RETURN"))
        ret = "_ret" if not outs else \
            "(_ret, " + ", ".join(f"v_{py_attr(s.name)}" for s in outs) + ")"
        scope.return_code = ret
        lines = [f"_ret = {self.default_value(pou.return_type)}"]
        lines += self.temp_lines(scope, temps)
        body = scope.statements(pou.node.body)
        lines += scope.prologue() + body
        lines.append(f"return {ret}")
        pou.calls = scope.calls
        self.out.extend("    " + ln for ln in lines)
        self.out.append(f"{self.pyname(pou)}.ST_FILE = {self.file!r}")
        self.out.append(f"{self.pyname(pou)}.ST_KIND = 'FUNCTION'")
        self.out.append("")

    def temp_lines(self, scope: Scope, temps: list[tuple[Symbol, Any]]) -> list[str]:
        lines = []
        for s, init in temps:
            if isinstance(s.type, FBT):
                raise self.unsupported(init, "FB instance in VAR_TEMP or a FUNCTION")
            code = f"v_{py_attr(s.name)}"
            scope.add(Symbol(s.name, s.type, code, "TEMP"))
            value = self.initial_value(s.type, init, s) or self.default_value(s.type)
            lines.append(f"{code} = {value}")
        return lines

    def body(self, pou: POU, decls: list, temps: list[tuple[Symbol, Any]]) -> list[str]:
        scope = Scope(self, pou)
        if pou.base is not None:
            self.member_symbols(pou, scope)
        for sec, sym, _, _ in decls:
            if sec != "TEMP":
                scope.add(sym)
        lines = self.temp_lines(scope, temps)
        body = scope.statements(pou.node.body)
        lines += scope.prologue() + body
        return lines or ["pass"]

    # --- literals -------------------------------------------------------------------
    def literal(self, lit: Any) -> tuple[str, Any, STType]:
        """(python code, value, type) of a literal."""
        v: Any
        if isinstance(lit, tf.Boolean):
            v = str(lit.value).lower() in ("1", "true")
            return repr(v), v, T.BOOL
        if isinstance(lit, (tf.Integer, tf.BitString)):
            return self.int_literal(lit)
        if isinstance(lit, tf.Real):
            v = float(str(lit.value).replace("_", ""))
            tn = str(lit.type_name).upper() if lit.type_name else None
            if tn is not None and tn not in T.REAL_TYPES:
                raise self.error("literal", f"{tn}#{lit.value}: not a real type", lit)
            return repr(v), v, T.Elem(tn) if tn else T.ANY_REAL
        if isinstance(lit, tf.String):
            raw = str(lit.value)
            v = _unescape(raw[1:-1])
            return repr(v), v, T.STRING
        if isinstance(lit, (tf.Duration, tf.Lduration)):
            return self.duration(lit)
        if isinstance(lit, (tf.Date, tf.TimeOfDay, tf.DateTime)):
            return self.date_literal(lit)
        raise self.unsupported(lit, f"literal {type(lit).__name__}")

    def int_literal(self, lit: Any) -> tuple[str, Any, STType]:
        text = str(lit.value).replace("_", "")
        v = int(text, lit.base)
        tn = str(lit.type_name).upper() if lit.type_name else None
        if tn in T.REAL_TYPES:
            return repr(float(v)), float(v), T.Elem(tn)
        if tn == "BOOL":
            if v not in (0, 1):
                raise self.error("literal", f"BOOL#{text} must be 0 or 1", lit)
            return repr(bool(v)), bool(v), T.BOOL
        if tn is None:
            return repr(v), v, T.ANY_INT
        typ = T.Elem(tn)
        rng = typ.int_range
        if rng is None:
            raise self.error("literal", f"{tn}#{text}: {tn} is not an integer type", lit)
        if not rng[0] <= v <= rng[1]:
            raise self.error("literal", f"{tn}#{text} is outside {tn} ({rng[0]}..{rng[1]})",
                             lit)
        return repr(v), v, typ

    def duration(self, lit: Any) -> tuple[str, Any, STType]:
        """TIME literal → integer ms, LTIME → integer ns (exact; no float on the way)."""
        from fractions import Fraction

        ns_per = {"days": 86_400 * 10**9, "hours": 3_600 * 10**9, "minutes": 60 * 10**9,
                  "seconds": 10**9, "milliseconds": 10**6, "microseconds": 10**3,
                  "nanoseconds": 1}
        total = Fraction(0)
        for attr, scale in ns_per.items():
            tok = getattr(lit, attr, None)
            if tok is not None:
                total += Fraction(str(tok).replace("_", "")) * scale
        typ = T.LTIME if isinstance(lit, tf.Lduration) else T.TIME
        unit = T.TIME_UNIT_NS[typ.name]
        value = total / unit
        if value.denominator != 1:
            raise self.error("literal", f"{lit}: TIME has a resolution of 1 ms (as on CODESYS "
                             "and TwinCAT); use LTIME for finer durations", lit)
        v = int(value)
        v = -v if lit.negative else v
        return repr(v), v, typ

    def date_literal(self, lit: Any) -> tuple[str, Any, STType]:
        """DATE, DT → seconds since 1970-01-01; TOD → milliseconds since midnight."""
        from fractions import Fraction

        def tod_ms(t: Any) -> int:
            sec = Fraction(str(t.second)) if t.second is not None else Fraction(0)
            return int((int(str(t.hour)) * 3600 + int(str(t.minute)) * 60 + sec) * 1000)

        def date_s(d: Any) -> int:
            day = _dt.date(int(str(d.year)), int(str(d.month)), int(str(d.day or 1)))
            return (day - _dt.date(1970, 1, 1)).days * 86400

        try:
            if isinstance(lit, tf.Date):
                v, name = date_s(lit), "DATE"
            elif isinstance(lit, tf.TimeOfDay):
                v, name = tod_ms(lit), "TOD"
            else:
                v, name = date_s(lit.date) + tod_ms(lit.time) // 1000, "DT"
        except ValueError as exc:
            raise self.error("literal", f"{lit}: {exc}", lit) from exc
        return repr(v), v, T.Elem(name)

    def new_temp(self, stem: str) -> str:
        self.counter += 1
        return f"_{stem}{self.counter}"


def _walk(node: Any) -> Any:
    """Every syntax-tree node (blark's dataclasses) under ``node``, ``node`` first."""
    todo = [node]
    while todo:
        n = todo.pop()
        if dataclasses.is_dataclass(n) and not isinstance(n, type):
            yield n
            todo.extend(getattr(n, f.name) for f in dataclasses.fields(n) if f.name != "meta")
        elif isinstance(n, (list, tuple)):
            todo.extend(n)


def _enum_text(node: Any) -> str:
    if isinstance(node, tf.MultiElementVariable) and len(node.elements) == 1:
        return f"{node.name.name}.{node.elements[0].field.name}"
    if isinstance(node, tf.SimpleVariable):
        return str(node.name)
    return str(node)


def _contained(typ: STType) -> list[STType]:
    if isinstance(typ, ArrayT):
        return [typ.elem, *_contained(typ.elem)]
    if isinstance(typ, StructT):
        out: list[STType] = []
        for _, t in typ.fields.values():
            out += [t, *_contained(t)]
        return out
    return [typ]


def _unescape(s: str) -> str:
    out = []
    i = 0
    table = {"$": "$", "'": "'", "L": "\n", "N": "\n", "P": "\f", "R": "\r", "T": "\t"}
    while i < len(s):
        ch = s[i]
        if ch == "$" and i + 1 < len(s):
            nxt = s[i + 1].upper()
            if nxt in table:
                out.append(table[nxt])
                i += 2
                continue
            if i + 2 < len(s):
                out.append(chr(int(s[i + 1:i + 3], 16)))
                i += 3
                continue
        out.append(ch)
        i += 1
    return "".join(out)
