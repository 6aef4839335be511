"""Statements and expressions of one POU body → lines of Python (used by the compiler).

Integer stores wrap to the target's IEC width (``types.wrap_code``) unless the value is
known to fit (``Expr.bounded``); TIME values are integers (ms, LTIME ns); a standard
block's time member (float seconds) is converted at the call. Every loop back-edge checks
the watchdog's deadline (``runtime.WATCHDOG``).
"""

from __future__ import annotations

import ast
from typing import TYPE_CHECKING, Any

from blark import transform as tf

from function_blocks.st import types as T
from function_blocks.st.errors import STError
from function_blocks.st.model import FORMAL_NAMES, MATH1, POINTER_REASON, POU, Expr, Symbol
from function_blocks.st.types import FBT, ArrayT, Elem, EnumT, StructT, STType

if TYPE_CHECKING:
    from function_blocks.st.compiler import Compiler

_CMP = {"=": "==", "<>": "!=", "<": "<", ">": ">", "<=": "<=", ">=": ">="}
_CONV_TARGETS = T.INT_TYPES | T.REAL_TYPES | T.TIME_TYPES | {"BOOL", "STRING", "WSTRING"}
_CONV_SOURCES = _CONV_TARGETS | {"DATE", "TOD", "DT", "TIME_OF_DAY", "DATE_AND_TIME"}
_DATE_NAMES = {"TIME_OF_DAY": "TOD", "DATE_AND_TIME": "DT"}
CHECK_EVERY = 32
"""Loop back-edges between two reads of the watchdog's clock."""


def _expr(code: str, typ: STType, simple: bool = False, bounded: bool = False) -> Expr:
    return Expr(code, typ, simple, bounded)


class Scope:
    """Name resolution and code generation inside one POU."""

    def __init__(self, comp: Compiler, pou: POU) -> None:
        self.c = comp
        self.pou = pou
        self.symbols: dict[str, Symbol] = {}
        self.loop_depth = 0
        self.calls: set[str] = set()
        self.return_code: str | None = None  # what RETURN returns (None: an FB body)
        self.fbt = pou.fbt  # THIS (an FB body or METHOD), None in a FUNCTION
        self.has_loops = False

    def add(self, sym: Symbol) -> None:
        self.symbols[sym.name.lower()] = sym

    # --- statements -----------------------------------------------------------------
    def statements(self, stl: Any) -> list[str]:
        if stl is None:
            return []
        lines: list[str] = []
        for st in stl.statements:
            self.c.line, self.c.column = self.c.position(st)
            lines += self.statement(st)
        return lines

    def block(self, stl: Any) -> list[str]:
        lines = self.statements(stl)
        return ["    " + ln for ln in lines] or ["    pass"]

    def loop_body(self, stl: Any, what: str, node: Any) -> list[str]:
        """A loop's body, led by the watchdog's deadline check (the back-edge: every
        iteration, also after CONTINUE, passes it)."""
        line, _ = self.c.position(node)
        self.loop_depth += 1
        body = self.block(stl)
        self.loop_depth -= 1
        if not self.c.loop_checks:
            return body
        self.has_loops = True
        # the clock is read every CHECK_EVERY back-edges of the POU (a counter shared by
        # all its loops, nested ones included): reading it is far dearer than the count
        return ["    _wc -= 1", "    if not _wc:", f"        _wc = {CHECK_EVERY}",
                f"        if _clock() > _WD.deadline: _rt.watchdog_expired("
                f"{self.c.file!r}, {line}, {what!r})", *body]

    def prologue(self) -> list[str]:
        """The lines a POU's code starts with (the loop checks' counter, if it loops)."""
        return [f"_wc = {CHECK_EVERY}"] if self.has_loops else []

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
            cond = self.cond(st.expression)
            return [f"while {cond}:", *self.loop_body(st.statements, "WHILE loop", st)]
        if isinstance(st, tf.RepeatStatement):
            first = c.new_temp("first")
            body = self.loop_body(st.statements, "REPEAT loop", st)
            return [f"{first} = True",
                    f"while {first} or not {self.cond(st.expression)}:",
                    f"    {first} = False", *body]
        if isinstance(st, (tf.ExitStatement, tf.ContinueStatement)):
            what = "EXIT" if isinstance(st, tf.ExitStatement) else "CONTINUE"
            if not self.loop_depth:
                raise c.error(what, "outside a loop", st)
            return ["break" if what == "EXIT" else "continue"]
        if isinstance(st, tf.ReturnStatement):
            return [f"return {self.return_code}"] if self.return_code else ["return"]
        if isinstance(st, tf.FunctionCallStatement):
            return self.call_statement(st)
        if isinstance(st, tf.NoOpStatement):
            return ["pass"]
        raise self.refused_statement(st)

    def refused_statement(self, st: Any) -> STError:
        c = self.c
        if isinstance(st, (tf.JumpStatement, tf.LabeledStatement)):
            return c.unsupported(st, "JMP/label")
        if isinstance(st, (tf.SetStatement, tf.ResetStatement)):
            return c.unsupported(st, "S=/R= (write IF x THEN y := TRUE; END_IF)")
        if isinstance(st, tf.ReferenceAssignmentStatement):
            return c.error("REF=", POINTER_REASON, st)
        if isinstance(st, tf.ChainedFunctionCallStatement):
            return c.unsupported(st, "chained call a().b()")
        return c.unsupported(st, type(st).__name__.replace("Statement", "").upper() or None)

    def assignment(self, st: Any) -> list[str]:
        if len(st.variables) == 1 and isinstance(st.expression, tf.FunctionCall):
            pou = self.user_pou(st.expression)
            if pou is not None and self.has_outputs(pou):
                return self.function_with_outputs(st.expression, pou, st.variables[0])
        value = self.expr(st.expression)
        targets = [self.target(v) for v in st.variables]
        if len(targets) == 1:
            code, typ = targets[0]
            return [f"{code} = {self.coerce(value, typ, st.expression)}"]
        tmp = self.c.new_temp("v")  # a := b := expr: evaluate once
        return [f"{tmp} = {value.code}"] + [
            f"{code} = {self.coerce(_expr(tmp, value.type, True, value.bounded), typ, st)}"
            for code, typ in targets
        ]

    def coerce(self, value: Expr, target: STType, node: Any) -> str:
        """Python code storing ``value`` into a variable of type ``target``."""
        vt = value.type
        if isinstance(target, EnumT) or isinstance(vt, EnumT):
            if str(vt) == str(target):
                return value.code
            raise self.c.error("assignment", f"cannot assign {vt} to {target} (convert "
                               "explicitly, e.g. TO_INT / a CASE)", node)
        if isinstance(target, Elem):
            if not isinstance(vt, Elem):
                raise self.c.error("assignment", f"cannot assign {vt} to {target}", node)
            code = self.coerce_elem(value, vt, target)
            if code is not None:
                return code
            if target.is_int and vt.is_real:
                raise self.c.error("assignment", f"{vt} to {target} needs a conversion "
                                   f"(e.g. {vt.name.replace('ANY_', 'L')}_TO_{target})", node)
            raise self.c.error("assignment", f"cannot assign {vt} to {target}", node)
        if isinstance(target, FBT):
            raise self.c.error("assignment", f"an FB instance ({target}) is not assignable",
                               node)
        if str(vt) != str(target):
            raise self.c.error("assignment", f"cannot assign {vt} to {target}", node)
        return self.c.copy_code(value.code, target)

    @staticmethod
    def coerce_elem(value: Expr, vt: Elem, target: Elem) -> str | None:
        if target.is_real:
            if vt.is_int:
                return f"float({value.code})" if not value.code.lstrip("-").isdigit() \
                    else repr(float(int(value.code)))
            return value.code if vt.is_real else None
        if target.is_int:
            if not vt.is_int:
                return None
            if value.bounded and T.fits(vt, target):
                return value.code
            if value.code.lstrip("-").isdigit():
                lo, hi = target.int_range or (0, 0)
                v = int(value.code)
                if lo <= v <= hi:
                    return value.code
            return T.wrap_code(value.code, target)
        if target == T.TIME_S:  # a standard block's time input: float seconds
            if vt.is_time:
                return f"({value.code}) * {T.TIME_UNIT_NS[vt.name] * 1e-9!r}"
            return None
        if target.is_string:
            return _string_store(value, vt, target.length) if vt.is_string else None
        return value.code if vt.name == target.name else None

    def target(self, var: Any) -> tuple[str, STType]:
        e = self.variable(var, write=True)
        return e.code, e.type

    def case(self, st: Any) -> list[str]:
        sel = self.expr(st.expression)
        if not (isinstance(sel.type, EnumT) or
                (isinstance(sel.type, Elem) and (sel.type.is_int or sel.type.is_bool))):
            raise self.c.error("CASE", f"selector must be an integer or an enumeration, not "
                               f"{sel.type}", st)
        tmp = sel.code if sel.simple else self.c.new_temp("case")
        lines = [] if sel.simple else [f"{tmp} = {sel.code}"]
        kw = "if"
        for el in st.cases:
            conds = []
            for m in el.matches:
                if isinstance(m, tf.PartialSubrange):
                    lo, hi = self.label(m.start, sel.type), self.label(m.stop, sel.type)
                    conds.append(f"{lo!r} <= {tmp} <= {hi!r}")
                else:
                    conds.append(f"{tmp} == {self.label(m, sel.type)!r}")
            lines += [f"{kw} {' or '.join(conds)}:", *self.block(el.statements)]
            kw = "elif"
        if st.else_clause is not None:
            if kw == "if":
                return lines + self.statements(st.else_clause.statements)
            lines += ["else:", *self.block(st.else_clause.statements)]
        return lines

    def label(self, node: Any, sel: STType) -> Any:
        """The value of a CASE label: a literal, a VAR CONSTANT or an enum value."""
        if isinstance(sel, EnumT):
            text = str(node.name) if isinstance(node, tf.EnumeratedValue) else str(node)
            if "." not in text and text.lower() in self.c.consts:
                return self.c.consts[text.lower()].const_value
            return self.c.enum_value(sel, text)
        value, typ = self.c.const_expr(node)
        if isinstance(typ, EnumT) or not (isinstance(typ, Elem) and (typ.is_int or
                                                                      typ.is_bool)):
            raise self.c.error("CASE", f"label {node} is not a {sel} constant", node)
        return value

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
        body = self.loop_body(st.statements, "FOR loop", st)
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
        special = self.special_call(st)
        if special is not None:
            return special
        name = st.name
        inst = self.variable(name, write=False)
        if not isinstance(inst.type, FBT):
            raise self.c.error("call", f"{name} is not a function block instance", st)
        fbt = inst.type
        tmp = self.c.new_temp("fb")
        lines = [f"{tmp} = {inst.code}"]
        after: list[str] = []
        given: set[str] = set()
        for p in st.parameters:
            if isinstance(p, tf.OutputParameterAssignment):
                after += self.fb_output(fbt, tmp, p, st)
                continue
            if p.name is None:
                raise self.c.error("call", f"FB call {name}: inputs must be named (x := ..)", st)
            pname = str(p.name.name)
            member = fbt.members.get(pname.lower())
            if member is None or member[2] not in ("VAR_INPUT", "VAR_IN_OUT"):
                raise self.c.error("call", f"{fbt.name} has no input {pname}", p)
            given.add(pname.lower())
            if member[2] == "VAR_IN_OUT":
                lines_in, lines_out = self.in_out(tmp, member, p.value, st)
                lines += lines_in
                after += lines_out
                continue
            value = self.expr(p.value)
            lines.append(f"{tmp}.{member[0]} = {self.coerce(value, member[1], p)}")
        for low, (attr, _, sec) in fbt.members.items():
            if sec == "VAR_IN_OUT" and low not in given:
                raise self.c.error("call", f"{fbt.name}: the VAR_IN_OUT {attr} must be given in "
                                   "every call", st)
        lines.append(f"{tmp}.{'_scan' if fbt.st else 'execute'}(_dt)")
        return lines + after

    def special_call(self, st: Any) -> list[str] | None:
        """``SUPER^()``, a METHOD call, a FUNCTION called as a statement; None for an FB
        instance call."""
        name = st.name
        if isinstance(name, tf.SimpleVariable) and name.dereferenced and \
                str(name.name).upper() == "SUPER":
            base = self.fbt.base if self.fbt is not None else None
            if base is None or st.parameters:
                raise self.c.error("SUPER^()", "calls the base block's body, in a "
                                   "FUNCTION_BLOCK that EXTENDS one (no parameters)", st)
            return [f"{base.pyname}._scan(self, _dt)"]
        if self.is_method_call(name):
            return [self.method_call(st).code]
        if isinstance(name, tf.SimpleVariable) and str(name.name).lower() not in self.symbols:
            pou = self.user_pou(st)
            if pou is not None and self.has_outputs(pou):
                return self.function_with_outputs(st, pou, None)
            return [self.function_call(st).code]  # a function called for nothing (allowed)
        return None

    def in_out(self, tmp: str, member: tuple[str, STType, str], value: Any,
               node: Any) -> tuple[list[str], list[str]]:
        """VAR_IN_OUT: an array or structure is passed by reference; an elementary value is
        copied in before the call and back after it."""
        if not isinstance(value, (tf.SimpleVariable, tf.MultiElementVariable)):
            raise self.c.error("call", f"the VAR_IN_OUT {member[0]} needs a variable", node)
        src = self.variable(value, write=True)
        if str(src.type) != str(member[1]):
            raise self.c.error("call", f"the VAR_IN_OUT {member[0]} is {member[1]}, not "
                               f"{src.type}", node)
        if isinstance(member[1], (Elem, EnumT)):
            return [f"{tmp}.{member[0]} = {src.code}"], [f"{src.code} = {tmp}.{member[0]}"]
        return [f"{tmp}.{member[0]} = {src.code}"], []

    def fb_output(self, fbt: FBT, tmp: str, p: Any, node: Any) -> list[str]:
        pname = str(p.name.name)
        member = fbt.members.get(pname.lower())
        if member is None or member[2] != "VAR_OUTPUT":
            raise self.c.error("call", f"{fbt.name} has no output {pname}", p)
        if p.value is None:
            return []
        code, typ = self.target(p.value)
        src = self.member_read(f"{tmp}.{member[0]}", member[1])
        if p.inverted:
            src = _expr(f"(not {src.code})", T.BOOL)
        return [f"{code} = {self.coerce(src, typ, node)}"]

    @staticmethod
    def member_read(code: str, typ: STType) -> Expr:
        if typ == T.TIME_S:
            return _expr(f"_rt.s_to_ms({code})", T.TIME)
        return _expr(code, typ, True, True)

    # --- FUNCTIONs with VAR_IN_OUT / VAR_OUTPUT ---------------------------------------
    def user_pou(self, node: Any) -> POU | None:
        name = node.name
        if not isinstance(name, tf.SimpleVariable):
            return None
        pou = self.c.pous.get(str(name.name).lower())
        return pou if pou is not None and pou.kind == "FUNCTION" else None

    @staticmethod
    def has_outputs(pou: POU) -> bool:
        return any(sec in ("VAR_IN_OUT", "VAR_OUTPUT") for _, _, sec in pou.params)

    def function_with_outputs(self, call: Any, pou: POU, target: Any) -> list[str]:
        """``[y :=] F(a, io := x, o => z)``: the function returns (result, in-outs,
        outputs), assigned back after the call."""
        outs = [p for p in pou.params if p[2] in ("VAR_IN_OUT", "VAR_OUTPUT")]
        given = {str(p.name.name).lower(): p for p in call.parameters if p.name is not None}
        args, inout_code = self.inputs_with_outputs(call, pou, given)
        tmp = self.c.new_temp("r")
        back = []
        for k, (pname, ptype, sec) in enumerate(outs, start=1):
            if sec == "VAR_IN_OUT":
                back.append(f"{inout_code[pname.lower()]} = {tmp}[{k}]")
                continue
            p = given.pop(pname.lower(), None)
            if p is not None and p.value is not None:
                code, typ = self.target(p.value)
                value = _expr(f"{tmp}[{k}]", ptype, True, True)
                back.append(f"{code} = {self.coerce(value, typ, p)}")
        if given:
            raise self.c.error("call", f"{pou.name} has no parameter {', '.join(given)}", call)
        self.calls.add(pou.name.lower())
        lines = [f"{tmp} = F_{pou.name}({', '.join(args)})"]
        if target is not None:
            assert pou.return_type is not None
            code, typ = self.target(target)
            result = _expr(f"{tmp}[0]", pou.return_type, True, True)
            lines.append(f"{code} = {self.coerce(result, typ, call)}")
        return lines + back

    def inputs_with_outputs(self, call: Any, pou: POU, given: dict[str, Any]
                            ) -> tuple[list[str], dict[str, str]]:
        """The argument codes of a FUNCTION with outputs, and each VAR_IN_OUT's variable;
        the parameters used are popped from ``given``."""
        ins = [p for p in pou.params if p[2] in ("VAR_INPUT", "VAR_IN_OUT")]
        positional = [p for p in call.parameters if p.name is None]
        args: list[str] = []
        inout_code: dict[str, str] = {}
        for k, (pname, ptype, sec) in enumerate(ins):
            p = positional[k] if k < len(positional) else given.pop(pname.lower(), None)
            if p is None and pname.lower() in pou.defaults:
                args.append(pou.defaults[pname.lower()])
                continue
            if p is None:
                what = "the VAR_IN_OUT" if sec == "VAR_IN_OUT" else "input"
                raise self.c.error("call", f"{pou.name}: {what} {pname} missing", call)
            if sec != "VAR_IN_OUT":
                args.append(self.coerce(self.expr(p.value), ptype, p))
                continue
            src = self.variable(p.value, write=True)
            if str(src.type) != str(ptype):
                raise self.c.error("call", f"{pou.name}: the VAR_IN_OUT {pname} is {ptype}, "
                                   f"not {src.type}", p)
            args.append(src.code)
            inout_code[pname.lower()] = src.code
        return args, inout_code

    # --- METHODs -------------------------------------------------------------------------
    def is_method_call(self, name: Any) -> bool:
        """``inst.M(...)``, ``THIS^.M(...)``, ``SUPER^.M(...)`` or a bare ``M(...)`` of the
        block whose body or METHOD this is."""
        if isinstance(name, tf.SimpleVariable):
            low = str(name.name).lower()
            return (not name.dereferenced and self.fbt is not None and low not in self.symbols
                    and low in self.fbt.methods)
        if not isinstance(name, tf.MultiElementVariable) or not name.elements:
            return False
        last = name.elements[-1]
        if not isinstance(last, tf.FieldSelector):
            return False
        try:
            recv = self.receiver(name)
        except STError:
            return False
        return isinstance(recv[1], FBT) and str(last.field.name).lower() in recv[1].methods

    def receiver(self, name: Any) -> tuple[str, STType, bool]:
        """(code, type, via SUPER) of the instance a method is called on."""
        if isinstance(name, tf.SimpleVariable):
            assert self.fbt is not None
            return "self", self.fbt, False
        head, rest = name.name, name.elements[:-1]
        up = str(head.name).upper()
        if up in ("THIS", "SUPER") and head.dereferenced and self.fbt is not None:
            if up == "SUPER":
                if self.fbt.base is None or rest:
                    raise self.c.error("SUPER^", f"{self.fbt} EXTENDS no base block", name)
                return "self", self.fbt.base, True
            e = self.path("self", self.fbt, rest, "THIS", False, name, internal=True)
            return e.code, e.type, False
        if not rest:
            sym = self.symbols.get(str(head.name).lower())
            if sym is None:
                raise self.c.error("name", f"{head.name} is not declared", name)
            return sym.code, sym.type, False
        e = self.variable(tf.MultiElementVariable(head, False, rest), write=False)
        return e.code, e.type, False

    def method_call(self, node: Any) -> Expr:
        name = node.name
        code, fbt, via_super = self.receiver(name)
        assert isinstance(fbt, FBT)
        mname = str(name.name) if isinstance(name, tf.SimpleVariable) else \
            str(name.elements[-1].field.name)
        m = fbt.methods[mname.lower()]
        args: list[str] = []
        named = {str(p.name.name).lower(): p for p in node.parameters if p.name is not None}
        positional = [p for p in node.parameters if p.name is None]
        if len(positional) > len(m.params):
            raise self.c.error("call", f"{m.name} takes {len(m.params)} inputs", node)
        for k, (pname, ptype) in enumerate(m.params):
            p = positional[k] if k < len(positional) else named.pop(pname.lower(), None)
            if p is None:
                raise self.c.error("call", f"{m.name}: input {pname} missing", node)
            if isinstance(p, tf.OutputParameterAssignment):
                raise self.c.error("call", f"{m.name} has no outputs (=>)", node)
            args.append(self.coerce(self.expr(p.value), ptype, p))
        if named:
            raise self.c.error("call", f"{m.name} has no input {', '.join(named)}", node)
        tail = "".join(", " + a for a in args)
        call = f"{m.owner}.{m.pyname}(self, _dt{tail})" if via_super else \
            f"{code}.{m.pyname}(_dt{tail})"
        return _expr(call, m.returns if m.returns is not None else T.Elem("VOID"), False, True)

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
            return _expr(code, typ, True, True)
        if isinstance(node, (tf.SimpleVariable, tf.MultiElementVariable)):
            return self.variable(node, write=False)
        if isinstance(node, tf.ParenthesizedExpression):
            return self.expr(node.expr)
        if isinstance(node, tf.UnaryOperation):
            return self.unary(node)
        if isinstance(node, tf.BinaryOperation):
            return self.binary(node)
        if isinstance(node, tf.FunctionCall):
            return self.function_call(node)
        if isinstance(node, tf.EnumeratedValue):
            value, typ = c.const_expr(node)
            return _expr(repr(value), typ, True, True)
        raise c.unsupported(node, type(node).__name__)

    def unary(self, node: Any) -> Expr:
        c = self.c
        e = self.expr(node.expr)
        op = str(node.op).upper()
        t = e.type
        if op == "NOT":
            if isinstance(t, Elem) and t.is_bool:
                return _expr(f"(not {e.code})", T.BOOL)
            if isinstance(t, Elem) and t.is_int:
                rng = t.int_range
                if rng is not None and rng[0] == 0:  # unsigned: complement within the width
                    return _expr(f"({rng[1]} ^ {e.code})" if e.bounded else
                                 f"(~{e.code} & {rng[1]})", t, False, True)
                return _expr(f"(~{e.code})", t, False, e.bounded)
            raise c.error("NOT", f"operand must be BOOL or a bit string, not {t}", node)
        if not (isinstance(t, Elem) and (t.is_num or t.is_time)):
            raise c.error(op, f"operand must be a number, not {t}", node)
        return _expr(f"({op}{e.code})", t)

    def binary(self, node: Any) -> Expr:
        c = self.c
        op = str(node.op).upper()
        a, b = self.expr(node.left), self.expr(node.right)
        ta, tb = a.type, b.type
        if isinstance(ta, EnumT) or isinstance(tb, EnumT):
            if op in ("=", "<>") and str(ta) == str(tb):
                return _expr(f"({a.code} {_CMP[op]} {b.code})", T.BOOL)
            raise c.error(op, f"an enumeration can only be compared (= <>) with its own "
                          f"values, not {ta} {op} {tb}", node)
        if not (isinstance(ta, Elem) and isinstance(tb, Elem)):
            raise c.error(op, f"operands must be elementary, not {ta} and {tb}", node)
        if op in _CMP:
            ok = (ta.is_num and tb.is_num) or (ta.name == tb.name) or \
                (ta.is_string and tb.is_string)
            if not ok:
                raise c.error(op, f"cannot compare {ta} with {tb}", node)
            return _expr(f"({a.code} {_CMP[op]} {b.code})", T.BOOL)
        if op in ("AND", "&", "OR", "XOR", "AND_THEN", "OR_ELSE"):
            return self.logical(op, a, b, ta, tb, node)
        if ta.is_time or tb.is_time:
            return self.time_arith(op, a, b, node)
        if ta.name in ("DATE", "TOD", "DT") or tb.name in ("DATE", "TOD", "DT"):
            raise c.error(op, "arithmetic on DATE, TOD and DT is not supported by the softplc "
                          "ST compiler (convert to an integer first)", node)
        if not (ta.is_num and tb.is_num):
            raise c.error(op, f"operands must be numbers, not {ta} and {tb}", node)
        return self.arith(op, a, b, T.common_numeric(ta, tb), node)

    def logical(self, op: str, a: Expr, b: Expr, ta: Elem, tb: Elem, node: Any) -> Expr:
        """AND, OR, XOR on BOOL (short-circuit as IEC allows) or bitwise on integers."""
        if ta.is_bool and tb.is_bool:
            py = {"AND": "and", "&": "and", "AND_THEN": "and", "OR": "or",
                  "OR_ELSE": "or", "XOR": "!="}[op]
            return _expr(f"({a.code} {py} {b.code})", T.BOOL)
        if ta.is_int and tb.is_int and op in ("AND", "&", "OR", "XOR"):
            py = {"AND": "&", "&": "&", "OR": "|", "XOR": "^"}[op]
            bounded = a.bounded and b.bounded and "ANY_INT" not in (ta.name, tb.name)
            return _expr(f"({a.code} {py} {b.code})", T.common_numeric(ta, tb), False,
                         bounded)
        raise self.c.error(op, f"operands must both be BOOL or integers, not {ta}, {tb}",
                           node)

    def arith(self, op: str, a: Expr, b: Expr, rt: Elem, node: Any) -> Expr:
        """+ - * / MOD ** on numbers of the common type ``rt``."""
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
                raise self.c.error("MOD", "operands must be integers", node)
            return _expr(f"_rt.imod({a.code}, {b.code})", rt)
        if op == "**":
            return _expr(f"_rt.expt({a.code}, {b.code})", T.LREAL)
        raise self.c.unsupported(node, f"operator {op}")

    def time_arith(self, op: str, a: Expr, b: Expr, node: Any) -> Expr:
        """TIME ± TIME, TIME * number, number * TIME, TIME / number (IEC ADD_TIME,
        MUL_TIME, DIV_TIME): exact on the integer ms (LTIME ns); a real factor rounds."""
        ta, tb = a.type, b.type
        assert isinstance(ta, Elem) and isinstance(tb, Elem)
        if op in ("+", "-") and ta.name == tb.name:
            return _expr(f"({a.code} {op} {b.code})", ta)
        if op == "*" and (ta.is_time != tb.is_time):
            t, n = (a, b) if ta.is_time else (b, a)
            if isinstance(n.type, Elem) and n.type.is_int:
                return _expr(f"({t.code} * {n.code})", t.type)
            if isinstance(n.type, Elem) and n.type.is_real:
                return _expr(f"_rt.round_half_away({t.code} * {n.code})", t.type)
        if op == "/" and ta.is_time and tb.is_num:
            if tb.is_int:
                return _expr(f"_rt.idiv({a.code}, {b.code})", ta)
            return _expr(f"_rt.round_half_away(_rt.rdiv({a.code}, {b.code}))", ta)
        raise self.c.error(op, f"{ta} {op} {tb} is not a TIME operation (TIME ± TIME, "
                           "TIME * number, TIME / number)", node)

    def function_call(self, node: Any) -> Expr:
        c = self.c
        if node.dereferenced:
            raise c.error("dereference ^", POINTER_REASON, node)
        if self.is_method_call(node.name):
            return self.method_call(node)
        if not isinstance(node.name, tf.SimpleVariable):
            raise c.unsupported(node, "call of this expression")
        name = str(node.name.name)
        up = name.upper()
        sym = self.symbols.get(name.lower())
        if sym is not None and isinstance(sym.type, FBT):
            raise c.error("call", f"{name} is an FB instance: call it as a statement", node)
        pou = c.pous.get(name.lower())
        if pou is not None and pou.kind == "FUNCTION" and self.has_outputs(pou):
            raise c.error("call", f"{pou.name} has VAR_IN_OUT/VAR_OUTPUT: call it as a "
                          "statement or as the whole right-hand side of an assignment", node)
        args, named = self.arguments(name, node)
        if pou is not None and pou.kind == "FUNCTION":
            return self.user_function(pou, args, named, node)
        if named:
            formal = FORMAL_NAMES.get(up)
            if formal is None or len(args):
                raise c.error("call", f"{name}: named arguments not supported here", node)
            args = [named.pop(f) for f in formal if f in named]
            if named:
                raise c.error("call", f"{name}: unknown parameter(s) {', '.join(named)}", node)
        return self.standard_function(up, args, node)

    def arguments(self, name: str, node: Any) -> tuple[list[Expr], dict[str, Expr]]:
        """The positional and the named (upper-case name) arguments of a call."""
        args: list[Expr] = []
        named: dict[str, Expr] = {}
        for p in node.parameters:
            if isinstance(p, tf.OutputParameterAssignment):
                raise self.c.error("call", f"{name} has no outputs (=>)", node)
            if p.name is None:
                if named:
                    raise self.c.error("call", f"{name}: positional after named argument",
                                       node)
                args.append(self.expr(p.value))
            else:
                named[str(p.name.name).upper()] = self.expr(p.value)
        return args, named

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
            elif pname.lower() in pou.defaults:
                codes.append(pou.defaults[pname.lower()])
                continue
            else:
                raise self.c.error("call", f"{pou.name}: input {pname} missing", node)
            codes.append(self.coerce(val, ptype, node))
        if named:
            raise self.c.error("call", f"{pou.name} has no input {', '.join(named)}", node)
        assert pou.return_type is not None
        self.calls.add(pou.name.lower())
        return _expr(f"F_{pou.name}({', '.join(codes)})", pou.return_type, False, True)

    def standard_function(self, up: str, args: list[Expr], node: Any) -> Expr:
        c = self.c

        def need(n: int) -> None:
            if len(args) != n:
                raise c.error(up, f"takes {n} argument(s), got {len(args)}", node)

        def num(e: Expr, time_ok: bool = False) -> None:
            ok = isinstance(e.type, Elem) and (e.type.is_num or (time_ok and e.type.is_time))
            if not ok:
                raise c.error(up, f"argument must be a number, not {e.type}", node)

        if up in MATH1:
            need(1)
            num(args[0], up == "ABS")
            return self.math1(up, args[0])
        if up == "EXPT":
            need(2)
            num(args[0])
            num(args[1])
            return _expr(f"_rt.expt({args[0].code}, {args[1].code})", T.LREAL)
        if up in ("MIN", "MAX", "LIMIT"):
            return self.min_max(up, args, node)
        if up == "SEL":
            need(3)
            g = args[0]
            if not (isinstance(g.type, Elem) and g.type.is_bool):
                raise c.error("SEL", "G must be BOOL", node)
            return _expr(f"({args[2].code} if {g.code} else {args[1].code})",
                         _join(args[1].type, args[2].type),
                         False, args[1].bounded and args[2].bounded)
        if up == "MUX":
            if len(args) < 2:
                raise c.error("MUX", "needs K and at least one input", node)
            return _expr(f"_rt.mux({', '.join(a.code for a in args)})", args[1].type,
                         False, all(a.bounded for a in args[1:]))
        if up == "MOVE":
            need(1)
            return args[0]
        if up == "TRUNC" or up.startswith("TRUNC_"):
            need(1)
            num(args[0])
            return _expr(f"_rt.trunc({args[0].code})", T.DINT)
        if up in ("SHL", "SHR", "ROL", "ROR"):
            return self.shift(up, args, node)
        string = self.string_function(up, args, node)
        if string is not None:
            return string
        conv = _conversion(up)
        if conv is not None:
            need(1)
            return self.conversion(conv[0], conv[1], args[0], node)
        raise c.error("call", f"unknown function {up} (not a standard function and not "
                      "declared in the sources)", node)

    @staticmethod
    def math1(up: str, a: Expr) -> Expr:
        if up == "ABS":
            return _expr(f"abs({a.code})", a.type)
        if up == "SQRT" and a.simple:
            return _expr(f"(_sqrt({a.code}) if {a.code} >= 0.0 else _NAN)", T.LREAL)
        return _expr(f"{MATH1[up]}({a.code})", T.LREAL)

    def min_max(self, up: str, args: list[Expr], node: Any) -> Expr:
        c = self.c
        if up == "LIMIT" and len(args) != 3:
            raise c.error(up, f"takes 3 argument(s), got {len(args)}", node)
        if len(args) < 2:
            raise c.error(up, "takes at least 2 arguments", node)
        types = [a.type for a in args]
        if all(isinstance(t, Elem) and t.is_time for t in types):
            if len({str(t) for t in types}) != 1:
                raise c.error(up, "TIME and LTIME arguments cannot be mixed", node)
            typ: Elem = types[0]  # type: ignore[assignment]
        else:
            typ = T.ANY_INT
            for a in args:
                if not (isinstance(a.type, Elem) and a.type.is_num):
                    raise c.error(up, f"argument must be a number, not {a.type}", node)
                typ = T.common_numeric(typ, a.type)
        codes = ", ".join(a.code for a in args)
        bounded = all(a.bounded for a in args)
        if up == "LIMIT":
            return _expr(f"_rt.limit({codes})", typ, False, bounded)
        return _expr(f"{up.lower()}({codes})", typ, False, bounded)

    def shift(self, up: str, args: list[Expr], node: Any) -> Expr:
        if len(args) != 2:
            raise self.c.error(up, f"takes 2 argument(s), got {len(args)}", node)
        x, n = args
        if not (isinstance(x.type, Elem) and x.type.int_range and x.type.int_range[0] == 0):
            raise self.c.error(up, f"IN must be a bit string (BYTE, WORD, DWORD, LWORD) or an "
                               f"unsigned integer, not {x.type}", node)
        bits = x.type.int_range[1].bit_length()
        mask = x.type.int_range[1]
        if up == "SHL":
            return _expr(f"(({x.code} << {n.code}) & {mask})", x.type, False, True)
        if up == "SHR":
            return _expr(f"({x.code} >> {n.code})", x.type, False, x.bounded)
        return _expr(f"_rt.rotate({x.code}, {n.code}, {bits}, {up == 'ROL'})", x.type, False,
                     True)

    def string_function(self, up: str, args: list[Expr], node: Any) -> Expr | None:
        c = self.c
        if up == "CONCAT":
            for a in args:
                if not (isinstance(a.type, Elem) and a.type.is_string):
                    raise c.error("CONCAT", f"arguments must be STRING, not {a.type}", node)
            return _expr(f"({' + '.join(a.code for a in args)})", T.STRING)
        want = {"LEN": 1, "LEFT": 2, "RIGHT": 2, "MID": 3, "FIND": 2}.get(up)
        if want is None:
            return None
        if len(args) != want:
            raise c.error(up, f"takes {want} argument(s), got {len(args)}", node)
        if up == "LEN":
            return _expr(f"len({args[0].code})", T.DINT)
        if up in ("LEFT", "RIGHT"):
            s, n = args[0].code, args[1].code
            code = f"{s}[:{n}]" if up == "LEFT" else f"({s}[-{n}:] if {n} > 0 else '')"
            return _expr(code, T.STRING)
        if up == "MID":
            return _expr(f"_rt.mid({', '.join(a.code for a in args)})", T.STRING)
        return _expr(f"_rt.find({args[0].code}, {args[1].code})", T.DINT)

    def conversion(self, source: str | None, target: str, a: Expr, node: Any) -> Expr:
        """``X_TO_Y`` / ``TO_Y``: reals round half away from zero, integers wrap; TIME is
        ms (LTIME ns), as CODESYS' TIME_TO_* conversions."""
        c = self.c
        st = a.type.base if isinstance(a.type, EnumT) else a.type
        if not isinstance(st, Elem):
            raise c.error(f"TO_{target}", f"cannot convert {a.type}", node)
        if source is not None and _DATE_NAMES.get(source, source) != st.name and not (
                source in T.INT_TYPES | T.REAL_TYPES and st.name in ("ANY_INT", "ANY_REAL")):
            raise c.error(f"{source}_TO_{target}", f"the argument is {st}, not {source}", node)
        tt = T.Elem("STRING" if target == "WSTRING" else target)
        code = self.convert_code(st, tt, a.code)
        if code is None:
            raise c.error(f"TO_{target}", f"cannot convert {st} to {target}", node)
        return _expr(code, tt, False, tt.is_int)

    @staticmethod
    def convert_code(st: Elem, tt: Elem, code: str) -> str | None:
        if st.is_time and tt.is_time:
            f, g = T.TIME_UNIT_NS[st.name], T.TIME_UNIT_NS[tt.name]
            return code if f == g else f"({code} * {f // g})" if f > g else \
                f"_rt.idiv({code}, {g // f})"
        if tt.is_string:
            if st.is_time:
                return f"_rt.time_to_string({code}, {st.name!r})"
            return f"_rt.to_string({code})"
        if tt.is_bool:
            return f"_rt.to_bool({code})"
        return _numeric_conversion(st, tt, code)

    # --- variables ------------------------------------------------------------------
    def variable(self, node: Any, write: bool) -> Expr:
        c = self.c
        if isinstance(node, tf.SimpleVariable):
            head, elements = node, []
        elif isinstance(node, tf.MultiElementVariable):
            head, elements = node.name, node.elements
        else:
            raise c.unsupported(node, type(node).__name__)
        up = str(head.name).upper()
        if up in ("THIS", "SUPER") and head.dereferenced:
            if self.fbt is None or not elements:
                raise c.error(f"{up}^", "refers to the FUNCTION_BLOCK whose body or METHOD "
                              "this is (THIS^.member)", node)
            return self.path("self", self.fbt, elements, up, write, node, internal=True)
        if head.dereferenced or getattr(node, "dereferenced", False):
            raise c.error("dereference ^", POINTER_REASON, node)
        name = str(head.name)
        sym = self.symbols.get(name.lower())
        if sym is None:
            return self.not_a_variable(name, elements, write, node)
        if sym.section == "CONSTANT":
            if write:
                raise c.error("assignment", f"{name} is a constant", node)
            if elements:
                raise c.unsupported(node, "constant array/structure")
            return _expr(sym.code, sym.type, True, True)
        return self.path(sym.code, sym.type, elements, name, write, node)

    def path(self, code: str, typ: STType, elements: list, name: str, write: bool, node: Any,
             internal: bool = False) -> Expr:
        """Apply ``.member`` and ``[index]`` selectors to ``code`` of type ``typ``."""
        c = self.c
        simple = True
        for el in elements:
            if getattr(el, "dereferenced", False):
                raise c.error("dereference ^", POINTER_REASON, node)
            if isinstance(el, tf.FieldSelector):
                code, typ = self.field(code, typ, str(el.field.name), name, write, node,
                                       internal)
                internal = False
                if typ == T.TIME_S and not write:
                    return self.member_read(code, typ)
            elif isinstance(el, tf.SubscriptList):
                if not isinstance(typ, ArrayT):
                    raise c.error("index", f"{name} is not an array", el)
                if len(el.subscripts) != len(typ.dims):
                    raise c.error("index", f"{name} has {len(typ.dims)} dimension(s)", el)
                for sub, (lo, hi) in zip(el.subscripts, typ.dims, strict=True):
                    code = f"{code}[{self.index(sub, lo, hi, name)}]"
                typ = typ.elem
                simple = False
            else:  # pragma: no cover
                raise c.unsupported(node, type(el).__name__)
        return _expr(code, typ, simple, True)

    def not_a_variable(self, name: str, elements: list, write: bool, node: Any) -> Expr:
        """``E_State.Running`` or an unqualified ``Running``: an enum value (constant)."""
        c = self.c
        enum = c.enums.get(name.lower())
        if enum is not None and len(elements) == 1 and isinstance(elements[0], tf.FieldSelector):
            if write:
                raise c.error("assignment", f"{name}.{elements[0].field.name} is a constant",
                              node)
            value = c.enum_value(enum, f"{name}.{elements[0].field.name}")
            return _expr(repr(value), enum, True, True)
        if not elements:
            found = c.bare_enum_value(name)
            if found is not None and not write:
                return _expr(repr(found[1]), found[0], True, True)
        raise c.error("name", f"{name} is not declared in {self.pou.name}", node)

    def field(self, code: str, typ: STType, fname: str, name: str, write: bool,
              node: Any, internal: bool = False) -> tuple[str, STType]:
        c = self.c
        if isinstance(typ, StructT):
            f = typ.fields.get(fname.lower())
            if f is None:
                raise c.error("name", f"{typ} has no member {fname}", node)
            return f"{code}.{f[0]}", f[1]
        if isinstance(typ, FBT):
            m = typ.members.get(fname.lower())
            if m is None or (m[2] == "VAR" and typ.st and not internal):
                raise c.error("name", f"{typ} has no input/output {fname}", node)
            if write and m[2] == "VAR_OUTPUT" and not internal:
                raise c.error("assignment", f"{typ}.{fname} is an output", node)
            return f"{code}.{m[0]}", m[1]
        raise c.error("name", f"{name} has no members (type {typ})", node)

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


def _conversion(up: str) -> tuple[str | None, str] | None:
    """``X_TO_Y`` → (X, Y), ``TO_Y`` → (None, Y); None when ``up`` is neither."""
    if up.startswith("TO_") and up[3:] in _CONV_TARGETS:
        return None, up[3:]
    if "_TO_" in up:
        src, _, dst = up.partition("_TO_")
        if dst in _CONV_TARGETS and src in _CONV_SOURCES:
            return src, dst
    return None


def _string_store(value: Expr, vt: Elem, n: int | None) -> str:
    """A STRING value stored into STRING(n): cut to n characters, as on a PLC, unless it
    is known to fit (a literal, or a STRING(m) with m <= n)."""
    if n is None or (vt.length is not None and vt.length <= n):
        return value.code
    if value.simple and value.code[:1] in ("'", '"'):
        try:
            if len(ast.literal_eval(value.code)) <= n:
                return value.code
        except (ValueError, SyntaxError):
            pass
    return f"{value.code}[:{n}]"


def _numeric_conversion(st: Elem, tt: Elem, code: str) -> str | None:
    """To a REAL, an integer or TIME (None: not a conversion of ``st``)."""
    countable = st.is_num or st.is_time or st.name in ("DATE", "TOD", "DT")
    if tt.is_real:
        if st.is_string:
            return f"_rt.to_real({code})"
        return f"float({code})" if countable else None
    if tt.is_int:
        ok = countable or st.is_bool or st.is_string
        return f"_rt.to_int({code}, {tt.name!r})" if ok else None
    if tt.is_time:
        return f"_rt.to_time({code})" if st.is_num or st.is_string else None
    return None


def _join(a: STType, b: STType) -> STType:
    if isinstance(a, Elem) and isinstance(b, Elem) and a.is_num and b.is_num:
        return T.common_numeric(a, b)
    return a
