"""Compile IEC 61131-3 Structured Text (parsed by blark) to FunctionBlock subclasses.

The compiler walks blark's syntax tree (``blark.parse_source_code(...).transform()``) and
writes one Python module: a ``FunctionBlock`` subclass per FUNCTION_BLOCK or PROGRAM, a
Python function per FUNCTION, a slotted class per STRUCT. The module is executed once
and cached (see ``function_blocks.st.cache``).

Semantics (what a PLC does, not what Python does):

- BOOL → bool; SINT … LINT, USINT … ULINT, BYTE … LWORD → int (no wrap on arithmetic, the
  conversions X_TO_INT wrap); REAL, LREAL → float (both computed in 64 bits); STRING →
  str; TIME → float seconds (``T#1.5s`` → 1.5), the unit of our standard timers.
- Real division and the mathematical functions are IEEE 754 with traps masked
  (x/0 = ±inf, 0/0 = NaN, SQRT(−1) = NaN), integer ``/`` and MOD truncate towards zero.
- Arrays keep their declared bounds; an index outside them is a run-time error
  (``STRuntimeError``), never a silent wrap-around. Structures and arrays are values
  (assignment copies).
- FB instances are persistent members; ``inst(IN := x, Q => q)`` assigns the inputs,
  runs the instance, copies the outputs. The standard FBs (TON, TOF, TP, R_TRIG, F_TRIG,
  CTU, CTD, CTUD, SR, RS) are ours from ``function_blocks.standard``; their time base is
  the scan's dt.
- Cycle time: a VAR_INPUT named ``dt`` (REAL/LREAL, seconds) receives the scan's dt when
  the block is called from Python (``fb(dt, ...)``); ST callers pass it explicitly.

Anything else (pointers, references, methods, actions, properties, interfaces, EXTENDS,
VAR_IN_OUT, VAR_GLOBAL, JMP, enumerations, ...) is an ``STError`` naming the file, the line
and the construct.
"""

from __future__ import annotations

import keyword
from dataclasses import dataclass, field
from typing import Any

import blark
from blark import transform as tf

from function_blocks.st import types as T
from function_blocks.st.errors import STError
from function_blocks.st.types import FBT, ArrayT, Elem, StructT, STType

COMPILER_VERSION = "1"
CYCLE_TIME_INPUT = "dt"

STANDARD_FBS: dict[str, dict[str, tuple[str, STType, str]]] = {}


def _std_fb_members() -> dict[str, dict[str, tuple[str, STType, str]]]:
    """Member tables of our standard blocks, read from their declarations."""
    if STANDARD_FBS:
        return STANDARD_FBS
    from function_blocks import standard

    py2st = {bool: T.BOOL, int: T.Elem("INT"), float: T.TIME, str: T.STRING}
    for name in ("TON", "TOF", "TP", "R_TRIG", "F_TRIG", "CTU", "CTD", "CTUD", "SR", "RS"):
        cls = getattr(standard, name)
        members: dict[str, tuple[str, STType, str]] = {}
        for section, decls in (("VAR_INPUT", cls.inputs()), ("VAR_OUTPUT", cls.outputs())):
            for var, decl in decls.items():
                members[var.lower()] = (var, py2st.get(decl.type, T.LREAL), section)
        STANDARD_FBS[name] = members
    return STANDARD_FBS


# standard functions: name → (python callee or None for special handling, arity)
_MATH1 = {
    "ABS": "abs", "SQRT": "_rt.sqrt", "EXP": "_rt.exp", "LN": "_rt.ln", "LOG": "_rt.log10",
    "SIN": "_rt.sin", "COS": "_rt.cos", "TAN": "_rt.tan", "ASIN": "_rt.asin",
    "ACOS": "_rt.acos", "ATAN": "_rt.atan",
}  # fmt: skip
_FORMAL = {
    "LIMIT": ("MN", "IN", "MX"), "SEL": ("G", "IN0", "IN1"), "EXPT": ("IN1", "IN2"),
    "MOVE": ("IN",), "TRUNC": ("IN",), "LEN": ("IN",), "LEFT": ("IN", "L"),
    "RIGHT": ("IN", "L"), "MID": ("IN", "L", "P"), "FIND": ("IN1", "IN2"),
}  # fmt: skip


@dataclass
class Expr:
    code: str
    type: STType
    simple: bool = False  # cheap and side-effect free to evaluate more than once


@dataclass
class Symbol:
    name: str  # declared spelling
    type: STType
    code: str  # how to reach it in Python
    section: str  # VAR_INPUT, VAR_OUTPUT, VAR, TEMP, CONSTANT, RETURN
    const_value: Any = None


@dataclass
class POU:
    kind: str  # FUNCTION_BLOCK, PROGRAM, FUNCTION
    name: str
    node: Any
    file: str
    fbt: FBT | None = None
    return_type: STType | None = None
    params: list[tuple[str, STType, str]] = field(default_factory=list)  # FUNCTION inputs


class Compiler:
    """One compilation unit: the POUs and types of all given sources."""

    def __init__(self, sources: list[tuple[str, str]]) -> None:
        self.sources = sources
        self.structs: dict[str, StructT] = {}
        self.struct_nodes: dict[str, tuple[Any, str]] = {}
        self.pous: dict[str, POU] = {}
        self.out: list[str] = []
        self.file = "<st>"
        self.line: int | None = None
        self.counter = 0

    # --- errors -------------------------------------------------------------------
    def error(self, construct: str, reason: str, node: Any = None) -> STError:
        line = self.line
        meta = getattr(node, "meta", None)
        if meta is not None and getattr(meta, "line", None):
            line = meta.line
        return STError(self.file, line, construct, reason)

    def unsupported(self, node: Any, what: str | None = None) -> STError:
        construct = what or type(node).__name__
        text = str(node).strip().splitlines()[0][:60] if node is not None else ""
        return self.error(construct, f"not supported by the softplc ST compiler ({text})", node)

    # --- entry --------------------------------------------------------------------
    def parse(self) -> list[tuple[str, Any]]:
        from function_blocks.st.cache import parse_cached

        return [(file, parse_cached(file, text, self.parse_one)) for file, text in self.sources]

    @staticmethod
    def parse_one(file: str, text: str) -> Any:
        """blark's syntax tree of one source (``STError`` on a syntax error)."""
        result = blark.parse_source_code(text, fn=file)
        if result.exception is not None:
            exc = result.exception
            line = getattr(exc, "line", None)
            msg = str(exc).strip().splitlines()[0]
            raise STError(file, line, "syntax", msg)
        return result.transform()

    def compile(self) -> str:
        trees = self.parse()
        for file, tree in trees:
            self.file = file
            for item in tree.items:
                self.line = getattr(getattr(item, "meta", None), "line", None)
                self.collect(item, file)
        for lname, (node, file) in self.struct_nodes.items():
            self.file = file
            self.build_struct(lname, node)
        for pou in self.pous.values():
            self.file = pou.file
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
            "",
        ]
        for st in self.structs.values():
            self.emit_struct(st)
        for pou in self.pous.values():
            if pou.kind == "FUNCTION":
                self.file = pou.file
                self.emit_function(pou)
        for pou in self.fb_order():
            self.file = pou.file
            self.emit_fb(pou)
        names = ", ".join(f"{p.name!r}: {self.pyname(p)}" for p in self.pous.values())
        self.out.append(f"POUS = {{{names}}}")
        return "\n".join(self.out) + "\n"

    def collect(self, item: Any, file: str) -> None:
        if isinstance(item, tf.DataTypeDeclaration):
            decl = item.declaration
            if not isinstance(decl, tf.StructureTypeDeclaration):
                raise self.unsupported(decl, f"TYPE {type(decl).__name__}")
            if decl.extends or decl.indirection:
                raise self.unsupported(decl, "STRUCT EXTENDS/POINTER")
            self.check_new_name(str(decl.name), decl)
            self.struct_nodes[str(decl.name).lower()] = (decl, file)
            return
        if isinstance(item, tf.FunctionBlock):
            if item.extends or item.implements or item.access:
                raise self.unsupported(item, "FUNCTION_BLOCK EXTENDS/IMPLEMENTS/access")
            kind = "FUNCTION_BLOCK"
        elif isinstance(item, tf.Program):
            kind = "PROGRAM"
        elif isinstance(item, tf.Function):
            if item.access:
                raise self.unsupported(item, "FUNCTION access specifier")
            kind = "FUNCTION"
        else:
            raise self.unsupported(item, type(item).__name__.upper())
        name = str(item.name)
        self.check_new_name(name, item)
        self.pous[name.lower()] = POU(kind, name, item, file)

    def check_new_name(self, name: str, node: Any) -> None:
        low = name.lower()
        if low in self.pous or low in self.struct_nodes:
            raise self.error("declaration", f"{name} is declared twice", node)
        if name.upper() in _std_fb_members() or name.upper() in _MATH1:
            raise self.error("declaration", f"{name} is a standard POU name", node)

    def pyname(self, pou: POU) -> str:
        return ("F_" if pou.kind == "FUNCTION" else "") + pou.name

    # --- types --------------------------------------------------------------------
    def build_struct(self, lname: str, node: Any) -> StructT:
        if lname in self.structs:
            return self.structs[lname]
        st = StructT(str(node.name), f"S_{node.name}")
        self.structs[lname] = st  # recursion guard (a struct containing itself fails below)
        for el in node.declarations:
            self.line = getattr(el.meta, "line", self.line)
            typ = self.resolve_init_type(el.init, el)
            for dv in el.variables:
                fname = str(dv.variable.name)
                st.fields[fname.lower()] = (fname, typ)
        return st

    def type_by_name(self, name: str, node: Any) -> STType:
        up = name.upper()
        if up in T.ELEMENTARY:
            return T.Elem("STRING" if up == "WSTRING" else "TIME" if up == "LTIME" else up)
        low = name.lower()
        if low in self.structs:
            return self.structs[low]
        if low in self.struct_nodes:
            return self.build_struct(low, self.struct_nodes[low][0])
        if up in _std_fb_members():
            return FBT(up, f"_std.{up}", False, _std_fb_members()[up])
        pou = self.pous.get(low)
        if pou is not None and pou.kind in ("FUNCTION_BLOCK", "PROGRAM"):
            if pou.fbt is None:
                pou.fbt = FBT(pou.name, pou.name, True)
            return pou.fbt
        raise self.error("type", f"unknown type {name}", node)

    def resolve_init_type(self, init: Any, node: Any) -> STType:
        if isinstance(init, tf.TypeInitialization):
            spec = init.spec
            if isinstance(spec, tf.IndirectSimpleSpecification):
                if spec.indirection is not None and spec.indirection.is_indirect:
                    raise self.unsupported(node, "POINTER/REFERENCE")
                spec = spec.type
            typ = spec.type
            if isinstance(typ, tf.StringTypeSpecification):
                return T.STRING
            return self.type_by_name(str(typ), node)
        if isinstance(init, tf.StringTypeInitialization):
            return T.STRING
        if isinstance(init, tf.ArrayTypeInitialization):
            if init.indirection is not None and init.indirection.is_indirect:
                raise self.unsupported(node, "POINTER TO ARRAY")
            return self.array_type(init.spec, node)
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
        if isinstance(et, tf.DataType):
            if et.indirection is not None and et.indirection.is_indirect:
                raise self.unsupported(node, "ARRAY OF POINTER")
            tn = et.type_name
            elem = T.STRING if isinstance(tn, tf.StringTypeSpecification) else \
                self.type_by_name(str(tn), node)
        elif isinstance(et, tf.StringTypeSpecification):
            elem = T.STRING
        else:
            raise self.unsupported(node, f"ARRAY OF {type(et).__name__}")
        return ArrayT(dims, elem)

    # constants visible while resolving array bounds (set per POU)
    consts: dict[str, Symbol] = {}

    def const_int(self, expr: Any) -> int:
        value = self.const_value(expr)
        if not isinstance(value, int) or isinstance(value, bool):
            raise self.error("constant", f"{expr} is not a constant integer", expr)
        return value

    def const_value(self, expr: Any) -> Any:
        """Evaluate a constant expression (literals, constants, + - * /, unary minus)."""
        if isinstance(expr, tf.Literal):
            return self.literal(expr)[1]
        if isinstance(expr, tf.SimpleVariable):
            sym = self.consts.get(str(expr.name).lower())
            if sym is None:
                raise self.error("constant", f"{expr.name} is not a constant", expr)
            return sym.const_value
        if isinstance(expr, tf.ParenthesizedExpression):
            return self.const_value(expr.expr)
        if isinstance(expr, tf.UnaryOperation) and str(expr.op) in "-+":
            v = self.const_value(expr.expr)
            return -v if str(expr.op) == "-" else v
        if isinstance(expr, tf.BinaryOperation) and str(expr.op) in ("+", "-", "*", "/"):
            a, b = self.const_value(expr.left), self.const_value(expr.right)
            op = str(expr.op)
            if op == "+":
                return a + b
            if op == "-":
                return a - b
            if op == "*":
                return a * b
            if isinstance(a, int) and isinstance(b, int):
                from function_blocks.st.runtime import idiv

                return idiv(a, b)
            return a / b
        raise self.error("constant", f"{expr} is not a constant expression", expr)

    # --- declarations -------------------------------------------------------------
    def declarations(self, pou: POU) -> list[tuple[str, Symbol, Any, bool]]:
        """(section, symbol, init expression node, retain) of every declared variable."""
        out = []
        self.consts = {}

        def is_const(block: Any) -> bool:
            return "CONSTANT" in str(getattr(block, "attrs", None) or "").upper()

        # constants first: array bounds may use a constant declared further down
        blocks = sorted(pou.node.declarations, key=lambda b: not is_const(b))
        for block in blocks:
            self.line = getattr(block.meta, "line", self.line)
            attrs = getattr(block, "attrs", None)
            flags = str(attrs).upper() if attrs else ""
            if isinstance(block, tf.InputDeclarations):
                section = "VAR_INPUT"
            elif isinstance(block, tf.OutputDeclarations):
                section = "VAR_OUTPUT"
            elif isinstance(block, (tf.VariableDeclarations, tf.FunctionVariableDeclarations)):
                section = "CONSTANT" if "CONSTANT" in flags else "VAR"
            elif isinstance(block, tf.TemporaryVariableDeclarations):
                section = "TEMP"
            else:
                raise self.unsupported(block, block.block_header)
            retain = "RETAIN" in flags or "PERSISTENT" in flags
            for item in block.items:
                self.line = getattr(item.meta, "line", self.line)
                if isinstance(item, tf.FunctionBlockNameDeclaration):
                    if item.init is not None:
                        raise self.unsupported(item, "FB instance initialisation")
                    typ = self.type_by_name(str(item.spec), item)
                    names, init = [str(v) for v in item.variables], None
                elif isinstance(item, (tf.VariableOneInitDeclaration,
                                       tf.ArrayVariableInitDeclaration)):
                    if not isinstance(item.init, (tf.TypeInitialization,
                                                  tf.StringTypeInitialization,
                                                  tf.ArrayTypeInitialization)):
                        raise self.unsupported(item, type(item.init).__name__)
                    typ = self.resolve_init_type(item.init, item)
                    names = [str(dv.variable.name) for dv in item.variables]
                    for dv in item.variables:
                        if dv.location is not None:
                            raise self.unsupported(item, "AT located variable")
                    init = getattr(item.init, "value", None)
                else:
                    raise self.unsupported(item, type(item).__name__)
                for name in names:
                    if keyword.iskeyword(name) or name.startswith("_"):
                        raise self.error("declaration",
                                         f"variable name {name} is reserved here", item)
                    if section == "CONSTANT":
                        if init is None:
                            raise self.error("VAR CONSTANT", f"{name} needs a value", item)
                        value = self.const_value(init)
                        if isinstance(typ, Elem) and typ.is_real:
                            value = float(value)
                        sym = Symbol(name, typ, repr(value), section, value)
                        self.consts[name.lower()] = sym
                    else:
                        sym = Symbol(name, typ, f"self.{name}", section)
                    out.append((section, sym, init, retain))
        return out

    def signature(self, pou: POU) -> None:
        decls = self.declarations(pou)
        if pou.kind == "FUNCTION":
            rt = pou.node.return_type
            if rt is None:
                raise self.error("FUNCTION", f"{pou.name} needs a return type", pou.node)
            if isinstance(rt, tf.IndirectSimpleSpecification):
                rt = rt.type
            pou.return_type = self.type_by_name(str(rt.type), pou.node)
            pou.params = [(s.name, s.type, sec) for sec, s, _, _ in decls if sec == "VAR_INPUT"]
            return
        if pou.fbt is None:
            pou.fbt = FBT(pou.name, pou.name, True)
        for sec, sym, _, _ in decls:
            if sec in ("VAR_INPUT", "VAR_OUTPUT", "VAR"):
                low = sym.name.lower()
                if low in pou.fbt.members:
                    raise self.error("declaration", f"{sym.name} declared twice", pou.node)
                pou.fbt.members[low] = (sym.name, sym.type, sec)

    def fb_order(self) -> list[POU]:
        """FB classes in dependency order (a nested instance's class first)."""
        done: list[POU] = []
        state: dict[str, int] = {}

        def visit(pou: POU) -> None:
            low = pou.name.lower()
            if state.get(low) == 2:
                return
            if state.get(low) == 1:
                raise STError(pou.file, None, "FUNCTION_BLOCK",
                              f"{pou.name} contains an instance of itself (recursion)")
            state[low] = 1
            for _, typ, _ in (pou.fbt.members.values() if pou.fbt else ()):
                for t in _contained(typ):
                    if isinstance(t, FBT) and t.st:
                        visit(self.pous[t.name.lower()])
            state[low] = 2
            done.append(pou)

        for pou in self.pous.values():
            if pou.kind != "FUNCTION":
                visit(pou)
        return done

    # --- emitting declarations ------------------------------------------------------
    def emit_struct(self, st: StructT) -> None:
        slots = ", ".join(repr(n) for n, _ in st.fields.values())
        self.out.append(f"class {st.pyname}:")
        self.out.append(f"    __slots__ = ({slots},)")
        self.out.append("    def __init__(self):")
        for name, typ in st.fields.values():
            self.out.append(f"        self.{name} = {self.default_value(typ)}")
        self.out.append("    def _copy(self):")
        self.out.append(f"        o = {st.pyname}.__new__({st.pyname})")
        for name, typ in st.fields.values():
            self.out.append(f"        o.{name} = {self.copy_code(f'self.{name}', typ)}")
        self.out.append("        return o")
        self.out.append("    def __eq__(self, other):")
        self.out.append("        return type(other) is type(self) and all(")
        self.out.append("            getattr(self, n) == getattr(other, n)")
        self.out.append("            for n in self.__slots__)")
        self.out.append("    def __repr__(self):")
        self.out.append(f"        return '{st.name}(' + ', '.join(")
        self.out.append("            f'{n}={getattr(self, n)!r}' for n in self.__slots__) + ')'")
        self.out.append("")

    def default_value(self, typ: STType, init_code: str | None = None) -> str:
        if isinstance(typ, Elem):
            return init_code or typ.default_code()
        if isinstance(typ, StructT):
            return f"{typ.pyname}()"
        if isinstance(typ, FBT):
            return f"{typ.pyname}()"
        return self.array_new(typ, init_code)

    def array_new(self, typ: ArrayT, init_code: str | None) -> str:
        def level(k: int) -> str:
            lo, hi = typ.dims[k]
            n = hi - lo + 1
            if k == len(typ.dims) - 1:
                elem = typ.elem
                if isinstance(elem, Elem):
                    return f"[{elem.default_code()}] * {n}"
                return f"[{self.default_value(elem)} for _ in range({n})]"
            return f"[{level(k + 1)} for _ in range({n})]"

        if init_code is not None:
            return init_code
        return level(0)

    def copy_code(self, code: str, typ: STType) -> str:
        if isinstance(typ, Elem):
            return code
        if isinstance(typ, StructT):
            return f"{code}._copy()"
        if isinstance(typ, ArrayT):
            if len(typ.dims) == 1 and isinstance(typ.elem, Elem):
                return f"list({code})"
            return f"_copy.deepcopy({code})"
        raise self.error("assignment", f"an instance of {typ} cannot be assigned (copied)")

    def array_init(self, typ: ArrayT, init: Any, node: Any) -> str:
        if len(typ.dims) != 1 or not isinstance(typ.elem, Elem):
            raise self.unsupported(node, "initial value of a multi-dimensional array")
        lo, hi = typ.dims[0]
        n = hi - lo + 1
        values: list[str] = []

        def flatten(ai: Any) -> None:  # blark nests "1, 2, 3" as [1, (2, 3)]
            for el in ai.elements:
                count = 1 if el.count is None else self.const_int(el.count)
                if isinstance(el.element, tf.ArrayInitialization):
                    for _ in range(count):
                        flatten(el.element)
                    continue
                v = self.const_value(el.element)
                if isinstance(typ.elem, Elem) and typ.elem.is_real:
                    v = float(v)
                values.extend([repr(v)] * count)

        flatten(init)
        if len(values) > n:
            raise self.error("ARRAY", f"{len(values)} initial values for {n} elements", node)
        values.extend([typ.elem.default_code()] * (n - len(values)))
        return "[" + ", ".join(values) + "]"

    def emit_fb(self, pou: POU) -> None:
        decls = self.declarations(pou)
        arrays: list[str] = []
        sections: dict[str, list[str]] = {"VAR_INPUT": [], "VAR_OUTPUT": [], "VAR": []}
        temps: list[tuple[Symbol, Any]] = []
        for sec, sym, init, retain in decls:
            if sec == "CONSTANT":
                continue
            if sec == "TEMP":
                temps.append((sym, init))
                continue
            typ = sym.type
            if isinstance(typ, Elem):
                code = self.init_code(typ, init)
                var = f"Var({typ.py_type()}, {code}{', retain=True' if retain else ''})"
            elif isinstance(typ, FBT):
                var = f"Var({typ.pyname})"
            elif isinstance(typ, StructT):
                var = f"Var({typ.pyname}{', retain=True' if retain else ''})"
            else:
                init_code = self.array_init(typ, init, pou.node) if init is not None else None
                cname = f"_A_{pou.name}_{sym.name}"
                arrays.append(f"class {cname}(list):")
                arrays.append("    def __init__(self, *values):")
                arrays.append("        list.__init__(self, *values) if values else "
                              f"list.__init__(self, {self.array_new(typ, init_code)})")
                var = f"Var({cname}{', retain=True' if retain else ''})"
            sections[sec].append(f"        {sym.name!r}: {var},")
        self.out.extend(arrays)
        doc = f"{pou.kind} {pou.name}, compiled from {self.file}."
        self.out.append(f"class {pou.name}(FunctionBlock):")
        self.out.append(f"    {doc!r}")
        self.out.append(f"    ST_FILE = {self.file!r}")
        self.out.append(f"    ST_KIND = {pou.kind!r}")
        for sec, lines in sections.items():
            self.out.append(f"    {sec} = {{")
            self.out.extend(lines)
            self.out.append("    }")
        body = self.body(pou, decls, temps)
        has_dt = any(sec == "VAR_INPUT" and sym.name == CYCLE_TIME_INPUT
                     and isinstance(sym.type, Elem) and sym.type.is_real
                     for sec, sym, _, _ in decls)
        self.out.append("    def execute(self, _dt):")
        if has_dt:
            self.out.append(f"        self.{CYCLE_TIME_INPUT} = _dt")
        self.out.extend("        " + ln for ln in body)
        self.out.append("    def _scan(self, _dt):")
        self.out.extend("        " + ln for ln in body)
        self.out.append("")

    def init_code(self, typ: Elem, init: Any) -> str:
        if init is None:
            return typ.default_code()
        value = self.const_value(init)
        if typ.is_real:
            return repr(float(value))
        if typ.is_int:
            if not isinstance(value, int) or isinstance(value, bool):
                raise self.error("declaration", f"{init} is not an integer", init)
            return repr(value)
        if typ.is_bool:
            return repr(bool(value))
        return repr(str(value))

    def emit_function(self, pou: POU) -> None:
        decls = self.declarations(pou)
        params = [s for sec, s, _, _ in decls if sec == "VAR_INPUT"]
        args = ", ".join(f"v_{s.name}" for s in params)
        self.out.append(f"def {self.pyname(pou)}({args}):")
        self.out.append(f"    {('FUNCTION ' + pou.name + ', compiled from ' + self.file)!r}")
        assert pou.return_type is not None
        temps = [(s, init) for sec, s, init, _ in decls if sec in ("VAR", "TEMP")]
        for sec, _s, _, _ in decls:
            if sec == "VAR_OUTPUT":
                raise self.unsupported(pou.node, "FUNCTION with VAR_OUTPUT")
        scope = Scope(self, pou)
        for s in params:
            scope.add(Symbol(s.name, s.type, f"v_{s.name}", "VAR_INPUT"))
        for sec, s, _, _ in decls:
            if sec == "CONSTANT":
                scope.add(s)
        ret = Symbol(pou.name, pou.return_type, "_ret", "RETURN")
        scope.add(ret)
        lines = [f"_ret = {self.default_value(pou.return_type)}"]
        lines += self.temp_lines(scope, temps)
        lines += scope.statements(pou.node.body)
        lines.append("return _ret")
        self.out.extend("    " + ln for ln in lines)
        self.out.append("")

    def temp_lines(self, scope: Scope, temps: list[tuple[Symbol, Any]]) -> list[str]:
        lines = []
        for s, init in temps:
            if isinstance(s.type, (FBT,)):
                raise self.unsupported(None, "FB instance in VAR_TEMP or a FUNCTION")
            code = f"v_{s.name}"
            scope.add(Symbol(s.name, s.type, code, "TEMP"))
            if isinstance(s.type, Elem):
                lines.append(f"{code} = {self.init_code(s.type, init)}")
            elif isinstance(s.type, ArrayT) and init is not None:
                lines.append(f"{code} = {self.array_init(s.type, init, s)}")
            else:
                lines.append(f"{code} = {self.default_value(s.type)}")
        return lines

    def body(self, pou: POU, decls: list, temps: list[tuple[Symbol, Any]]) -> list[str]:
        scope = Scope(self, pou)
        for sec, sym, _, _ in decls:
            if sec != "TEMP":
                scope.add(sym)
        lines = self.temp_lines(scope, temps)
        lines += scope.statements(pou.node.body)
        return lines or ["pass"]

    def literal(self, lit: Any) -> tuple[str, Any, STType]:
        """(python code, value, type) of a literal."""
        v: Any
        if isinstance(lit, tf.Boolean):
            v = str(lit.value).lower() in ("1", "true")
            return repr(v), v, T.BOOL
        if isinstance(lit, tf.Integer):
            v = int(str(lit.value).replace("_", ""), lit.base)
            tn = str(lit.type_name).upper() if lit.type_name else None
            if tn in T.REAL_TYPES:
                return repr(float(v)), float(v), T.Elem(tn)
            if tn == "BOOL":
                return repr(bool(v)), bool(v), T.BOOL
            return repr(v), v, T.Elem(tn) if tn else T.ANY_INT
        if isinstance(lit, tf.Real):
            v = float(str(lit.value).replace("_", ""))
            tn = str(lit.type_name).upper() if lit.type_name else None
            return repr(v), v, T.Elem(tn) if tn else T.ANY_REAL
        if isinstance(lit, tf.String):
            raw = str(lit.value)
            v = _unescape(raw[1:-1])
            return repr(v), v, T.STRING
        if isinstance(lit, tf.Duration):
            parts = {"days": 86400.0, "hours": 3600.0, "minutes": 60.0, "seconds": 1.0,
                     "milliseconds": 1e-3}
            v = 0.0
            for attr, scale in parts.items():
                tok = getattr(lit, attr)
                if tok is not None:
                    v += float(str(tok).replace("_", "")) * scale
            v = -v if lit.negative else v
            return repr(v), v, T.TIME
        raise self.unsupported(lit, f"literal {type(lit).__name__}")

    def new_temp(self, stem: str) -> str:
        self.counter += 1
        return f"_{stem}{self.counter}"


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


from function_blocks.st.codegen import Scope  # noqa: E402  (mutual: Scope uses Compiler)
