"""Substituted expression trees → C, for the compiled transient kernel.

The C twin of `circsim.expr.compile`'s Python backend: the same code generator (`_Gen`:
common subexpressions hoisted into locals, long chains cut), with C spelling and every
numeric constant lifted into the kernel's parameter array, so that netlists differing only
in values (the variants of a `.STEP`) share one compiled kernel. The helper functions it
calls (`cs_sgn`, `cs_limit`, `cs_table`, …) are defined in devlib.c with the rules of
`circsim.expr.builtins`. C follows IEEE rules where the Python backend falls back to numpy
(division by zero, domain errors), which gives the same inf/nan. It does no I/O and
compiles nothing.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

from circsim.errors import KernelUnsupported
from circsim.expr import builtins as bi
from circsim.expr.compile import _Gen
from circsim.expr.nodes import COMPARISONS, Binary, Const, Expr, Signal, Unary

_C1 = {
    "sqrt": "sqrt",
    "exp": "exp",
    "log": "log",
    "ln": "log",
    "log10": "log10",
    "sin": "sin",
    "cos": "cos",
    "tan": "tan",
    "asin": "asin",
    "acos": "acos",
    "atan": "atan",
    "arctan": "atan",
    "sinh": "sinh",
    "asinh": "asinh",
    "acosh": "acosh",
    "atanh": "atanh",
    "cosh": "cosh",
    "tanh": "tanh",
    "sgn": "cs_sgn",
    "nint": "cs_nint",
    "sqrt_deriv": "cs_sqrt_deriv",
    "abs": "fabs",
    "floor": "cs_floor",
    "ceil": "cs_ceil",
    "int": "cs_trunc",
}

_TEMP = re.compile(r"^(_[tb]\d+) = (.*)$")


class CGen(_Gen):
    """`_Gen` speaking C; `param(v)` stores a constant and returns its C lvalue."""

    def __init__(self, inputs: Sequence[Signal], param: Callable[[float], str], temp: float):
        super().__init__("python", inputs, {}, temp)
        self.param = param

    def const(self, v: float) -> str:
        return self.param(float(v))

    def select(self, c: str, a: str, b: str) -> str:
        return f"({c} ? {a} : {b})"

    def raw_cond(self, e: Expr) -> str:
        if isinstance(e, Binary) and e.op in COMPARISONS:
            return f"({self.value(e.left)} {e.op} {self.value(e.right)})"
        if isinstance(e, Binary) and e.op in ("&&", "||"):
            return f"({self.cond(e.left)} {e.op} {self.cond(e.right)})"
        if isinstance(e, Unary) and e.op == "!":
            return f"(!{self.cond(e.arg)})"
        return f"({self.value(e)} != 0.0)"

    def power(self, a: str, exponent: Expr) -> str:
        return f"pow({a}, {self.value(exponent)})"  # CPython's float ** int is C pow too

    def builtin(self, f: str, args, v: list[str]) -> str:
        if f in _C1:
            return f"{_C1[f]}({v[0]})"
        if f == "pow":
            return self.power(v[0], args[1])
        if f == "pwr":
            return f"pow(fabs({v[0]}), {v[1]})"
        if f == "pwrs":
            return f"cs_pwrs({v[0]}, {v[1]})"
        if f == "atan2":
            return f"atan2({v[0]}, {v[1]})"
        if f in ("min", "max"):
            code = v[0]
            for x in v[1:]:  # Python's min/max: left to right, the first of equals
                code = f"cs_{f}({code}, {x})"
            return code
        if f == "limit":
            return f"cs_limit({v[0]}, {v[1]}, {v[2]})"
        if f in ("stp", "u"):
            return f"(({v[0]}) > 0.0 ? 1.0 : 0.0)"
        if f == "u2":
            return f"cs_limit({v[0]}, 0.0, 1.0)"
        if f == "uramp":
            return f"cs_max({v[0]}, 0.0)"
        if f in ("mod", "fmod"):
            return f"fmod({v[0]}, {v[1]})"
        raise KernelUnsupported(f"{f}()")

    def table(self, f: str, args) -> str:
        x = self.value(args[0])
        pts = args[1:]
        if not all(isinstance(p, Const) for p in pts):
            # points of signals or time: an array of this evaluation (a C99 literal)
            fn = "cs_table_dyn" if f == "table" else "cs_table_slope_dyn"
            values = ", ".join(self.value(p) for p in pts)
            return f"{fn}({x}, (const double[]){{{values}}}, {len(pts) // 2})"
        xs, ys = bi.split_table([p.value for p in pts])
        first = self.param(xs[0])
        for v in (*xs[1:], *ys):
            self.param(v)
        base = first[len("c->prm[") : -1]
        fn = "cs_table" if f == "table" else "cs_table_slope"
        return f"{fn}({x}, c->prm + {base}, {len(xs)})"

    def c_lines(self) -> list[str]:
        out = []
        for line in self.lines:
            m = _TEMP.match(line)
            if m is None:  # pragma: no cover - _Gen writes only these
                raise AssertionError(line)
            kind = "int" if m.group(1).startswith("_b") else "double"
            out.append(f"const {kind} {m.group(1)} = {m.group(2)};")
        return out


def c_function_body(
    roots: Sequence[Expr], inputs: Sequence[Signal], param: Callable[[float], str], temp: float
) -> tuple[list[str], list[str]]:
    """(C statements, C expressions of the roots) with `u0…` standing for the inputs."""
    gen = CGen(inputs, param, temp)
    gen.plan(roots)
    outs = [gen.value(r) for r in roots]
    return gen.c_lines(), outs


def c_branch_body(
    roots: Sequence[Expr], inputs: Sequence[Signal], param: Callable[[float], str], temp: float
) -> tuple[list[str], list[str]]:
    """As `c_function_body`, but the roots that are conditionals on one condition are
    evaluated in an `if`/`else`, each arm with its own common subexpressions, so a
    piecewise device law (a junction's regions, with its derivatives) computes only the
    region it is in; `c_function_body` hoists what the value and its derivatives share
    out of the conditional and computes every region. The same values, operation for
    operation, as the Python backend's conditional expressions."""
    from circsim.expr.nodes import Ternary

    outs = [f"_o{k}" for k in range(len(roots))]
    lines = [f"double {', '.join(outs)};"]

    def emit(rs: list[Expr], names: list[str]) -> list[str]:
        cond = next((r.cond for r in rs if isinstance(r, Ternary)), None)
        if cond is None:
            body, codes = c_function_body(rs, inputs, param, temp)
            return [*body, *(f"{n} = {c};" for n, c in zip(names, codes, strict=True))]
        gen = CGen(inputs, param, temp)
        gen.plan([cond])
        test = gen.cond(cond)
        arms = []
        for side in ("a", "b"):
            arm = [getattr(r, side) if isinstance(r, Ternary) and r.cond == cond else r for r in rs]
            arms.append(emit(arm, names))
        return ["{", *gen.c_lines(), f"if ({test}) {{", *arms[0], "} else {", *arms[1], "}", "}"]

    return lines + emit(list(roots), outs), outs
