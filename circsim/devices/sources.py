"""Independent voltage and current sources.

    V n+ n− …:  branch current i (flows n+ → n− inside the source; `I(V)` is the current
                into the + terminal, as in SPICE); branch row  v(n+) − v(n−) = V(t)
    I n+ n− …:  current I(t) flows from n+ through the source to n−

Source values are written once per time point into right-hand-side slots, scaled by the
operating point's source-stepping factor, and their waveform corners are the transient's
breakpoints. A source can be driven from outside (the rig's measured inputs) through
`external`, a callable returning the value or None for "use the netlist's". No I/O here.
"""

from __future__ import annotations

from collections.abc import Callable

from circsim import circuit as C
from circsim.devices.base import CompiledInputs, Device, SignalMap, TvValues
from circsim.devices.waveforms import Constant, SourceFunction, compile_waveform
from circsim.expr.nodes import Const, Expr
from circsim.mna import Stamps, Unknowns
from circsim.registry import Param, Signature, register

_WAVEFORMS = (
    "PULSE(v1 v2 td tr tf pw per [ncycles])",
    "SIN(vo va freq td theta phase)",
    "EXP(v1 v2 td1 tau1 td2 tau2)",
    "SFFM(vo va fc mdi fs)",
    "PWL(t1 v1 t2 v2 ...) [r=t] [td=t]",
    "PWL REPEAT FOR n (t,v)... ENDREPEAT | PWL REPEAT FOREVER (t,v)... ENDREPEAT",
    "PWL FILE name | PWL file=name",
)
_BUILD = "circsim.elaborate.sources:build_source"
_PRINT = "circsim.netlist.printer:source_card"


# waveform -> (function, tree, compiled tree); a .STEP variant or a re-run of the same
# source finds them here: a PWL of many points costs ~15 µs a point to build and compile
_COMPILED: dict[tuple, tuple[SourceFunction, Expr, CompiledInputs | None]] = {}


def _compiled(element, tstep: float, tstop: float):
    wf = element.waveform
    if wf is None:  # a DC source compiles nothing
        return Constant(element.dc), Const(float(element.dc)), None
    key = (wf.kind, wf.args, wf.points, wf.repeat, wf.repeat_from, wf.delay, tstep, tstop)
    hit = _COMPILED.get(key)
    if hit is None:
        fn = compile_waveform(wf, element.dc, tstep, tstop, element.pos)
        wave = fn.expr()
        ci = None if isinstance(wave, Const) else CompiledInputs(wave, None, element.pos)
        if len(_COMPILED) >= 256:
            _COMPILED.pop(next(iter(_COMPILED)))
        hit = _COMPILED[key] = (fn, wave, ci)
    return hit


class _Independent(Device):
    """The value of a source is its waveform's tree (circsim.devices.waveforms), compiled
    once: codegen's `_source` writes its C, and this is the only place Python evaluates it
    (the reference integrator in tests/reference). What the run adds around it (the rig's `external`
    value, the DC value of `.OP`/`.DC`, source stepping) is the same for every waveform."""

    time_varying = True
    independent_source = True
    emitter = "_source"

    def __init__(self, element, tstep: float = 0.0, tstop: float = 0.0):
        super().__init__(element)
        self.fn, self.wave, self.ci = _compiled(element, tstep, tstop)
        self.dc_value = element.dc if element.waveform is None or element.dc_given else None
        self.external: Callable[[], float | None] | None = None
        self.dc_mode = False  # .OP / .DC: the DC value (when given), not the waveform at t

    @classmethod
    def from_element(cls, element, env) -> _Independent:
        return cls(element, env.tstep, env.tstop)

    def value(self, t: float) -> float:
        if self.external is not None:
            v = self.external()
            if v is not None:
                return v
        if self.dc_mode and self.dc_value is not None:
            return self.dc_value
        if self.ci is None:
            return self.wave.value
        return self.ci.value(t, ())

    def next_breakpoint(self, t: float) -> float:
        return self.fn.next_breakpoint(t)

    def expressions(self) -> list:
        return []  # its corners are the waveform's declared breakpoints, not the tree's


@register(
    C.VoltageSource,
    Signature(
        "v",
        "independent voltage source",
        2,
        ("V n+ n- [DC] v [AC mag [phase]] [waveform]", *_WAVEFORMS),
        positional=(Param("dc", "V", 0.0, "DC value"),),
        keywords=(Param("dc", "V", 0.0, "DC value (keyword form)"),),
        doc="Independent voltage source.",
        build=_BUILD,
        example="V1 a 0 DC 1.5 AC 1.0 0.0 PULSE(0.0 1.0 0.001 0.0001 0.0001 0.01 0.02)",
    ),
    printer=_PRINT,
)
class VoltageSource(_Independent):
    needs_branch = True
    voltage_branch = True
    default_output = True

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        br = self.branch
        st.add_voltage_branch(p, n, br)
        self.slot = st.tv_b_slot(br)

    def update(self, t: float, tv: TvValues) -> None:
        tv.b[self.slot] = tv.source_scale * self.value(t)


@register(
    C.CurrentSource,
    Signature(
        "i",
        "independent current source",
        2,
        ("I n+ n- [DC] i [AC mag [phase]] [waveform]", *_WAVEFORMS),
        positional=(Param("dc", "A", 0.0, "DC value"),),
        keywords=(
            Param("dc", "A", 0.0, "DC value (keyword form)"),
            Param("m", "", 1.0, "multiplier (ngspice): m sources in parallel"),
        ),
        doc="Independent current source; current flows from n+ through it to n-.",
        build=_BUILD,
        example="I1 a 0 PWL(0.0 0.0 0.1 1.0 0.2 0.0) r=0.0 M=2.0",
    ),
    printer=_PRINT,
)
class CurrentSource(_Independent):
    conducts_dc = False

    def __init__(self, element, tstep: float = 0.0, tstop: float = 0.0):
        super().__init__(element, tstep, tstop)
        self.m = element.m  # M=: applied to the value wherever it comes from (codegen too)

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        self.slots = [st.tv_b_slot(p), st.tv_b_slot(n)]

    def update(self, t: float, tv: TvValues) -> None:
        v = tv.source_scale * self.m * self.value(t)
        tv.b[self.slots[0]] = -v
        tv.b[self.slots[1]] = v
