"""Constant evaluation of a tree: `.PARAM` values, folded subtrees, test oracles.

Walks the tree directly (it is used once per parameter, not per time step; the simulation
uses compile.py). Unlike the compiled functions, it refuses math domain errors with an
ElaborationError in words ("log of a negative number") and free names with an
UnresolvedNameError, because a parameter value that is inf or nan is always a mistake.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping

from circsim.errors import ElaborationError, SourcePos, UnresolvedNameError
from circsim.expr.builtins import STRICT, power
from circsim.expr.depth import deep
from circsim.expr.nodes import Binary, Call, Const, Expr, Name, Signal, Ternary, Unary

_CMP = {
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}


def _at(pos: SourcePos | None, off: int | None) -> SourcePos | None:
    if pos is None or off is None:
        return pos
    return pos.at_col(pos.col + off)


@deep
def evaluate(expr: Expr, env: Mapping[str, float] = {}, pos: SourcePos | None = None) -> float:  # noqa: B006
    """The value of `expr` with names from `env` (and `pi`); signals are not allowed."""

    def go(e: Expr) -> float:
        if isinstance(e, Const):
            return e.value
        if isinstance(e, Name):
            if e.name in env:
                return float(env[e.name])
            if e.name == "pi":
                return math.pi
            raise UnresolvedNameError(f"unknown parameter '{e.name}'", _at(pos, e.off))
        if isinstance(e, Binary):
            op = e.op
            if op == "&&":
                return 1.0 if go(e.left) != 0.0 and go(e.right) != 0.0 else 0.0
            if op == "||":
                return 1.0 if go(e.left) != 0.0 or go(e.right) != 0.0 else 0.0
            a, b = go(e.left), go(e.right)
            try:
                if op in _CMP:
                    return 1.0 if _CMP[op](a, b) else 0.0
                if op in "+-*/":
                    if op == "/" and b == 0.0:
                        raise ElaborationError("division by zero")
                    r = (
                        a + b
                        if op == "+"
                        else a - b
                        if op == "-"
                        else a * b
                        if op == "*"
                        else a / b
                    )
                    if not math.isfinite(r) and math.isfinite(a) and math.isfinite(b):
                        raise ElaborationError(f"overflow in {a:g} {op} {b:g}")
                    return r
                if op == "**":
                    return power(a, b)
            except ElaborationError as err:
                raise ElaborationError(err.message, _at(pos, e.off)) from None
            raise ElaborationError(f"unknown operator '{op}'", _at(pos, e.off))
        if isinstance(e, Unary):
            a = go(e.arg)
            if e.op == "-":
                return -a
            if e.op == "!":
                return 0.0 if a != 0.0 else 1.0
            if e.op == "+":
                return a
            raise ElaborationError(f"unknown operator '{e.op}'", _at(pos, e.off))
        if isinstance(e, Ternary):
            return go(e.a) if go(e.cond) != 0.0 else go(e.b)
        if isinstance(e, Call):
            if e.func == "if":
                c, a, b = e.args
                return go(a) if go(c) != 0.0 else go(b)
            f = STRICT.get(e.func)
            if f is None:
                raise UnresolvedNameError(f"unknown function '{e.func}'", _at(pos, e.off))
            args = [go(a) for a in e.args]
            try:
                return float(f(*args))
            except ElaborationError as err:
                raise type(err)(err.message, _at(pos, e.off)) from None
            except (ValueError, OverflowError, ZeroDivisionError) as err:
                raise ElaborationError(f"{e.func}(): {err}", _at(pos, e.off)) from None
        if isinstance(e, Signal):
            raise UnresolvedNameError(
                f"{e.kind.upper()}({','.join(e.args)}) has no value in a constant expression",
                _at(pos, e.off),
            )
        raise TypeError(f"not an expression node: {e!r}")

    return go(expr)


def not_constant_reason(expr: Expr) -> str:
    """Why a substituted tree did not fold to one number, in words for an error message:
    it reads time or signals, or (every leaf a number) one of its operations has no value,
    e.g. `it cannot be evaluated: division by zero`."""
    from circsim.errors import CircsimError
    from circsim.expr.analysis import free_names, signals_of

    if signals_of(expr) or free_names(expr):
        return "it depends on time or signals"
    try:
        evaluate(expr)
    except CircsimError as exc:
        return f"it cannot be evaluated: {exc.message}"
    return "it did not reduce to a number"
