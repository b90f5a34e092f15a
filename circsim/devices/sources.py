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

from circsim.devices.base import Device, SignalMap, TvValues
from circsim.devices.waveforms import SourceFunction, compile_waveform
from circsim.solve.mna import Stamps, Unknowns


class _Independent(Device):
    time_varying = True

    def __init__(self, element, tstep: float = 0.0, tstop: float = 0.0):
        super().__init__(element)
        self.fn: SourceFunction = compile_waveform(
            element.waveform, element.dc, tstep, tstop, element.pos
        )
        self.dc_value = element.dc if element.waveform is None or element.dc_given else None
        self.external: Callable[[], float | None] | None = None
        self.dc_mode = False  # .OP / .DC: the DC value, not the waveform at t=0

    def value(self, t: float) -> float:
        if self.external is not None:
            v = self.external()
            if v is not None:
                return v
        if self.dc_mode and self.dc_value is not None and self.element.waveform is None:
            return self.dc_value
        return self.fn.value(t)

    def next_breakpoint(self, t: float) -> float:
        return self.fn.next_breakpoint(t)


class VoltageSource(_Independent):
    def allocate_branches(self, ix: Unknowns) -> None:
        self.branch = ix.add_branch(self.name)

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        br = self.branch
        st.add_voltage_branch(p, n, br)
        self.slot = st.tv_b_slot(br)

    def update(self, t: float, tv: TvValues) -> None:
        tv.b[self.slot] = tv.source_scale * self.value(t)


class CurrentSource(_Independent):
    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        self.slots = [st.tv_b_slot(p), st.tv_b_slot(n)]

    def update(self, t: float, tv: TvValues) -> None:
        v = tv.source_scale * self.value(t)
        tv.b[self.slots[0]] = -v
        tv.b[self.slots[1]] = v
