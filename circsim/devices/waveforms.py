"""Transient source functions (PULSE, SIN, EXP, SFFM, PWL) and their breakpoints.

Compiles a `circsim.circuit.Waveform` into a `SourceFunction`: `value(t)` for the engine's
per-step source stamps, and `next_breakpoint(t)` giving the first corner strictly after `t`
(PULSE edges, PWL knots, the start of a delayed SIN or EXP), so the step control can land on
corners without holding a list of all of them in memory. Defaults for omitted arguments
follow ngspice/PSPICE (they need TSTEP and TSTOP). This module evaluates functions of time
only; it does not stamp matrices.

    PULSE(v1 v2 td tr tf pw per):  defaults tr = tf = TSTEP, pw = per = TSTOP
    SIN(vo va f td theta phase):   vo + va·e^(−θ(t−td))·sin(2πf(t−td) + phase°), t ≥ td
    EXP(v1 v2 td1 tau1 td2 tau2):  v1 + (v2−v1)(1−e^(−(t−td1)/τ1)) − (v2−v1)(1−e^(−(t−td2)/τ2))
    SFFM(vo va fc mdi fs):         vo + va·sin(2π·fc·t + mdi·sin(2π·fs·t))
    PWL(t1 v1 t2 v2 …):            linear between knots, constant outside; optional repeat
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from circsim.circuit import Waveform
from circsim.errors import NetlistError

_INF = math.inf


def _arg(args: tuple[float, ...], i: int, default: float) -> float:
    return args[i] if len(args) > i else default


class SourceFunction:
    """A function of time with breakpoints; `constant` sources never change."""

    constant = False

    def value(self, t: float) -> float:  # pragma: no cover - interface
        raise NotImplementedError

    def next_breakpoint(self, t: float) -> float:
        return _INF


@dataclass
class Constant(SourceFunction):
    v: float
    constant = True

    def value(self, t: float) -> float:
        return self.v


class Pulse(SourceFunction):
    def __init__(self, args, tstep: float, tstop: float, pos=None):
        if len(args) < 2:
            raise NetlistError("PULSE needs at least v1 and v2", pos)
        self.v1, self.v2 = args[0], args[1]
        self.td = _arg(args, 2, 0.0)
        self.tr = _arg(args, 3, 0.0) or tstep
        self.tf = _arg(args, 4, 0.0) or tstep
        self.pw = _arg(args, 5, 0.0) or tstop
        # ngspice's default period is TSTOP, which never repeats inside the run: same as inf.
        self.per = _arg(args, 6, 0.0) or _INF
        # A zero rise or fall time would be a jump; SPICE uses TSTEP, so do we when omitted.
        tiny = max(tstop * 1e-9, 1e-15)
        self.tr = max(self.tr, tiny)
        self.tf = max(self.tf, tiny)
        self.corners = (0.0, self.tr, self.tr + self.pw, self.tr + self.pw + self.tf)

    def _phase(self, t: float) -> tuple[float, float]:
        """(start of the current period, time within it); before td: (td, negative)."""
        if t < self.td:
            return self.td, t - self.td
        if math.isinf(self.per) or self.per <= 0:
            return self.td, t - self.td
        k = math.floor((t - self.td) / self.per)
        start = self.td + k * self.per
        return start, t - start

    def value(self, t: float) -> float:
        _, tau = self._phase(t)
        if tau < 0:
            return self.v1
        tr, pw, tf = self.tr, self.pw, self.tf
        if tau < tr:
            return self.v1 + (self.v2 - self.v1) * tau / tr
        if tau < tr + pw:
            return self.v2
        if tau < tr + pw + tf:
            return self.v2 + (self.v1 - self.v2) * (tau - tr - pw) / tf
        return self.v1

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

    def value(self, t: float) -> float:
        if t < self.td:
            return self.vo + self.va * math.sin(self.phase)
        tau = t - self.td
        return self.vo + self.va * math.exp(-self.theta * tau) * math.sin(
            2 * math.pi * self.f * tau + self.phase
        )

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

    def value(self, t: float) -> float:
        v = self.v1
        if t > self.td1:
            v += (self.v2 - self.v1) * (1 - math.exp(-(t - self.td1) / self.tau1))
        if t > self.td2:
            v += (self.v1 - self.v2) * (1 - math.exp(-(t - self.td2) / self.tau2))
        return v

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

    def value(self, t: float) -> float:
        w = 2 * math.pi
        return self.vo + self.va * math.sin(w * self.fc * t + self.mdi * math.sin(w * self.fs * t))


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

    def _interp(self, local: float) -> float:
        ts, vs = self.ts, self.vs
        if local <= ts[0]:
            return vs[0]
        if local >= ts[-1]:
            return vs[-1]
        i = bisect.bisect_right(ts, local)
        t0, t1 = ts[i - 1], ts[i]
        if t1 == t0:
            return vs[i]
        return vs[i - 1] + (vs[i] - vs[i - 1]) * (local - t0) / (t1 - t0)

    def value(self, t: float) -> float:
        local, _ = self._fold(t)
        if self.period > 0 and local == self.r0 and t - self.delay > self.t_end:
            return self.vs[-1]
        return self._interp(local)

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
