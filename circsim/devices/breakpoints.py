"""Breakpoints hidden in behavioural expressions: the corners of periodic activations.

An elastance `E(t) = f(mod(time, T))`, a gate `if(mod(time,T) > T − tg, …)` or a
`stp(time − td)` has corners the step control should land on, exactly as it lands on PULSE
corners. This module finds every sub-expression that switches (comparisons, `stp`, `u`,
`sgn`, `abs`, `min`/`max`, `limit`, `uramp`, `table` knots; `mod`/`fmod`/`floor`/`ceil`/
`int`/`nint` wraps) whose argument depends on time alone, and gives the next time it
switches after `t`. Arguments that are affine in time (the usual `time − td`,
`time/T`) are solved exactly; other time-only arguments are not searched (LTE control still
handles them, just with more steps). Nothing here stamps or evaluates circuit signals.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from circsim.expr import Binary, Call, Const, compile_expr, diff
from circsim.expr.analysis import depends_on_time, signals_of
from circsim.expr.nodes import children

_ZERO_CROSSING = frozenset(("stp", "u", "sgn", "abs", "uramp", "u2"))
_WRAP = frozenset(("floor", "ceil", "int", "nint"))
_COMPARE = frozenset(("<", "<=", ">", ">=", "==", "!="))
# how far after t (relative) a switch's next crossing is looked for again when the one at t
# is past: below the 10·HMIN a corner is merged within, above the rounding of a wrap
_WRAP_LOOK = 1e-12


_TIME_ONLY: dict = {}


def _time_only(e) -> bool:
    hit = _TIME_ONLY.get(e)
    if hit is None:
        if len(_TIME_ONLY) >= 4096:
            _TIME_ONLY.pop(next(iter(_TIME_ONLY)))
        hit = _TIME_ONLY[e] = depends_on_time(e) and not signals_of(e)
    return hit


_AFFINE: dict = {}


def _affine_in_time(e) -> tuple[Callable[[float], float], float] | None:
    """(g, slope) when g(t) = g0 + slope·t exactly; None otherwise."""
    if e in _AFFINE:
        return _AFFINE[e]
    if len(_AFFINE) >= 1024:
        _AFFINE.pop(next(iter(_AFFINE)))
    out = _AFFINE[e] = _affine_uncached(e)
    return out


def _affine_uncached(e) -> tuple[Callable[[float], float], float] | None:
    d = diff(e, "time")
    if depends_on_time(d) or signals_of(d):
        return None
    slope = float(compile_expr(d, []).value(0.0, ()))
    if slope == 0.0:
        return None
    g = compile_expr(e, [])
    return (lambda t, g=g: float(g.value(t, ()))), slope


class _Switch:
    """g(t) switches where it crosses one of the levels `offset + k·period` (period 0: only
    `offset`)."""

    def __init__(self, g, slope: float, offset: float, period: float):
        self.g, self.slope, self.offset, self.period = g, slope, offset, period

    def next_after(self, t: float) -> float:
        bp = self._next_after(t)
        if bp == math.inf and self.period == 0:
            # g may be affine only piecewise (`mod(time, T) < ts`): at a wrap reached from a
            # rounding below it, g(t) is still the last piece's value, whose crossing is past
            # (4.0/0.8 is 4.999…, so mod(4.0, 0.8) is 0.8, not 0): look again from just after
            bp = self._next_after(t + _WRAP_LOOK * max(1.0, abs(t)))
        return bp

    def _next_after(self, t: float) -> float:
        gt = self.g(t)
        eps = 1e-12 * max(1.0, abs(gt))
        if self.period > 0:
            u = (gt - self.offset) / self.period
            k = math.floor(u + eps) + 1 if self.slope > 0 else math.ceil(u - eps) - 1
            level = self.offset + k * self.period
        else:
            level = self.offset
        dt = (level - gt) / self.slope
        return t + dt if dt > 1e-15 * max(1.0, abs(t)) else math.inf


_SWITCHES: dict = {}  # expr -> its switches (the variants of a .STEP share most trees)


def find_switches(expr) -> list[_Switch]:
    hit = _SWITCHES.get(expr)
    if hit is None:
        if len(_SWITCHES) >= 1024:
            _SWITCHES.pop(next(iter(_SWITCHES)))
        hit = _SWITCHES[expr] = _find_switches(expr)
    return hit


def _find_switches(expr) -> list[_Switch]:
    out: list[_Switch] = []

    def add(arg, offset=0.0, period=0.0):
        if not _time_only(arg):
            return
        aff = _affine_in_time(arg)
        if aff is not None:
            out.append(_Switch(aff[0], aff[1], offset, period))

    def walk(e):
        if isinstance(e, Call):
            f = e.func
            if f in _ZERO_CROSSING:
                add(e.args[0])
            elif f in _WRAP:
                add(e.args[0], 0.5 if f == "nint" else 0.0, 1.0)
            elif f in ("mod", "fmod") and isinstance(e.args[1], Const) and e.args[1].value:
                add(e.args[0], 0.0, abs(e.args[1].value))
            elif f in ("min", "max"):
                for a in e.args[1:]:
                    add(Binary("-", e.args[0], a))
            elif f == "limit":
                add(Binary("-", e.args[0], e.args[1]))
                add(Binary("-", e.args[0], e.args[2]))
            elif f in ("table", "table_slope"):
                for xk in e.args[1::2]:
                    add(Binary("-", e.args[0], xk))
        elif isinstance(e, Binary) and e.op in _COMPARE:
            add(Binary("-", e.left, e.right))
        for child in children(e):
            walk(child)

    walk(expr)
    return out


class ExpressionBreakpoints:
    """The next corner after t of any switching sub-expression of the given expressions."""

    def __init__(self, exprs):
        self.switches = [s for e in exprs if e is not None for s in find_switches(e)]

    def __bool__(self) -> bool:
        return bool(self.switches)

    def next_breakpoint(self, t: float) -> float:
        return min((s.next_after(t) for s in self.switches), default=math.inf)
