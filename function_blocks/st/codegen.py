"""Statements and expressions of one POU body → lines of Python (used by the compiler)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from blark import transform as tf

from function_blocks.st import types as T
from function_blocks.st.types import FBT, ArrayT, Elem, StructT, STType

if TYPE_CHECKING:
    from function_blocks.st.compiler import POU, Compiler, Expr, Symbol

_CMP = {"=": "==", "<>": "!=", "<": "<", ">": ">", "<=": "<=", ">=": ">="}
_CONV_TARGETS = T.INT_TYPES | T.REAL_TYPES | {"BOOL", "STRING"}


class Scope:
    """Name resolution and code generation inside one POU."""

    def __init__(self, comp: Compiler, pou: POU) -> None:
        self.c = comp
        self.pou = pou
        self.symbols: dict[str, Symbol] = {}
        self.loop_depth = 0

    def add(self, sym: Symbol) -> None:
        self.symbols[sym.name.lower()] = sym

    # --- statements -----------------------------------------------------------------
    def statements(self, stl: Any) -> list[str]:
        if stl is None:
            return []
        lines: list[str] = []
        for st in stl.statements:
            meta = getattr(st, "meta", None)
            if meta is not None and getattr(meta, "line", None):
                self.c.line = meta.line
            lines += self.statement(st)
        return lines

    def block(self, stl: Any) -> list[str]:
        lines = self.statements(stl)
        return ["    " + ln for ln in lines] or ["    pass"]

    def statement(self, st: Any) -> list[str]:
        c = self.c
        if isinstance(st, tf.AssignmentStatement):
            return self.assignment(st)
        if isinstance(st, tf.IfStatement):
            lines = [f"if {self.cond(st.if_expression)}:", *self.block(st.statements)]
            for ei in st.else_ifs:
                lines += [f"elif {self.cond(ei.if_expression)}:", *self.block(ei.statements)]
            if st.else_clause is not None:
                lines += ["else:", *self.block(st.else_clause.statements)]
            return lines
        if isinstance(st, tf.CaseStatement):
            return self.case(st)
        if isinstance(st, tf.ForStatement):
            return self.for_loop(st)
        if isinstance(st, tf.WhileStatement):
            self.loop_depth += 1
            body = self.block(st.statements)
            self.loop_depth -= 1
            return [f"while {self.cond(st.expression)}:", *body]
        if isinstance(st, tf.RepeatStatement):
            first = c.new_temp("first")
            self.loop_depth += 1
            body = self.block(st.statements)
            self.loop_depth -= 1
            return [f"{first} = True",
                    f"while {first} or not {self.cond(st.expression)}:",
                    f"    {first} = False", *body]
        if isinstance(st, tf.ExitStatement):
            if not self.loop_depth:
                raise c.error("EXIT", "outside a loop", st)
            return ["break"]
        if isinstance(st, tf.ContinueStatement):
            if not self.loop_depth:
                raise c.error("CONTINUE", "outside a loop", st)
            return ["continue"]
        if isinstance(st, tf.ReturnStatement):
            return ["return _ret"] if self.pou.kind == "FUNCTION" else ["return"]
        if isinstance(st, tf.FunctionCallStatement):
            return self.call_statement(st)
        if isinstance(st, tf.NoOpStatement):
            return ["pass"]
        raise c.unsupported(st, type(st).__name__.replace("Statement", "").upper() or None)

    def assignment(self, st: Any) -> list[str]:
        value = self.expr(st.expression)
        lines: list[str] = []
        targets = [self.target(v) for v in st.variables]
        for code, typ in targets:
            lines.append(f"{code} = {self.coerce(value, typ, st)}")
        if len(targets) > 1:  # a := b := expr: evaluate once
            tmp = self.c.new_temp("v")
            lines = [f"{tmp} = {value.code}"] + [
                f"{code} = {self.coerce(_expr(tmp, value.type, True), typ, st)}"
                for code, typ in targets
            ]
        return lines

    def coerce(self, value: Expr, target: STType, node: Any) -> str:
        """Python code assigning ``value`` to a variable of type ``target``."""
        vt = value.type
        if isinstance(target, Elem):
            if not isinstance(vt, Elem):
                raise self.c.error("assignment", f"cannot assign {vt} to {target}", node)
            if target.is_real:
                if vt.is_int:
                    return f"float({value.code})" if not value.code.lstrip("-").isdigit() \
                        else repr(float(int(value.code)))
                if vt.is_real:
                    return value.code
            elif target.is_int:
                if vt.is_int:
                    return value.code
                if vt.is_real:
                    raise self.c.error("assignment", f"{vt} to {target} needs a conversion "
                                       f"(e.g. {vt.name.replace('ANY_', 'L')}_TO_{target})",
                                       node)
            elif target.is_bool and vt.is_bool:
                return value.code
            elif target.is_string and vt.is_string:
                return value.code
            raise self.c.error("assignment", f"cannot assign {vt} to {target}", node)
        if isinstance(target, FBT):
            raise self.c.error("assignment", f"an FB instance ({target}) is not assignable",
                               node)
        if str(vt) != str(target):
            raise self.c.error("assignment", f"cannot assign {vt} to {target}", node)
        return self.c.copy_code(value.code, target)

    def target(self, var: Any) -> tuple[str, STType]:
        e = self.variable(var, write=True)
        return e.code, e.type

    def case(self, st: Any) -> list[str]:
        sel = self.expr(st.expression)
        if not (isinstance(sel.type, Elem) and (sel.type.is_int or sel.type.is_bool)):
            raise self.c.error("CASE", f"selector must be an integer, not {sel.type}", st)
        tmp = sel.code if sel.simple else self.c.new_temp("case")
        lines = [] if sel.simple else [f"{tmp} = {sel.code}"]
        kw = "if"
        for el in st.cases:
            conds = []
            for m in el.matches:
                if isinstance(m, tf.PartialSubrange):
                    lo, hi = self.c.const_value(m.start), self.c.const_value(m.stop)
                    conds.append(f"{lo!r} <= {tmp} <= {hi!r}")
                else:
                    conds.append(f"{tmp} == {self.c.const_value(m)!r}")
            lines += [f"{kw} {' or '.join(conds)}:", *self.block(el.statements)]
            kw = "elif"
        if st.else_clause is not None:
            if kw == "if":
                return lines + self.statements(st.else_clause.statements)
            lines += ["else:", *self.block(st.else_clause.statements)]
        return lines

    def for_loop(self, st: Any) -> list[str]:
        ctrl = self.variable(st.control, write=True)
        if not (isinstance(ctrl.type, Elem) and ctrl.type.is_int):
            raise self.c.error("FOR", "the control variable must be an integer", st)
        start, stop = self.expr(st.from_), self.expr(st.to)
        step = self.expr(st.step) if st.step is not None else _expr("1", T.ANY_INT, True)
        for part in (start, stop, step):
            if not (isinstance(part.type, Elem) and part.type.is_int):
                raise self.c.error("FOR", "bounds and step must be integers", st)
        to, by = self.c.new_temp("to"), self.c.new_temp("by")
        self.loop_depth += 1
        body = self.block(st.statements)
        self.loop_depth -= 1
        try:
            positive = int(step.code) > 0
            test = f"{ctrl.code} > {to}" if positive else f"{ctrl.code} < {to}"
        except ValueError:
            test = f"({ctrl.code} > {to} if {by} > 0 else {ctrl.code} < {to})"
        return [f"{to} = {stop.code}", f"{by} = {step.code}",
                f"{ctrl.code} = {start.code} - {by}",
                "while True:", f"    {ctrl.code} += {by}", f"    if {test}:", "        break",
                *body]

    def call_statement(self, st: Any) -> list[str]:
        name = st.name
        if isinstance(name, tf.SimpleVariable) and str(name.name).lower() not in self.symbols:
            e = self.function_call(st)  # a function called for nothing (allowed)
            return [e.code]
        inst = self.variable(name, write=False)
        if not isinstance(inst.type, FBT):
            raise self.c.error("call", f"{name} is not a function block instance", st)
        fbt = inst.type
        tmp = self.c.new_temp("fb")
        lines = [f"{tmp} = {inst.code}"]
        outs: list[tuple[str, Any, bool]] = []
        for p in st.parameters:
            if isinstance(p, tf.OutputParameterAssignment):
                outs.append((str(p.name.name), p.value, p.inverted))
                continue
            if p.name is None:
                raise self.c.error("call", f"FB call {name}: inputs must be named (x := ..)", st)
            pname = str(p.name.name)
            member = fbt.members.get(pname.lower())
            if member is None or member[2] != "VAR_INPUT":
                raise self.c.error("call", f"{fbt.name} has no input {pname}", st)
            value = self.expr(p.value)
            lines.append(f"{tmp}.{member[0]} = {self.coerce(value, member[1], st)}")
        lines.append(f"{tmp}.{'_scan' if fbt.st else 'execute'}(_dt)")
        for pname, target, inverted in outs:
            member = fbt.members.get(pname.lower())
            if member is None or member[2] != "VAR_OUTPUT":
                raise self.c.error("call", f"{fbt.name} has no output {pname}", st)
            if target is None:
                continue
            code, typ = self.target(target)
            src = _expr(f"{tmp}.{member[0]}", member[1], True)
            if inverted:
                src = _expr(f"(not {src.code})", T.BOOL)
            lines.append(f"{code} = {self.coerce(src, typ, st)}")
        return lines

    # --- expressions ----------------------------------------------------------------
    def cond(self, node: Any) -> str:
        e = self.expr(node)
        if not (isinstance(e.type, Elem) and e.type.is_bool):
            raise self.c.error("condition", f"must be BOOL, not {e.type}", node)
        return e.code

    def expr(self, node: Any) -> Expr:
        c = self.c
        if isinstance(node, tf.Literal):
            code, _, typ = c.literal(node)
            return _expr(code, typ, True)
        if isinstance(node, (tf.SimpleVariable, tf.MultiElementVariable)):
            return self.variable(node, write=False)
        if isinstance(node, tf.ParenthesizedExpression):
            return self.expr(node.expr)
        if isinstance(node, tf.UnaryOperation):
            e = self.expr(node.expr)
            op = str(node.op).upper()
            if op == "NOT":
                if isinstance(e.type, Elem) and e.type.is_bool:
                    return _expr(f"(not {e.code})", T.BOOL)
                if isinstance(e.type, Elem) and e.type.is_int:
                    return _expr(f"(~{e.code})", e.type)
                raise c.error("NOT", f"operand must be BOOL or a bit string, not {e.type}", node)
            if not (isinstance(e.type, Elem) and e.type.is_num):
                raise c.error(op, f"operand must be a number, not {e.type}", node)
            return _expr(f"({op}{e.code})", e.type)
        if isinstance(node, tf.BinaryOperation):
            return self.binary(node)
        if isinstance(node, tf.FunctionCall):
            return self.function_call(node)
        raise c.unsupported(node, type(node).__name__)

    def binary(self, node: Any) -> Expr:
        c = self.c
        op = str(node.op).upper()
        a, b = self.expr(node.left), self.expr(node.right)
        ta, tb = a.type, b.type
        if not (isinstance(ta, Elem) and isinstance(tb, Elem)):
            raise c.error(op, f"operands must be elementary, not {ta} and {tb}", node)
        if op in _CMP:
            ok = (ta.is_num and tb.is_num) or (ta.name == tb.name) or \
                (ta.is_string and tb.is_string)
            if not ok:
                raise c.error(op, f"cannot compare {ta} with {tb}", node)
            return _expr(f"({a.code} {_CMP[op]} {b.code})", T.BOOL)
        if op in ("AND", "&", "OR", "XOR", "AND_THEN", "OR_ELSE"):
            if ta.is_bool and tb.is_bool:
                py = {"AND": "and", "&": "and", "AND_THEN": "and", "OR": "or",
                      "OR_ELSE": "or", "XOR": "!="}[op]
                return _expr(f"({a.code} {py} {b.code})", T.BOOL)
            if ta.is_int and tb.is_int and op in ("AND", "&", "OR", "XOR"):
                py = {"AND": "&", "&": "&", "OR": "|", "XOR": "^"}[op]
                return _expr(f"({a.code} {py} {b.code})", T.common_numeric(ta, tb))
            raise c.error(op, f"operands must both be BOOL or integers, not {ta}, {tb}", node)
        if not (ta.is_num and tb.is_num):
            raise c.error(op, f"operands must be numbers, not {ta} and {tb}", node)
        rt = T.common_numeric(ta, tb)
        if op in ("+", "-", "*"):
            return _expr(f"({a.code} {op} {b.code})", rt)
        if op == "/":
            if rt.is_int:
                return _expr(f"_rt.idiv({a.code}, {b.code})", rt)
            if b.simple and b.code.replace(".", "").replace("e", "").lstrip("-").isdigit() \
                    and float(b.code) != 0.0:
                return _expr(f"({a.code} / {b.code})", rt)
            if b.simple:
                return _expr(f"({a.code} / {b.code} if {b.code} else "
                             f"_rt.rdiv({a.code}, {b.code}))", rt)
            return _expr(f"_rt.rdiv({a.code}, {b.code})", rt)
        if op == "MOD":
            if not rt.is_int:
                raise c.error("MOD", "operands must be integers", node)
            return _expr(f"_rt.imod({a.code}, {b.code})", rt)
        if op == "**":
            return _expr(f"_rt.expt({a.code}, {b.code})", T.LREAL)
        raise c.unsupported(node, f"operator {op}")

    def function_call(self, node: Any) -> Expr:
        c = self.c
        if node.dereferenced or not isinstance(node.name, tf.SimpleVariable):
            raise c.unsupported(node, "call of a method/dereferenced result")
        name = str(node.name.name)
        up = name.upper()
        sym = self.symbols.get(name.lower())
        if sym is not None and isinstance(sym.type, FBT):
            raise c.error("call", f"{name} is an FB instance: call it as a statement", node)
        args: list[Expr] = []
        named: dict[str, Expr] = {}
        for p in node.parameters:
            if isinstance(p, tf.OutputParameterAssignment):
                raise c.unsupported(node, "output parameter (=>) of a function")
            if p.name is None:
                if named:
                    raise c.error("call", f"{name}: positional after named argument", node)
                args.append(self.expr(p.value))
            else:
                named[str(p.name.name).upper()] = self.expr(p.value)
        pou = c.pous.get(name.lower())
        if pou is not None and pou.kind == "FUNCTION":
            return self.user_function(pou, args, named, node)
        if named:
            formal = _FORMAL_NAMES.get(up)
            if formal is None or len(args):
                raise c.error("call", f"{name}: named arguments not supported here", node)
            try:
                args = [named.pop(f) for f in formal if f in named]
            except KeyError:  # pragma: no cover
                pass
            if named:
                raise c.error("call", f"{name}: unknown parameter(s) {', '.join(named)}", node)
        return self.standard_function(up, args, node)

    def user_function(self, pou: POU, args: list[Expr], named: dict[str, Expr],
                      node: Any) -> Expr:
        params = pou.params
        if len(args) > len(params):
            raise self.c.error("call", f"{pou.name} takes {len(params)} inputs", node)
        codes = []
        for k, (pname, ptype, _) in enumerate(params):
            if k < len(args):
                val = args[k]
            elif pname.upper() in named:
                val = named.pop(pname.upper())
            else:
                raise self.c.error("call", f"{pou.name}: input {pname} missing", node)
            codes.append(self.coerce(val, ptype, node))
        if named:
            raise self.c.error("call", f"{pou.name} has no input {', '.join(named)}", node)
        assert pou.return_type is not None
        return _expr(f"F_{pou.name}({', '.join(codes)})", pou.return_type)

    def standard_function(self, up: str, args: list[Expr], node: Any) -> Expr:
        c = self.c

        def need(n: int) -> None:
            if len(args) != n:
                raise c.error(up, f"takes {n} argument(s), got {len(args)}", node)

        def num(e: Expr) -> None:
            if not (isinstance(e.type, Elem) and e.type.is_num):
                raise c.error(up, f"argument must be a number, not {e.type}", node)

        from function_blocks.st.compiler import _MATH1

        if up in _MATH1:
            need(1)
            num(args[0])
            a = args[0]
            if up == "ABS":
                return _expr(f"abs({a.code})", a.type)
            if up == "SQRT" and a.simple:
                return _expr(f"(_sqrt({a.code}) if {a.code} >= 0.0 else _NAN)", T.LREAL)
            return _expr(f"{_MATH1[up]}({a.code})", T.LREAL)
        if up == "EXPT":
            need(2)
            num(args[0])
            num(args[1])
            return _expr(f"_rt.expt({args[0].code}, {args[1].code})", T.LREAL)
        if up in ("MIN", "MAX"):
            if len(args) < 2:
                raise c.error(up, "takes at least 2 arguments", node)
            typ = args[0].type
            for a in args:
                num(a)
                typ = T.common_numeric(typ, a.type)
            return _expr(f"{up.lower()}({', '.join(a.code for a in args)})", typ)
        if up == "LIMIT":
            need(3)
            for a in args:
                num(a)
            typ = T.common_numeric(T.common_numeric(args[0].type, args[1].type), args[2].type)
            return _expr(f"_rt.limit({', '.join(a.code for a in args)})", typ)
        if up == "SEL":
            need(3)
            g = args[0]
            if not (isinstance(g.type, Elem) and g.type.is_bool):
                raise c.error("SEL", "G must be BOOL", node)
            return _expr(f"({args[2].code} if {g.code} else {args[1].code})",
                         _join(args[1].type, args[2].type))
        if up == "MUX":
            if len(args) < 2:
                raise c.error("MUX", "needs K and at least one input", node)
            return _expr(f"_rt.mux({', '.join(a.code for a in args)})", args[1].type)
        if up == "MOVE":
            need(1)
            return args[0]
        if up == "TRUNC" or up.startswith("TRUNC_"):
            need(1)
            num(args[0])
            return _expr(f"_rt.trunc({args[0].code})", T.DINT)
        if up == "CONCAT":
            for a in args:
                if not (isinstance(a.type, Elem) and a.type.is_string):
                    raise c.error("CONCAT", f"arguments must be STRING, not {a.type}", node)
            return _expr(f"({' + '.join(a.code for a in args)})", T.STRING)
        if up == "LEN":
            need(1)
            return _expr(f"len({args[0].code})", T.DINT)
        if up in ("LEFT", "RIGHT"):
            need(2)
            s, n = args[0].code, args[1].code
            code = f"{s}[:{n}]" if up == "LEFT" else f"({s}[-{n}:] if {n} > 0 else '')"
            return _expr(code, T.STRING)
        if up == "MID":
            need(3)
            return _expr(f"_rt.mid({', '.join(a.code for a in args)})", T.STRING)
        if up == "FIND":
            need(2)
            return _expr(f"_rt.find({args[0].code}, {args[1].code})", T.DINT)
        conv = _conversion_target(up)
        if conv is not None:
            need(1)
            return self.conversion(conv, args[0], node)
        raise c.error("call", f"unknown function {up} (not a standard function and not "
                      "declared in the sources)", node)

    def conversion(self, target: str, a: Expr, node: Any) -> Expr:
        if not isinstance(a.type, Elem):
            raise self.c.error(f"TO_{target}", f"cannot convert {a.type}", node)
        if a.type.name in ("TIME", "LTIME"):
            raise self.c.unsupported(node, "TIME conversion")
        if target in T.REAL_TYPES:
            if a.type.is_string:
                return _expr(f"_rt.to_real({a.code})", T.Elem(target))
            return _expr(f"float({a.code})", T.Elem(target))
        if target in T.INT_TYPES:
            return _expr(f"_rt.to_int({a.code}, {target!r})", T.Elem(target))
        if target == "BOOL":
            return _expr(f"_rt.to_bool({a.code})", T.BOOL)
        return _expr(f"_rt.to_string({a.code})", T.STRING)

    # --- variables ------------------------------------------------------------------
    def variable(self, node: Any, write: bool) -> Expr:
        c = self.c
        if isinstance(node, tf.SimpleVariable):
            head, elements = node, []
        elif isinstance(node, tf.MultiElementVariable):
            head, elements = node.name, node.elements
        else:
            raise c.unsupported(node, type(node).__name__)
        if head.dereferenced:
            raise c.unsupported(node, "dereference ^")
        name = str(head.name)
        sym = self.symbols.get(name.lower())
        if sym is None:
            raise c.error("name", f"{name} is not declared in {self.pou.name}", node)
        if sym.section == "CONSTANT":
            if write:
                raise c.error("assignment", f"{name} is a constant", node)
            if elements:
                raise c.unsupported(node, "constant array/structure")
            return _expr(sym.code, sym.type, True)
        code, typ = sym.code, sym.type
        simple = True
        for el in elements:
            if getattr(el, "dereferenced", False):
                raise c.unsupported(node, "dereference ^")
            if isinstance(el, tf.FieldSelector):
                fname = str(el.field.name)
                if isinstance(typ, StructT):
                    f = typ.fields.get(fname.lower())
                    if f is None:
                        raise c.error("name", f"{typ} has no field {fname}", node)
                    code, typ = f"{code}.{f[0]}", f[1]
                elif isinstance(typ, FBT):
                    m = typ.members.get(fname.lower())
                    if m is None or (m[2] == "VAR" and typ.st):
                        raise c.error("name", f"{typ} has no input/output {fname}", node)
                    if write and m[2] == "VAR_OUTPUT":
                        raise c.error("assignment", f"{typ}.{fname} is an output", node)
                    code, typ = f"{code}.{m[0]}", m[1]
                else:
                    raise c.error("name", f"{name} has no fields (type {typ})", node)
            elif isinstance(el, tf.SubscriptList):
                if not isinstance(typ, ArrayT):
                    raise c.error("index", f"{name} is not an array", node)
                if len(el.subscripts) != len(typ.dims):
                    raise c.error("index", f"{name} has {len(typ.dims)} dimension(s)", node)
                for sub, (lo, hi) in zip(el.subscripts, typ.dims, strict=True):
                    code = f"{code}[{self.index(sub, lo, hi, name)}]"
                typ = typ.elem
                simple = False
            else:  # pragma: no cover
                raise c.unsupported(node, type(el).__name__)
        return _expr(code, typ, simple)

    def index(self, sub: Any, lo: int, hi: int, name: str) -> str:
        e = self.expr(sub)
        if not (isinstance(e.type, Elem) and e.type.is_int):
            raise self.c.error("index", f"index of {name} must be an integer", sub)
        try:
            k = int(e.code)
        except ValueError:
            k = None
        if k is not None:
            if not lo <= k <= hi:
                raise self.c.error("index", f"{name}[{k}] outside [{lo}..{hi}]", sub)
            return str(k - lo)
        v = e.code if e.simple else self.c.new_temp("i")
        off = f"{v} - {lo}" if lo else v
        check = (f"({off} if {lo} <= {v} <= {hi} else _rt.out_of_range("
                 f"{self.c.file!r}, {self.c.line}, {name!r}, {v}, {lo}, {hi}))")
        if e.simple:
            return check
        return f"({v} := {e.code}, {check})[1]"


_FORMAL_NAMES = {
    "LIMIT": ("MN", "IN", "MX"), "SEL": ("G", "IN0", "IN1"), "EXPT": ("IN1", "IN2"),
    "MOVE": ("IN",), "TRUNC": ("IN",), "LEN": ("IN",), "LEFT": ("IN", "L"),
    "RIGHT": ("IN", "L"), "MID": ("IN", "L", "P"), "FIND": ("IN1", "IN2"),
    "ABS": ("IN",), "SQRT": ("IN",), "EXP": ("IN",), "LN": ("IN",), "LOG": ("IN",),
    "SIN": ("IN",), "COS": ("IN",), "TAN": ("IN",),
}  # fmt: skip


def _conversion_target(up: str) -> str | None:
    if up.startswith("TO_") and up[3:] in _CONV_TARGETS:
        return up[3:]
    if "_TO_" in up:
        src, _, dst = up.partition("_TO_")
        if dst in _CONV_TARGETS and (src in _CONV_TARGETS or src in ("TIME", "LTIME")):
            if src in ("TIME", "LTIME"):
                return None
            return dst
    return None


def _join(a: STType, b: STType) -> STType:
    if isinstance(a, Elem) and isinstance(b, Elem) and a.is_num and b.is_num:
        return T.common_numeric(a, b)
    return a


def _expr(code: str, typ: STType, simple: bool = False) -> Expr:
    from function_blocks.st.compiler import Expr

    return Expr(code, typ, simple)
