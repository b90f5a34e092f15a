"""The lossless transmission line T (SPICE's TRA): two ports coupled through a delay.

    T n1+ n1- n2+ n2- Z0=z [TD=t | F=f [NL=nl]]      TD = NL/F, NL 0.25 by default

Each port is a resistance Z0 in series with a source that carries the wave the other
port sent TD earlier (the method of characteristics, Branin's model, as ngspice's TRA):

    v1(t) − Z0·i1(t) = v2(t − TD) + Z0·i2(t − TD)
    v2(t) − Z0·i2(t) = v1(t − TD) + Z0·i1(t − TD)

with i1, i2 the branch currents into n1+ and n2+ (I(T1) is i1). In `.OP`/`.DC` the
delayed values are the present ones, so v1 = v2 and i1 = −i2: the line is a short between
its ports through its conductors (its two references are not joined). The delayed waves
are linear functionals of x that the compiled kernel records at every accepted point and
interpolates (engine.c, `dl_*`); the element declares them (`waves`), codegen's `_tline`
writes the per-step sources, and the step is at most the shortest delay. The Python
engine runs the bias point and `.AC` (whose e^(−jω·TD) couplings are `ac_delays`) and
refuses a transient ("not supported yet").
A wave's slope change beyond REL·max(|slopes|) + ABS at a recorded point is a corner: a
breakpoint at that point + TD (ngspice's TRAaccept rule), unless interpolating over it
would miss by less than RELTOL of the wave (weak echoes of echoes would otherwise multiply
the breakpoints: 407k steps instead of 22k for benchmarks/run.py's tline50 over 2 s).
No I/O here.
"""

from __future__ import annotations

from circsim import circuit as C
from circsim.devices.base import Device, SignalMap, TvValues
from circsim.mna import Stamps, Unknowns
from circsim.registry import Param, Signature, register


@register(
    C.TransmissionLine,
    Signature(
        "t",
        "lossless transmission line",
        4,
        ("T n1+ n1- n2+ n2- Z0=z0 TD=td", "T n1+ n1- n2+ n2- Z0=z0 F=f [NL=nl]"),
        keywords=(
            Param("z0", "Ω", None, "characteristic impedance (also ZO=)"),
            Param("zo", "Ω", None, "characteristic impedance (Z0= spelled with the letter O)"),
            Param("td", "s", None, "one-way delay"),
            Param("f", "Hz", None, "frequency at which the line is NL wavelengths long"),
            Param("nl", "", 0.25, "normalised length at F: TD = NL/F"),
            Param(
                "rel", "", C.TransmissionLine.rel, "corner test: relative change of a wave's slope"
            ),
            Param(
                "abs",
                "V/s",
                C.TransmissionLine.abs,
                "corner test: absolute change of a wave's slope",
            ),
        ),
        doc=(
            "Lossless line (ngspice TRA): each port is Z0 in series with the wave the other "
            "port sent TD earlier; a short between the ports in .OP/.DC. Compiled engine only "
            "in a transient."
        ),
        build="circsim.elaborate.elements:build_t",
        example="T1 a 0 b 0 Z0=50.0 TD=1e-09",
    ),
    printer="circsim.netlist.printer:tline_card",
)
class TransmissionLineDevice(Device):
    time_varying = True  # the delayed waves are per-step sources
    needs_branch = True
    emitter = "_tline"

    def __init__(self, element: C.TransmissionLine) -> None:
        super().__init__(element)
        self.z0 = float(element.z0)
        self.td = float(element.td)

    def allocate_branches(self, ix: Unknowns) -> None:
        self.branch = ix.add_branch(self.name)  # i1, into n1+: I(T1)
        self.branch2 = ix.add_branch(self.name + "#2")  # i2, into n2+

    def dc_pairs(self) -> list[tuple[int, int]]:
        """Where it conducts in DC (System's DC-path check): port to port."""
        a1, b1, a2, b2 = self.idx
        return [(a1, a2), (b1, b2)]

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        a1, b1, a2, b2 = self.idx
        j1, j2 = self.branch, self.branch2
        st.add_voltage_branch(a1, b1, j1)
        st.add_g(j1, j1, -self.z0)
        st.add_voltage_branch(a2, b2, j2)
        st.add_g(j2, j2, -self.z0)
        # the bias point's coupling (the other port's present wave), 0 in a transient
        self.g_slots = [
            st.tv_g_slot(j1, a2),
            st.tv_g_slot(j1, b2),
            st.tv_g_slot(j1, j2),
            st.tv_g_slot(j2, a1),
            st.tv_g_slot(j2, b1),
            st.tv_g_slot(j2, j1),
        ]
        self.b_slots = [st.tv_b_slot(j1), st.tv_b_slot(j2)]

    def waves(self) -> list[list[tuple[int, float]]]:
        """The two outgoing waves as terms (column, coefficient) of x: port 1's
        v1 + Z0·i1 (what port 2 receives TD later), then port 2's."""
        a1, b1, a2, b2 = self.idx
        return [
            [(a1, 1.0), (b1, -1.0), (self.branch, self.z0)],
            [(a2, 1.0), (b2, -1.0), (self.branch2, self.z0)],
        ]

    def ac_delays(self) -> list[tuple[int, int, float, float]]:
        """The small-signal coupling (row, column, coefficient, delay): each branch row
        takes −e^(−jω·TD) times the other port's wave, which no G + jωC holds
        (circsim.solve.acsweep adds it per frequency; at ω = 0 it is the bias point's
        coupling)."""
        a1, b1, a2, b2 = self.idx
        j1, j2 = self.branch, self.branch2
        cols = ((j1, (a2, b2, j2)), (j2, (a1, b1, j1)))
        return [
            (row, col, coef, self.td)
            for row, three in cols
            for col, coef in zip(three, self.dc_coupling()[:3], strict=True)
            if col >= 0
        ]

    def dc_coupling(self) -> list[float]:
        return [-1.0, 1.0, -self.z0] * 2

    @property
    def kernel_only_transient(self) -> str:
        return f"the transmission line {self.name}"

    def update(self, t: float, tv: TvValues) -> None:
        """The bias point's coupling; in a transient the reference integrator has no
        record of the waves (it refuses the line), so only the constant part: the
        Jacobian, with the delayed sources at 0."""
        coupling = self.dc_coupling() if tv.dc else [0.0] * 6
        for s, v in zip(self.g_slots, coupling, strict=True):
            tv.g[s] = v
        tv.b[self.b_slots[0]] = tv.b[self.b_slots[1]] = 0.0
