"""Simplifying node constructors and constant folding.

`diff` builds derivatives with these constructors so that `d(3*V(a))/dV(a)` is `3`, not
`0*V(a) + 3*1`; `substitute` folds each constant subtree to one Const with `fold`. Only
identities that hold for finite values are used (0*x -> 0, x*1 -> x, x+0 -> x, x**1 -> x,
a ternary with a constant condition picks its branch). A constant subtree whose value is a
math domain error (`log(-1)`) is left unfolded: the compiled function then yields nan at run
time, and `evaluate` reports the error in words. This module does not resolve names.
"""

from __future__ import annotations

from circsim.errors import CircsimError
from circsim.expr.builtins import STATEFUL, STRICT
from circsim.expr.evaluate import evaluate
from circsim.expr.nodes import Binary, Call, Const, Expr, Ternary, Unary

ZERO = Const(0.0)
ONE = Const(1.0)


def _is(e: Expr, v: float) -> bool:
    return isinstance(e, Const) and e.value == v


def _try_const(e: Expr) -> Expr:
    try:
        return Const(evaluate(e), off=e.off)
    except CircsimError:
        return e


def add(a: Expr, b: Expr, off: int | None = None) -> Expr:
    if isinstance(a, Const) and isinstance(b, Const):
        return Const(a.value + b.value, off=off)
    if _is(a, 0.0):
        return b
    if _is(b, 0.0):
        return a
    if isinstance(b, Unary) and b.op == "-":
        return Binary("-", a, b.arg, off=off)
    return Binary("+", a, b, off=off)


def sub(a: Expr, b: Expr, off: int | None = None) -> Expr:
    if isinstance(a, Const) and isinstance(b, Const):
        return Const(a.value - b.value, off=off)
    if _is(b, 0.0):
        return a
    if _is(a, 0.0):
        return neg(b, off)
    return Binary("-", a, b, off=off)


def mul(a: Expr, b: Expr, off: int | None = None) -> Expr:
    # 0*x -> 0 first, even for x = inf: a zero partial derivative times anything stays 0.
    if _is(a, 0.0) or _is(b, 0.0):
        return Const(0.0, off=off)
    if isinstance(a, Const) and isinstance(b, Const):
        return Const(a.value * b.value, off=off)
    if _is(a, 1.0):
        return b
    if _is(b, 1.0):
        return a
    if _is(a, -1.0):
        return neg(b, off)
    if _is(b, -1.0):
        return neg(a, off)
    return Binary("*", a, b, off=off)


def div(a: Expr, b: Expr, off: int | None = None) -> Expr:
    if isinstance(a, Const) and isinstance(b, Const) and b.value != 0.0:
        return Const(a.value / b.value, off=off)
    if _is(a, 0.0) and not _is(b, 0.0):
        return Const(0.0, off=off)
    if _is(b, 1.0):
        return a
    return Binary("/", a, b, off=off)


def power(a: Expr, b: Expr, off: int | None = None) -> Expr:
    if _is(b, 1.0):
        return a
    if _is(b, 0.0):
        return Const(1.0, off=off)
    return (
        _try_const(Binary("**", a, b, off=off)) if _all_const(a, b) else Binary("**", a, b, off=off)
    )


def neg(a: Expr, off: int | None = None) -> Expr:
    if isinstance(a, Const):
        return Const(-a.value, off=off)
    if isinstance(a, Unary) and a.op == "-":
        return a.arg
    return Unary("-", a, off=off)


def ternary(c: Expr, a: Expr, b: Expr, off: int | None = None) -> Expr:
    if isinstance(c, Const):
        return a if c.value != 0.0 else b
    if a == b:
        return a
    return Ternary(c, a, b, off=off)


def binary(op: str, a: Expr, b: Expr, off: int | None = None) -> Expr:
    if op == "+":
        return add(a, b, off)
    if op == "-":
        return sub(a, b, off)
    if op == "*":
        return mul(a, b, off)
    if op == "/":
        return div(a, b, off)
    if op == "**":
        return power(a, b, off)
    e = Binary(op, a, b, off=off)
    return _try_const(e) if _all_const(a, b) else e


def unary(op: str, a: Expr, off: int | None = None) -> Expr:
    if op == "-":
        return neg(a, off)
    if op == "+":
        return a
    e = Unary(op, a, off=off)
    return _try_const(e) if isinstance(a, Const) else e


def call(func: str, args: tuple[Expr, ...], off: int | None = None) -> Expr:
    if func == "if":
        return ternary(args[0], args[1], args[2], off)
    e = Call(func, args, off=off)
    if func in STRICT and func not in STATEFUL and _all_const(*args):
        return _try_const(e)
    return e


def _all_const(*es: Expr) -> bool:
    return all(isinstance(x, Const) for x in es)


def rebuild(e: Expr, kids: tuple[Expr, ...]) -> Expr:
    """`e` with new children, simplified."""
    if isinstance(e, Binary):
        return binary(e.op, kids[0], kids[1], e.off)
    if isinstance(e, Unary):
        return unary(e.op, kids[0], e.off)
    if isinstance(e, Ternary):
        return ternary(kids[0], kids[1], kids[2], e.off)
    if isinstance(e, Call):
        return call(e.func, kids, e.off)
    return e


def fold(e: Expr) -> Expr:
    """Fold every constant subtree (bottom-up) and apply the trivial identities."""
    from circsim.expr.nodes import children

    kids = children(e)
    if not kids:
        return e
    return rebuild(e, tuple(fold(k) for k in kids))
