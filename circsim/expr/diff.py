"""Symbolic differentiation of a tree with respect to one signal or `time`.

compile.py builds the exact partial derivatives of a behavioural expression once, so that
Newton gets a true Jacobian without finite differences. Results are simplified as they are
built (simplify.py). Conventions at non-smooth points, chosen so that Newton never sees
inf/nan from the derivative of a well-defined value:
- step-like functions (stp, u, sgn, floor, ceil, int, nint), comparisons and logic: 0;
- abs' = sgn(x)·x' (0 at x = 0); min/max follow the active argument (ties: the first);
  limit/u2 pass x' inside the closed band and 0 outside; uramp passes x' for x > 0;
- table' is the slope of the active segment (right-hand segment at a knot, 0 outside);
- sqrt'(x) = sqrt_deriv(x), which holds 1/(2 sqrt x) finite below 1e-24 (5e11 there); the
  same floor applies to b·x**(b-1) in the derivatives of x**b, pow, pwr and pwrs when the
  exponent b < 1 is not an integer (valve laws such as pwrs(dp, 0.5) at dp = 0);
- mod(x, y)' = x' - int(x/y)·y' (away from the jumps).
The tree must already be substituted: a user-function call here is an error.
"""

from __future__ import annotations

import math

from circsim.errors import NotSupportedError, UnresolvedNameError
from circsim.expr.builtins import ARITY, DERIV_FLOOR, STEP_LIKE
from circsim.expr.depth import deep
from circsim.expr.nodes import (
    COMPARISONS,
    LOGIC,
    Binary,
    Call,
    Const,
    Expr,
    Name,
    Signal,
    Ternary,
    Unary,
)
from circsim.expr.simplify import ONE, ZERO, add, call, div, mul, neg, power, sub, ternary


def _b(op: str, a: Expr, b: Expr) -> Expr:
    return Binary(op, a, b)


def _c(f: str, *args: Expr) -> Expr:
    return call(f, tuple(args))


def _depends(e: Expr, var: Signal | str) -> bool:
    from circsim.expr.analysis import walk

    if isinstance(var, Signal):
        return any(isinstance(n, Signal) and n == var for n in walk(e))
    return any(isinstance(n, Name) and n.name == var for n in walk(e))


def _guard(base: Expr, exponent: Expr, absolute: bool) -> Expr:
    """The base to use in b·base**(b-1): held at DERIV_FLOOR near 0 when b < 1 is not an
    integer (the slope of x**0.5 at 0 is 5e11, as for sqrt, instead of inf). For |x| (pwr,
    pwrs) any exponent is guarded; for pow(x, y) a variable y is not (x may be negative)."""
    if isinstance(exponent, Const):
        v = exponent.value
        if v >= 1.0 or float(v).is_integer():
            return base
    elif not absolute:
        return base
    return call("max", (base, Const(DERIV_FLOOR)))


@deep
def diff(expr: Expr, var: Signal | str) -> Expr:
    """d expr / d var, where var is a Signal or the name `time`."""
    if isinstance(var, str):
        var = var.lower()
    memo: dict[Expr, Expr] = {}

    def d(e: Expr) -> Expr:
        if e in memo:
            return memo[e]
        r = _d(e)
        memo[e] = r
        return r

    def _d(e: Expr) -> Expr:
        if isinstance(e, Const):
            return ZERO
        if isinstance(e, Name):
            return ONE if isinstance(var, str) and e.name == var else ZERO
        if isinstance(e, Signal):
            return ONE if e == var else ZERO
        if isinstance(e, Unary):
            return neg(d(e.arg)) if e.op == "-" else d(e.arg) if e.op == "+" else ZERO
        if isinstance(e, Ternary):
            return ternary(e.cond, d(e.a), d(e.b))
        if isinstance(e, Binary):
            return binary(e)
        if isinstance(e, Call):
            return function(e)
        raise TypeError(f"not an expression node: {e!r}")

    def binary(e: Binary) -> Expr:
        op, a, b = e.op, e.left, e.right
        if op in COMPARISONS or op in LOGIC:
            return ZERO
        da, db = d(a), d(b)
        if op == "+":
            return add(da, db)
        if op == "-":
            return sub(da, db)
        if op == "*":
            return add(mul(da, b), mul(a, db))
        if op == "/":
            if db == ZERO:
                return div(da, b)
            return sub(div(da, b), div(mul(a, db), mul(b, b)))
        if op == "**":
            return pow_rule(a, b, da, db)
        raise TypeError(f"unknown operator {op!r}")

    def pow_rule(
        a: Expr, b: Expr, da: Expr, db: Expr, base: Expr | None = None, absolute: bool = False
    ) -> Expr:
        """d(base**b) where base = a (pow) or |a| (pwr, absolute=True); da is d(base)."""
        base = a if base is None else base
        term_a = ZERO
        if da != ZERO:
            term_a = mul(mul(b, power(_guard(base, b, absolute), sub(b, ONE))), da)
        term_b = ZERO
        if db != ZERO:
            term_b = mul(mul(power(base, b), _c("log", base)), db)
        return add(term_a, term_b)

    def minmax(e: Call) -> Expr:
        args = e.args
        if len(args) > 2:
            return d(Call(e.func, (Call(e.func, args[:-1]), args[-1])))
        a, b = args
        cmp = "<=" if e.func == "min" else ">="
        return ternary(_b(cmp, a, b), d(a), d(b))

    def function(e: Call) -> Expr:
        f, args = e.func, e.args
        if f not in ARITY:
            raise UnresolvedNameError(f"unknown function '{f}' (substitute user functions first)")
        if f in ("ddt", "sdt", "idt"):
            raise NotSupportedError(f"not supported yet: derivative of {f}()")
        if f in STEP_LIKE:
            return ZERO
        if f in ("min", "max"):
            return minmax(e)
        if f == "if":
            return ternary(args[0], d(args[1]), d(args[2]))
        if f == "limit":
            x, lo, hi = args
            lo2, hi2 = _c("min", lo, hi), _c("max", lo, hi)
            return d(_c("min", _c("max", x, lo2), hi2))
        if f == "u2":
            return d(_c("min", _c("max", args[0], ZERO), ONE))
        if f == "table":
            if any(_depends(p, var) for p in args[1:]):
                raise NotSupportedError(
                    "not supported yet: derivative of table() whose points depend on the variable"
                )
            dx = d(args[0])
            return mul(call("table_slope", args), dx) if dx != ZERO else ZERO
        if f in ("pow", "pwr", "pwrs", "atan2", "mod", "fmod"):
            a, b = args
            da, db = d(a), d(b)
            if f == "pow":
                return pow_rule(a, b, da, db)
            if f == "pwr":
                return pow_rule(a, b, mul(_c("sgn", a), da), db, base=_c("abs", a), absolute=True)
            if f == "pwrs":
                # sgn(a)|a|^b: d/da = b|a|^(b-1) (sgn² = 1), d/db = sgn(a)|a|^b ln|a|.
                abs_a = _c("abs", a)
                term_a = ZERO
                if da != ZERO:
                    term_a = mul(mul(b, power(_guard(abs_a, b, True), sub(b, ONE))), da)
                term_b = ZERO
                if db != ZERO:
                    term_b = mul(mul(e, _c("log", abs_a)), db)
                return add(term_a, term_b)
            if f == "atan2":  # atan2(y, x)
                num = sub(mul(b, da), mul(a, db))
                return div(num, add(mul(a, a), mul(b, b))) if num != ZERO else ZERO
            # mod / fmod; a constant modulus (the usual mod(time, T)) contributes nothing
            if db == ZERO:
                return da
            return sub(da, mul(_c("int", div(a, b)), db))
        (x,) = args
        dx = d(x)
        if dx == ZERO:
            return ZERO
        return mul(outer(f, x, e), dx)

    def outer(f: str, x: Expr, e: Expr) -> Expr:
        """d f(x) / dx for the one-argument functions."""
        if f == "abs":
            return _c("sgn", x)
        if f == "sqrt":
            return _c("sqrt_deriv", x)
        if f == "sqrt_deriv":  # -1/4 x^-3/2 in the unguarded region
            return ternary(_b(">", x, Const(1e-24)), mul(Const(-0.25), power(x, Const(-1.5))), ZERO)
        if f == "exp":
            return e
        if f in ("log", "ln"):
            return div(ONE, x)
        if f == "log10":
            return div(Const(1.0 / math.log(10.0)), x)
        if f == "sin":
            return _c("cos", x)
        if f == "cos":
            return neg(_c("sin", x))
        if f == "tan":
            return add(ONE, mul(e, e))
        if f == "asin":
            return div(ONE, _c("sqrt", sub(ONE, mul(x, x))))
        if f == "acos":
            return neg(div(ONE, _c("sqrt", sub(ONE, mul(x, x)))))
        if f in ("atan", "arctan"):
            return div(ONE, add(ONE, mul(x, x)))
        if f == "sinh":
            return _c("cosh", x)
        if f == "cosh":
            return _c("sinh", x)
        if f == "tanh":
            return sub(ONE, mul(e, e))
        if f == "asinh":
            return div(ONE, _c("sqrt", add(mul(x, x), ONE)))
        if f == "acosh":
            return div(ONE, _c("sqrt", sub(mul(x, x), ONE)))
        if f == "atanh":
            return div(ONE, sub(ONE, mul(x, x)))
        if f == "uramp":
            return ternary(_b(">", x, ZERO), ONE, ZERO)
        raise NotSupportedError(f"not supported yet: derivative of {f}()")

    return d(expr)
