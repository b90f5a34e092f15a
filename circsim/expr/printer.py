"""Tree -> expression text that `parse_expr` reads back to an equal tree.

Used for messages, for writing translated decks (e.g. for ngspice cross-checks) and by the
round-trip property test. Parentheses are added only where precedence needs them; numbers
are printed with `repr`, so they read back bit-exact (inf as 1e999; nan has no spelling and
prints as `nan`, which would read back as a name).
"""

from __future__ import annotations

import math

from circsim.expr.depth import deep
from circsim.expr.nodes import Binary, Call, Const, Expr, Name, Signal, Ternary, Unary

# Same levels as the parser: 0 ternary, 1 ||, 2 &&, 3 equality, 4 relational, 5 additive,
# 6 multiplicative, 7 unary, 8 power, 9 atom.
_PREC = {"||": 1, "&&": 2, "==": 3, "!=": 3, "<": 4, "<=": 4, ">": 4, ">=": 4}
_PREC |= {"+": 5, "-": 5, "*": 6, "/": 6, "**": 8}


def _prec(e: Expr) -> int:
    if isinstance(e, Ternary):
        return 0
    if isinstance(e, Binary):
        return _PREC[e.op]
    if isinstance(e, Unary):
        return 7
    if isinstance(e, Const) and (e.value < 0 or math.copysign(1.0, e.value) < 0):
        return 7  # printed with a leading '-'
    return 9


def _number(v: float) -> str:
    if math.isinf(v):
        return "1e999" if v > 0 else "-1e999"
    return repr(float(v))


@deep
def to_text(e: Expr) -> str:
    """Expression text for a tree (round-trips through parse_expr)."""

    def wrap(sub: Expr, need: int) -> str:
        text = go(sub)
        return text if _prec(sub) >= need else f"({text})"

    def go(e: Expr) -> str:
        if isinstance(e, Const):
            return _number(e.value)
        if isinstance(e, Name):
            return e.name
        if isinstance(e, Signal):
            return f"{e.kind}({','.join(e.args)})"
        if isinstance(e, Call):
            return f"{e.func}({', '.join(go(a) for a in e.args)})"
        if isinstance(e, Unary):
            arg = e.arg
            # "-(2.0)" keeps a Unary over a literal; "-2.0" would read back as Const(-2.0).
            # "-(x ** 2)" rather than the equivalent but surprising "-x ** 2".
            if (isinstance(arg, Const) and _prec(arg) == 9) or _prec(arg) == 8:
                return f"{e.op}({go(arg)})"
            return e.op + wrap(arg, 7)
        if isinstance(e, Binary):
            p = _PREC[e.op]
            if e.op == "**":
                return f"{wrap(e.left, 9)} ** {wrap(e.right, 7)}"
            return f"{wrap(e.left, p)} {e.op} {wrap(e.right, p + 1)}"
        if isinstance(e, Ternary):
            return f"{wrap(e.cond, 1)} ? {go(e.a)} : {go(e.b)}"
        raise TypeError(f"not an expression node: {e!r}")

    return go(e)
