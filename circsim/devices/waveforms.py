"""Transient source functions (PULSE, SIN, EXP, SFFM, PWL): their values as expression
trees of time, and their breakpoints.

Compiles a `circsim.circuit.Waveform` into a `SourceFunction`, which gives the two facts
of a source function, each written once, here:

- `expr()`: its value as a `circsim.expr` tree of `time` whose numbers are constants
  (PULSE through `floor` and `if`, PWL through `table()`, whose equal time points are
  jumps). The kernel's code generator writes its C (every number a parameter, so `.STEP`
  variants share a kernel); the reference integrator in tests/reference compiles the same
  tree in Python (`circsim.expr.compile_expr`). Nothing else describes a source's value.
- `next_breakpoint(t)`: the first corner strictly after `t` (PULSE edges, PWL knots, the
  start of a delayed SIN or EXP), so the step control lands on corners without holding a
  list of all of them; the kernel is handed these same corners. They are declared here
  rather than read off the tree because a periodic corner read off `floor` would be
  judged on the wrong side of its period when the breakpoint rounds below it.

Defaults for omitted arguments follow ngspice/PSPICE (they need TSTEP and TSTOP). This
module builds trees and computes times; it does not stamp matrices or evaluate values.

    PULSE(v1 v2 td tr tf pw per [ncycles]):  defaults tr = tf = TSTEP, pw = per = TSTOP;
                                   LTspice's ncycles > 0: v1 after that many periods
    SIN(vo va f td theta phase):   vo + va·e^(−θ(t−td))·sin(2πf(t−td) + phase°), t ≥ td
    EXP(v1 v2 td1 tau1 td2 tau2):  v1 + (v2−v1)(1−e^(−(t−td1)/τ1)) − (v2−v1)(1−e^(−(t−td2)/τ2))
    SFFM(vo va fc mdi fs):         vo + va·sin(2π·fc·t + mdi·sin(2π·fs·t))
    PWL(t1 v1 t2 v2 …):            linear between knots, constant outside; optional repeat
"""

from __future__ import annotations

import bisect
import math

from circsim.circuit import Waveform
from circsim.errors import NetlistError
from circsim.expr.nodes import Binary, Call, Const, Expr, Name, Unary

_INF = math.inf
TIME = Name("time")


def _arg(args: tuple[float, ...], i: int, default: float) -> float:
    return args[i] if len(args) > i else default


# ---- tree builders (the operation order is the value's rounding: keep it) --------------
def _c(v: float) -> Const:
    return Const(float(v))


def _add(a: Expr, b: Expr) -> Binary:
    return Binary("+", a, b)


def _sub(a: Expr, b: Expr) -> Binary:
    return Binary("-", a, b)


def _mul(a: Expr, b: Expr) -> Binary:
    return Binary("*", a, b)


def _div(a: Expr, b: Expr) -> Binary:
    return Binary("/", a, b)


def _if(cond: Expr, a: Expr, b: Expr) -> Call:
    return Call("if", (cond, a, b))


def _lt(a: Expr, b: Expr) -> Binary:
    return Binary("<", a, b)


def _call(f: str, *args: Expr) -> Call:
    return Call(f, tuple(args))


class SourceFunction:
    """A function of time: its value tree and its breakpoints."""

    def expr(self) -> Expr:  # pragma: no cover - interface
        raise NotImplementedError

    def next_breakpoint(self, t: float) -> float:
        return _INF


class Constant(SourceFunction):
    def __init__(self, v: float):
        self.v = float(v)

    def expr(self) -> Expr:
        return _c(self.v)


class Pulse(SourceFunction):
    def __init__(self, args, tstep: float, tstop: float, pos=None):
        if len(args) < 2:
            raise NetlistError("PULSE needs at least v1 and v2", pos)
        self.v1, self.v2 = args[0], args[1]
        self.td = _arg(args, 2, 0.0)
        self.tr = _arg(args, 3, 0.0) or tstep
        self.tf = _arg(args, 4, 0.0) or tstep
        self.pw = _arg(args, 5, 0.0) or tstop
        # ngspice's default period is TSTOP, which never repeats inside the run: same as
        # inf; so is a negative one (no period at all).
        per = _arg(args, 6, 0.0)
        self.per = per if per > 0 else _INF
        ncycles = _arg(args, 7, 0.0)
        if ncycles < 0 or ncycles != math.floor(ncycles):
            raise NetlistError(f"PULSE ncycles must be a whole number >= 0, got {ncycles:g}", pos)
        # LTspice's Ncycles: after that many periods the pulse stays at v1 (0: forever)
        self.end = self.td + ncycles * self.per if ncycles > 0 else _INF
        # the start of the period after the last counts as reached from slightly below it
        last = self.end - 1e-12 * max(abs(self.end), self.per)
        self.last_start = last if math.isfinite(self.end) else _INF
        # A zero rise or fall time would be a jump; SPICE uses TSTEP, so do we when omitted.
        tiny = max(tstop * 1e-9, 1e-15)
        self.tr = max(self.tr, tiny)
        self.tf = max(self.tf, tiny)
        self.corners = (0.0, self.tr, self.tr + self.pw, self.tr + self.pw + self.tf)

    def expr(self) -> Expr:
        v1, v2, td, tr, pw, tf = map(_c, (self.v1, self.v2, self.td, self.tr, self.pw, self.tf))
        if math.isinf(self.per):
            tau: Expr = _sub(TIME, td)
        else:  # the time within the current period
            # ngspice wraps only once the time is past the first period (`time > PER`):
            # at td+per itself a pulse longer than its period (tr+pw+tf > per, a step
            # written as PULSE(0 10 0 0 0 10 10)) is still at v2 there
            k = _if(
                _lt(_c(self.per), _sub(TIME, td)),
                _call("floor", _div(_sub(TIME, td), _c(self.per))),
                _c(0.0),
            )
            tau = _sub(TIME, _add(td, _mul(k, _c(self.per))))
        rise = _add(v1, _div(_mul(_c(self.v2 - self.v1), tau), tr))
        fall = _add(v2, _div(_mul(_c(self.v1 - self.v2), _sub(_sub(tau, tr), pw)), tf))
        value = _if(_lt(tau, _c(self.tr + self.pw + self.tf)), fall, v1)
        value = _if(_lt(tau, _c(self.tr + self.pw)), v2, value)
        value = _if(_lt(TIME, td), v1, _if(_lt(tau, tr), rise, value))
        if math.isfinite(self.end):
            value = _if(_lt(TIME, _c(self.end)), value, v1)
        return value

    def next_breakpoint(self, t: float) -> float:
        if t < self.td:
            return self.td
        eps = 1e-12 * max(abs(t), self.tr, self.tf)
        if math.isinf(self.per):
            periods = [self.td]
        else:
            k = math.floor((t - self.td) / self.per)
            periods = [self.td + k * self.per, self.td + (k + 1) * self.per]
        for base in periods:
            if base >= self.last_start:
                return _INF  # the last cycle is over: v1 from here on
            for c in self.corners:
                if c < self.per and base + c > t + eps:
                    return base + c
        return _INF


class Sine(SourceFunction):
    def __init__(self, args, tstep: float, tstop: float, pos=None):
        if len(args) < 2:
            raise NetlistError("SIN needs at least vo and va", pos)
        self.vo, self.va = args[0], args[1]
        self.f = _arg(args, 2, 0.0) or (1.0 / tstop if tstop > 0 else 0.0)
        self.td = _arg(args, 3, 0.0)
        self.theta = _arg(args, 4, 0.0)
        self.phase = math.radians(_arg(args, 5, 0.0))

    def expr(self) -> Expr:
        tau = _sub(TIME, _c(self.td))
        decay = _call("exp", _mul(_c(-self.theta), tau))
        wave = _call("sin", _add(_mul(_c(2 * math.pi * self.f), tau), _c(self.phase)))
        before = _c(self.vo + self.va * math.sin(self.phase))
        during = _add(_c(self.vo), _mul(_mul(_c(self.va), decay), wave))
        return _if(_lt(TIME, _c(self.td)), before, during)

    def next_breakpoint(self, t: float) -> float:
        return self.td if t < self.td and self.td > 0 else _INF


class Exponential(SourceFunction):
    def __init__(self, args, tstep: float, tstop: float, pos=None):
        if len(args) < 2:
            raise NetlistError("EXP needs at least v1 and v2", pos)
        self.v1, self.v2 = args[0], args[1]
        self.td1 = _arg(args, 2, 0.0)
        self.tau1 = _arg(args, 3, 0.0) or tstep
        self.td2 = _arg(args, 4, 0.0) or (self.td1 + tstep)
        self.tau2 = _arg(args, 5, 0.0) or tstep

    def expr(self) -> Expr:
        def edge(td: float, tau: float, step: float) -> Expr:
            rise = _sub(_c(1.0), _call("exp", _div(Unary("-", _sub(TIME, _c(td))), _c(tau))))
            return _if(Binary(">", TIME, _c(td)), _mul(_c(step), rise), _c(0.0))

        first = edge(self.td1, self.tau1, self.v2 - self.v1)
        return _add(_add(_c(self.v1), first), edge(self.td2, self.tau2, self.v1 - self.v2))

    def next_breakpoint(self, t: float) -> float:
        for bp in (self.td1, self.td2):
            if bp > t:
                return bp
        return _INF


class Sffm(SourceFunction):
    def __init__(self, args, tstep: float, tstop: float, pos=None):
        if len(args) < 2:
            raise NetlistError("SFFM needs at least vo and va", pos)
        self.vo, self.va = args[0], args[1]
        f0 = 1.0 / tstop if tstop > 0 else 0.0
        self.fc = _arg(args, 2, 0.0) or f0
        self.mdi = _arg(args, 3, 0.0)
        self.fs = _arg(args, 4, 0.0) or f0

    def expr(self) -> Expr:
        w = 2 * math.pi
        inner = _mul(_c(self.mdi), _call("sin", _mul(_c(w * self.fs), TIME)))
        phase = _add(_mul(_c(w * self.fc), TIME), inner)
        return _add(_c(self.vo), _mul(_c(self.va), _call("sin", phase)))


class PiecewiseLinear(SourceFunction):
    """PWL with optional repetition of the section from `repeat_from` to the last knot."""

    def __init__(self, wf: Waveform, pos=None):
        if not wf.points:
            raise NetlistError("PWL needs at least one (time, value) pair", pos)
        ts = [p[0] for p in wf.points]
        for a, b in zip(ts, ts[1:], strict=False):
            if b < a:
                raise NetlistError(f"PWL times must not decrease ({b:g} after {a:g})", pos)
        self.ts = ts
        self.vs = [p[1] for p in wf.points]
        self.delay = wf.delay
        self.repeat = wf.repeat
        self.r0 = wf.repeat_from
        self.t_end = ts[-1]
        if self.repeat is not None and self.repeat != 0:
            if not ts[0] <= self.r0 < self.t_end:
                raise NetlistError(
                    f"PWL repeat start {self.r0:g} is not within its times "
                    f"[{ts[0]:g}, {self.t_end:g})",
                    pos,
                )
            self.period = self.t_end - self.r0
        else:
            self.period = 0.0

    def expr(self) -> Expr:
        points = tuple(_c(v) for tv in zip(self.ts, self.vs, strict=True) for v in tv)

        def table(x: Expr) -> Expr:
            return Call("table", (x, *points))

        tt = _sub(TIME, _c(self.delay))
        if self.period <= 0:
            return table(tt)
        # past the last knot: fold into [r0, t_end] (k periods back, at most `repeat`)
        k: Expr = _call("floor", _div(_sub(tt, _c(self.r0)), _c(self.period)))
        if self.repeat is not None and self.repeat > 0:
            k = _call("min", k, _c(self.repeat))
        past = Binary(">", tt, _c(self.t_end))
        local = _if(past, _call("min", _sub(tt, _mul(k, _c(self.period))), _c(self.t_end)), tt)
        # a period's first instant still holds the value the last one ended with
        first = Binary("&&", past, Binary("==", local, _c(self.r0)))
        return _if(first, _c(self.vs[-1]), table(local))  # one table: its points once

    def _fold(self, t: float) -> tuple[float, float]:
        """Map absolute t into the knot table: (local time, offset added back)."""
        t = t - self.delay
        if self.period > 0 and t > self.t_end:
            k = math.floor((t - self.r0) / self.period)
            if self.repeat is not None and self.repeat > 0:
                k = min(k, self.repeat)
            shift = k * self.period
            local = t - shift
            if local > self.t_end:  # past a finite repeat: hold the last value
                return self.t_end, shift
            return local, shift
        return t, 0.0

    def next_breakpoint(self, t: float) -> float:
        local, shift = self._fold(t)
        eps = 1e-15 * max(1.0, abs(t))
        i = bisect.bisect_right(self.ts, local + eps)
        if i < len(self.ts):
            return self.ts[i] + shift + self.delay
        if self.period > 0:
            k_next = shift / self.period + 1 if shift else 1
            if self.repeat is not None and self.repeat > 0 and k_next > self.repeat:
                return _INF
            j = bisect.bisect_right(self.ts, self.r0 + eps)
            if j < len(self.ts):
                return self.ts[j] + shift + self.period + self.delay
        return _INF


def compile_waveform(
    wf: Waveform | None, dc: float, tstep: float, tstop: float, pos=None
) -> SourceFunction:
    """The transient function of a source: its waveform, or its DC value when it has none."""
    if wf is None:
        return Constant(dc)
    kind = wf.kind.lower()
    if kind == "pulse":
        return Pulse(wf.args, tstep, tstop, pos)
    if kind == "sin":
        return Sine(wf.args, tstep, tstop, pos)
    if kind == "exp":
        return Exponential(wf.args, tstep, tstop, pos)
    if kind == "sffm":
        return Sffm(wf.args, tstep, tstop, pos)
    if kind == "pwl":
        return PiecewiseLinear(wf, pos)
    from circsim.errors import NotSupportedError

    raise NotSupportedError(f"not supported yet: source function {wf.kind.upper()}", pos)
