"""Linear controlled sources E, F, G, H and behavioural sources (VALUE, TABLE, POLY, B).

    E n+ n− nc+ nc− A:  branch row  v(n+,n−) − A·v(nc+,nc−) = 0
    G n+ n− nc+ nc− g:  current g·v(nc+,nc−) from n+ through the element to n−
    F n+ n− Vc A:       current A·I(Vc) from n+ through the element to n−
    H n+ n− Vc r:       branch row  v(n+,n−) − r·I(Vc) = 0
    B/E/G behavioural:  v(n+,n−) = f(time, signals)  or  current f(time, signals)

A behavioural expression that is affine in its signals with constant coefficients is a
linear controlled source and is stamped once; one whose coefficients depend on time (an
elastance P = E(t)·V + Po) is stamped once per time point; any other expression is
linearised every Newton iteration with its exact symbolic derivatives. No I/O here.
"""

from __future__ import annotations

import numpy as np

from circsim import circuit as C
from circsim.devices.base import (
    CompiledInputs,
    Device,
    NlBranchCurrent,
    NlValues,
    SignalMap,
    TvValues,
)
from circsim.errors import UnresolvedNameError
from circsim.mna import Stamps, Unknowns
from circsim.registry import Param, Signature, register

_LINEAR = "circsim.netlist.printer:linear_controlled_card"


def _control_branch(ix: Unknowns, name: str, owner: str, pos) -> int:
    from circsim.devices.base import _strip_capture

    for key in (name.lower(), _strip_capture(name.lower())):
        br = ix.branch_index.get(key)
        if br is not None:
            return br
    raise UnresolvedNameError(
        f"{owner}: controlling source '{name}' is not a voltage source or inductor in the circuit",
        pos,
    )


@register(
    C.VCVS,
    Signature(
        "e",
        "voltage-controlled voltage source",
        2,
        (
            "E n+ n- nc+ nc- gain",
            "E n+ n- VALUE={expr}",
            "E n+ n- TABLE {expr} = (x1,y1) (x2,y2) ...",
            "E n+ n- POLY(n) nc1+ nc1- ... c0 c1 ...",
        ),
        positional=(Param("gain", "V/V", None, "voltage gain"),),
        doc="v(n+,n-) = gain·v(nc+,nc-), or a PSPICE ABM expression.",
        build="circsim.elaborate.controlled:build_e_g",
        example="E1 a 0 b 0 2.0",
    ),
    printer=_LINEAR,
)
class VCVS(Device):
    needs_branch = True
    voltage_branch = True

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n, cp, cn = self.idx
        br, a = self.branch, self.element.gain
        st.add_voltage_branch(p, n, br)
        st.add_g(br, cp, -a)
        st.add_g(br, cn, a)


@register(
    C.VCCS,
    Signature(
        "g",
        "voltage-controlled current source",
        2,
        (
            "G n+ n- nc+ nc- gm",
            "G n+ n- VALUE={expr}",
            "G n+ n- TABLE {expr} = (x1,y1) ...",
            "G n+ n- POLY(n) nc1+ nc1- ... c0 c1 ...",
        ),
        positional=(Param("gain", "A/V", None, "transconductance"),),
        doc="Current gm·v(nc+,nc-) from n+ through the element to n-, or ABM.",
        build="circsim.elaborate.controlled:build_e_g",
        example="G1 a 0 b 0 0.001",
    ),
    printer=_LINEAR,
)
class VCCS(Device):
    conducts_dc = False

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n, cp, cn = self.idx
        g = self.element.gain
        st.add_g(p, cp, g)
        st.add_g(p, cn, -g)
        st.add_g(n, cp, -g)
        st.add_g(n, cn, g)


@register(
    C.CCCS,
    Signature(
        "f",
        "current-controlled current source",
        2,
        ("F n+ n- vname gain", "F n+ n- POLY(n) v1 ... vn c0 c1 ..."),
        positional=(Param("gain", "A/A", None, "current gain"),),
        doc="Current gain·I(vname) from n+ through the element to n-.",
        build="circsim.elaborate.controlled:build_f_h",
        example="V1 a 0 1.0\nF1 b 0 V1 3.0",
    ),
    printer=_LINEAR,
)
class CCCS(Device):
    conducts_dc = False

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        c = _control_branch(ix, self.element.control, self.name, self.pos)
        st.add_g(p, c, self.element.gain)
        st.add_g(n, c, -self.element.gain)


@register(
    C.CCVS,
    Signature(
        "h",
        "current-controlled voltage source",
        2,
        ("H n+ n- vname r", "H n+ n- POLY(n) v1 ... vn c0 c1 ..."),
        positional=(Param("gain", "Ω", None, "transresistance"),),
        doc="v(n+,n-) = r·I(vname).",
        build="circsim.elaborate.controlled:build_f_h",
        example="V1 a 0 1.0\nH1 b 0 V1 50.0",
    ),
    printer=_LINEAR,
)
class CCVS(Device):
    needs_branch = True
    voltage_branch = True

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        br = self.branch
        c = _control_branch(ix, self.element.control, self.name, self.pos)
        st.add_voltage_branch(p, n, br)
        st.add_g(br, c, -self.element.gain)


def behavioral_letter(el: C.BehavioralSource) -> str:
    """E/G VALUE= sources print as E/G; the rest (F/H POLY, B) as B sources."""
    letter = el.name[:1]
    if letter == "e" and el.kind == "v" or letter == "g" and el.kind == "i":
        return letter
    return "b"


@register(
    C.BehavioralSource,
    Signature(
        "b",
        "behavioural source (ngspice)",
        2,
        ("B n+ n- V={expr}", "B n+ n- I={expr}"),
        keywords=(
            Param("v", "V", None, "voltage expression"),
            Param("i", "A", None, "current expression"),
        ),
        doc="ngspice B source; in PSPICE B is a GaAsFET (not supported).",
        build="circsim.elaborate.controlled:build_b",
        example="V1 a 0 1.0\nB1 b 0 I={0.001 * V(a) * V(a) + I(V1)}\nE1 c 0 VALUE={2.0 * V(b)}",
    ),
    printer="circsim.netlist.printer:behavioral_card",
    letter_of=behavioral_letter,
)
class BehavioralSource(Device):
    """v(n+,n−) = expr (kind "v") or a current expr from n+ to n− (kind "i")."""

    emitter = "_behavioral"

    def __init__(self, element) -> None:
        super().__init__(element)
        self.kind = element.kind.lower()

    @property
    def needs_branch(self) -> bool:
        return self.kind == "v"

    @property
    def voltage_branch(self) -> bool:
        return self.kind == "v"

    @property
    def conducts_dc(self) -> bool:
        return self.kind == "v"

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        p, n = self.idx
        self.ci = CompiledInputs(self.element.expr, smap, self.pos)
        if self.kind == "v":
            br = self.branch
            st.add_voltage_branch(p, n, br)
            rows = [(br, -1.0)]  # F_br = v(p,n) − f
        else:
            rows = [(p, 1.0), (n, -1.0)]  # F_p += f, F_n −= f
        self.rows = rows
        if self.ci.is_affine and not self.ci.time_dependent:
            # a linear controlled source in disguise (VALUE={I(V_IN)}): stamped once
            c0, g = self.ci.affine(0.0)
            for r, sign in rows:
                for c, gc in zip(self.ci.cols, g, strict=True):
                    st.add_g(r, c, sign * gc)
                st.add_b(r, -sign * c0)
        elif self.ci.is_affine:
            self.time_varying = True
            g_slots = [st.tv_g_slot(r, c) for r, _ in rows for c in self.ci.cols]
            b_slots = [st.tv_b_slot(r) for r, _ in rows]
            # consecutive slots: one slice assignment each per step
            self.g0, self.g1 = (g_slots[0], g_slots[-1] + 1) if g_slots else (0, 0)
            self.b0, self.b1 = b_slots[0], b_slots[-1] + 1
            self.signs = [s for _, s in rows]
        else:
            self.nonlinear = True
            self.cur = NlBranchCurrent(st, rows, self.ci.cols)

    def update(self, t: float, tv: TvValues) -> None:
        c0, g = self.ci.affine(t)
        if self.g1 > self.g0:
            tv.g[self.g0 : self.g1] = [s * d for s in self.signs for d in g]
        tv.b[self.b0 : self.b1] = [-s * c0 for s in self.signs]

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        f, df = self.ci.value_and_dx(t, x)
        self.cur.write(nl, x, f, df)
