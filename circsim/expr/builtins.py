"""The table of built-in expression functions: names, argument counts, constant semantics.

The parser checks call arities against `ARITY`; `evaluate` (and constant folding in
`substitute`) uses `STRICT`, whose functions raise ElaborationError with a plain message on
a math domain error. The compiled backends have their own code templates (compile.py); the
helpers they share with this module (`nint`, `table_value`, `table_slope`, ...) live here so
that both agree. This module knows nothing about trees or text.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence

from circsim.errors import ElaborationError

# name -> (min args, max args or None for "any number"). Internal functions created by
# `diff` (table_slope, sqrt_deriv) are listed so that printed derivatives parse back.
ARITY: dict[str, tuple[int, int | None]] = {
    **{
        f: (1, 1)
        for f in (
            "abs sqrt exp log ln log10 sin cos tan asin acos atan arctan sinh cosh tanh "
            "asinh acosh atanh "
            "sgn stp u u2 uramp floor ceil int nint ddt sdt idt sqrt_deriv"
        ).split()
    },
    **{f: (2, 2) for f in "pow pwr pwrs atan2 mod fmod".split()},
    "min": (2, None),
    "max": (2, None),
    "limit": (3, 3),
    "if": (3, 3),
    "table": (3, None),
    "table_slope": (3, None),
}

# Functions whose value is piecewise constant: their derivative is zero (away from jumps).
STEP_LIKE = frozenset(("sgn", "stp", "u", "floor", "ceil", "int", "nint", "table_slope"))

# Functions that need simulator state and cannot be compiled into a pure function.
STATEFUL = frozenset(("ddt", "sdt", "idt"))

# Below this argument, d sqrt(x)/dx (and d x**b/dx for 0 < b < 1) is held at its value here,
# so Newton sees a large finite slope instead of inf at x = 0 (the values stay exact).
DERIV_FLOOR = SQRT_DERIV_FLOOR = 1e-24


def arity_text(name: str) -> str:
    lo, hi = ARITY[name]
    if name in ("table", "table_slope"):
        return "x followed by one or more x,y pairs"
    if hi is None:
        return f"at least {lo} arguments"
    return f"{lo} argument" + ("s" if lo != 1 else "")


def arity_ok(name: str, n: int) -> bool:
    lo, hi = ARITY[name]
    if n < lo or (hi is not None and n > hi):
        return False
    return not (name in ("table", "table_slope") and n % 2 == 0)


def sgn(x: float) -> float:
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0 if x == 0.0 else x


def nint(x: float) -> float:
    """Round half away from zero (C `round`); x - trunc(x) is exact, so no 0.49999.. trap.
    The sign of a zero result follows x, as in C and numpy (nint(-0.4) is -0.0)."""
    t = float(math.trunc(x))
    if abs(x - t) >= 0.5:
        t += math.copysign(1.0, x)
    return math.copysign(t, x)


# math.floor/ceil/trunc return ints, losing the sign of a zero result (ceil(-0.5) is -0.0
# in C and numpy); copysign restores it, since a nonzero result always has the sign of x.
def ffloor(x: float) -> float:
    return math.copysign(float(math.floor(x)), x)


def fceil(x: float) -> float:
    return math.copysign(float(math.ceil(x)), x)


def ftrunc(x: float) -> float:
    return math.copysign(float(math.trunc(x)), x)


def limit(x: float, lo: float, hi: float) -> float:
    if lo > hi:
        lo, hi = hi, lo
    return lo if x < lo else hi if x > hi else x


def sqrt_deriv(x: float) -> float:
    """d sqrt(x)/dx = 1/(2 sqrt x), held finite below SQRT_DERIV_FLOOR."""
    return 0.5 / math.sqrt(x if x > SQRT_DERIV_FLOOR else SQRT_DERIV_FLOOR)


def table_value(x: float, xs: Sequence[float], ys: Sequence[float]) -> float:
    """Linear interpolation in (xs, ys), clamped to the end values outside."""
    if x != x:
        return x
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    k = bisect_right(xs, x) - 1
    if not 0 <= k < len(xs) - 1:  # only with nan points (from a non-constant table)
        return math.nan
    x0, x1 = xs[k], xs[k + 1]
    return ys[k] + (ys[k + 1] - ys[k]) * (x - x0) / (x1 - x0)


def table_slope(x: float, xs: Sequence[float], ys: Sequence[float]) -> float:
    """The slope of the active segment of table_value (0 outside; right segment at a knot)."""
    if x != x:
        return x
    if x < xs[0] or x >= xs[-1]:
        return 0.0
    k = bisect_right(xs, x) - 1
    if not 0 <= k < len(xs) - 1:
        return math.nan
    return (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k])


def split_table(args: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(xs, ys) from the flat x1,y1,x2,y2,... list; x must not decrease. Equal x points
    are a jump: at the point itself the last of them holds (right-continuous, as a PWL
    source's equal time points), and no segment divides by their zero width."""
    xs = tuple(args[0::2])
    ys = tuple(args[1::2])
    for a, b in zip(xs, xs[1:], strict=False):
        if not b >= a:
            raise ElaborationError(f"table() x points must not decrease, got {a:g} then {b:g}")
    return xs, ys


def _domain(msg: str) -> ElaborationError:
    return ElaborationError(msg)


def _log(x: float, name: str = "log") -> float:
    if x < 0.0:
        raise _domain(f"{name} of a negative number ({x:g})")
    if x == 0.0:
        raise _domain(f"{name} of zero")
    return math.log10(x) if name == "log10" else math.log(x)


def _sqrt(x: float) -> float:
    if x < 0.0:
        raise _domain(f"sqrt of a negative number ({x:g})")
    return math.sqrt(x)


def power(x: float, y: float, what: str = "power") -> float:
    """x**y with the domain errors worded for users."""
    if x == 0.0 and y < 0.0:
        raise _domain(f"{what}: zero raised to a negative power ({y:g})")
    if x < 0.0 and not float(y).is_integer() and not math.isinf(y):
        raise _domain(f"{what}: negative number ({x:g}) raised to a non-integer power ({y:g})")
    try:
        return math.pow(x, y)
    except OverflowError:
        raise _domain(f"{what}: overflow in {x:g}**{y:g}") from None


def _exp(x: float) -> float:
    try:
        return math.exp(x)
    except OverflowError:
        raise _domain(f"overflow in exp({x:g})") from None


def _hyper(f: Callable[[float], float], name: str) -> Callable[[float], float]:
    def g(x: float) -> float:
        try:
            return f(x)
        except OverflowError:
            raise _domain(f"overflow in {name}({x:g})") from None

    return g


def _bounded(
    f: Callable[[float], float], name: str, inside: Callable[[float], bool], outside: str
) -> Callable[[float], float]:
    def g(x: float) -> float:
        if not inside(x):
            raise _domain(f"{name} of a number {outside} ({x:g})")
        return f(x)

    return g


def _inverse_trig(f: Callable[[float], float], name: str) -> Callable[[float], float]:
    def g(x: float) -> float:
        if not -1.0 <= x <= 1.0:
            raise _domain(f"{name} of a number outside [-1, 1] ({x:g})")
        return f(x)

    return g


def _fmod(x: float, y: float) -> float:
    if y == 0.0:
        raise _domain("mod by zero")
    return math.fmod(x, y)


def _trig(f: Callable[[float], float], name: str) -> Callable[[float], float]:
    def g(x: float) -> float:
        try:
            return f(x)
        except ValueError:
            raise _domain(f"{name} of {x:g}") from None

    return g


def _rounder(f: Callable[[float], float]) -> Callable[[float], float]:
    def g(x: float) -> float:
        return f(x) if math.isfinite(x) else x

    return g


def _strict_table(x: float, *pts: float) -> float:
    xs, ys = split_table(pts)
    return table_value(x, xs, ys)


def _strict_table_slope(x: float, *pts: float) -> float:
    xs, ys = split_table(pts)
    return table_slope(x, xs, ys)


def _stateful(name: str) -> Callable[..., float]:
    def g(*_: float) -> float:
        from circsim.errors import NotSupportedError

        raise NotSupportedError(f"not supported yet: {name}() in a constant expression")

    return g


# Constant-evaluation semantics; `if` is lazy and handled by the evaluator itself.
STRICT: dict[str, Callable[..., float]] = {
    "abs": abs,
    "sqrt": _sqrt,
    "exp": _exp,
    "log": lambda x: _log(x, "log"),
    "ln": lambda x: _log(x, "ln"),
    "log10": lambda x: _log(x, "log10"),
    "pow": lambda x, y: power(x, y, "pow"),
    "pwr": lambda x, y: power(abs(x), y, "pwr"),
    "pwrs": lambda x, y: sgn(x) * power(abs(x), y, "pwrs"),
    "sin": _trig(math.sin, "sin"),
    "cos": _trig(math.cos, "cos"),
    "tan": _trig(math.tan, "tan"),
    "asin": _inverse_trig(math.asin, "asin"),
    "acos": _inverse_trig(math.acos, "acos"),
    "atan": math.atan,
    "arctan": math.atan,
    "atan2": math.atan2,
    "sinh": _hyper(math.sinh, "sinh"),
    "cosh": _hyper(math.cosh, "cosh"),
    "tanh": math.tanh,
    "asinh": math.asinh,
    "acosh": _bounded(math.acosh, "acosh", lambda x: x >= 1.0, "below 1"),
    "atanh": _bounded(math.atanh, "atanh", lambda x: -1.0 < x < 1.0, "outside (-1, 1)"),
    "min": min,
    "max": max,
    "limit": limit,
    "sgn": sgn,
    "stp": lambda x: 1.0 if x > 0.0 else 0.0,
    "u": lambda x: 1.0 if x > 0.0 else 0.0,
    "u2": lambda x: limit(x, 0.0, 1.0),
    "uramp": lambda x: x if x > 0.0 else 0.0,
    "floor": _rounder(ffloor),
    "ceil": _rounder(fceil),
    "int": _rounder(ftrunc),
    "nint": lambda x: nint(x) if math.isfinite(x) else x,
    "mod": _fmod,
    "fmod": _fmod,
    "table": _strict_table,
    "table_slope": _strict_table_slope,
    "sqrt_deriv": sqrt_deriv,
    "ddt": _stateful("ddt"),
    "sdt": _stateful("sdt"),
    "idt": _stateful("idt"),
}
