"""Linear controlled sources E, F, G, H and behavioural sources (VALUE, TABLE, POLY, B).

    E n+ n− nc+ nc− A:  branch row  v(n+,n−) − A·v(nc+,nc−) = 0
    G n+ n− nc+ nc− g:  current g·v(nc+,nc−) from n+ through the element to n−
    F n+ n− Vc A:       current A·I(Vc) from n+ through the element to n−
    H n+ n− Vc r:       branch row  v(n+,n−) − r·I(Vc) = 0
    B/E/G behavioural:  v(n+,n−) = f(time, signals)  or  current f(time, signals)

Every one is a set of contributions (circsim.devices.equations): a behavioural expression
that is affine in its signals with constant coefficients is a linear controlled source and
is stamped once; one whose coefficients depend on time (an elastance P = E(t)·V + Po) is
stamped once per time point; any other expression is linearised every Newton iteration
with its exact symbolic derivatives. No I/O here.
"""

from __future__ import annotations

from circsim import circuit as C
from circsim.devices.base import Device
from circsim.devices.equations import EquationDevice, Flow, I, V
from circsim.errors import UnresolvedNameError
from circsim.expr.nodes import Binary, Const
from circsim.mna import Unknowns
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
class VCVS(EquationDevice):
    needs_branch = True
    voltage_branch = True

    def contributions(self) -> list[Flow]:
        p, n = self.idx[:2]
        np_, nn, ncp, ncn = self.element.nodes[:4]
        gain = Binary("*", Const(float(self.element.gain)), V(ncp, ncn))
        return [*_voltage_branch(self, p, n, np_, nn), Flow([(self.branch, -1.0)], gain)]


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
class VCCS(EquationDevice):
    conducts_dc = False

    def contributions(self) -> list[Flow]:
        p, n = self.idx[:2]
        ncp, ncn = self.element.nodes[2:4]
        gm = Binary("*", Const(float(self.element.gain)), V(ncp, ncn))
        return [Flow([(p, 1.0), (n, -1.0)], gm)]


@register(
    C.CCCS,
    Signature(
        "f",
        "current-controlled current source",
        2,
        ("F n+ n- vname gain", "F n+ n- POLY(n) v1 ... vn c0 c1 ..."),
        positional=(Param("gain", "A/A", None, "current gain"),),
        doc="Current gain·I(vname) from n+ through the element to n-; vname is a V, E, H or "
        "B source, an inductor or a constant resistor.",
        build="circsim.elaborate.controlled:build_f_h",
        example="V1 a 0 1.0\nF1 b 0 V1 3.0",
    ),
    printer=_LINEAR,
)
class CCCS(EquationDevice):
    """Its control is any current a signal can name: V, E, H, B-v sources, inductors,
    constant resistors (`I(x)` of an expression)."""

    conducts_dc = False

    def contributions(self) -> list[Flow]:
        p, n = self.idx
        gain = Binary("*", Const(float(self.element.gain)), I(self.element.control))
        return [Flow([(p, 1.0), (n, -1.0)], gain)]


@register(
    C.CCVS,
    Signature(
        "h",
        "current-controlled voltage source",
        2,
        ("H n+ n- vname r", "H n+ n- POLY(n) v1 ... vn c0 c1 ..."),
        positional=(Param("gain", "Ω", None, "transresistance"),),
        doc="v(n+,n-) = r·I(vname); vname is a V, E, H or B source, an inductor or a "
        "constant resistor.",
        build="circsim.elaborate.controlled:build_f_h",
        example="V1 a 0 1.0\nH1 b 0 V1 50.0",
    ),
    printer=_LINEAR,
)
class CCVS(EquationDevice):
    needs_branch = True
    voltage_branch = True

    def contributions(self) -> list[Flow]:
        p, n = self.idx
        r = Binary("*", Const(float(self.element.gain)), I(self.element.control))
        return [
            *_voltage_branch(self, p, n, *self.element.nodes[:2]),
            Flow([(self.branch, -1.0)], r),
        ]


def _voltage_branch(d: Device, p: int, n: int, np_: str, nn: str) -> list[Flow]:
    """A branch current I(d) from n+ to n−, and its row's V(n+,n−) (the device adds the
    rest of the row: F_br = V(n+,n−) − v)."""
    return [Flow([(p, 1.0), (n, -1.0)], I(d.name)), Flow([(d.branch, 1.0)], V(np_, nn))]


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
class BehavioralSource(EquationDevice):
    """v(n+,n−) = expr (kind "v") or a current expr from n+ to n− (kind "i")."""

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

    def contributions(self) -> list[Flow]:
        p, n = self.idx
        if self.kind == "v":  # F_br = v(p,n) − f
            return [
                *_voltage_branch(self, p, n, *self.element.nodes[:2]),
                Flow([(self.branch, -1.0)], self.element.expr),
            ]
        return [Flow([(p, 1.0), (n, -1.0)], self.element.expr)]  # F_p += f, F_n −= f
