"""Switches: ngspice's hysteretic SW/CSW and PSPICE's smooth VSWITCH/ISWITCH.

S n+ n− nc+ nc− model (voltage controlled), W n+ n− Vctrl model (current controlled).

ngspice SW (VT, VH, RON, ROFF) / CSW (IT, IH, RON, ROFF): two states; on when the control
  exceeds VT+VH, off when it falls below VT−VH; conductance 1/RON or 1/ROFF between n+ and
  n−. The state flips by event location, like the ideal valve. Defaults VT=IT=0, VH=IH=0,
  RON=1 Ω, ROFF=1/GMIN.
PSPICE VSWITCH (RON=1, ROFF=1e6, VON=1, VOFF=0) / ISWITCH (ION=1e-3, IOFF=0): a smooth
  resistance between the on and off controls (PSPICE's formula), with
    Lm = ln √(RON·ROFF), Lr = ln(RON/ROFF), xm = (on+off)/2, xd = on − off,
    R(x) = exp(Lm + 3·Lr·(x − xm)/(2·xd) − 2·Lr·(x − xm)³/xd³),
  RON beyond the on control, ROFF beyond the off control; linearised every Newton
  iteration. No I/O here.
"""

from __future__ import annotations

import math

from circsim import circuit as C
from circsim.devices.base import Device, SignalMap
from circsim.devices.controlled import _control_branch
from circsim.devices.equations import STATE, Charge, EquationDevice, Event, Flow, I, Rows, V
from circsim.errors import ElaborationError
from circsim.expr.nodes import Binary, Call, Const, Expr, Signal, Ternary
from circsim.mna import Stamps, Unknowns
from circsim.registry import Param, Signature, register

_SW_ON_OFF = (
    Param("ron", "Ω", 1.0, "on resistance"),
    Param("roff", "Ω", 1e12, "off resistance (ngspice: 1/GMIN)"),
)
_SMOOTH_ON_OFF = (
    Param("ron", "Ω", 1.0, "resistance at and beyond the on control"),
    Param("roff", "Ω", 1e6, "resistance at and beyond the off control"),
)
# `.MODEL` parameters per switch model type, as the classes below read them (names not
# listed are ignored with a warning; tests/api/test_model_params.py holds them to the code).
MODEL_PARAMS = {
    "sw": (
        Param("vt", "V", 0.0, "threshold control voltage"),
        Param("vh", "V", 0.0, "hysteresis: on above VT+|VH|, off below VT−|VH|"),
        *_SW_ON_OFF,
    ),
    "csw": (
        Param("it", "A", 0.0, "threshold control current"),
        Param("ih", "A", 0.0, "hysteresis: on above IT+|IH|, off below IT−|IH|"),
        *_SW_ON_OFF,
    ),
    "vswitch": (
        *_SMOOTH_ON_OFF,
        Param("von", "V", 1.0, "control voltage for RON"),
        Param("voff", "V", 0.0, "control voltage for ROFF"),
    ),
    "iswitch": (
        *_SMOOTH_ON_OFF,
        Param("ion", "A", 1e-3, "control current for RON"),
        Param("ioff", "A", 0.0, "control current for ROFF"),
    ),
}


def make_switch(el, env=None) -> Device:
    kind = el.model.kind.lower() if el.model else ""
    if kind in ("vswitch", "iswitch"):
        return SmoothSwitch(el)
    if kind in ("sw", "csw", "s", "w", ""):
        return HystereticSwitch(el)
    raise ElaborationError(f"switch {el.name}: model type {kind.upper()} is not a switch", el.pos)


class _SwitchBase(EquationDevice):
    def __init__(self, el):
        super().__init__(el)
        self.current_controlled = el.control is not None
        self.p = {k.lower(): v for k, v in (el.model.params if el.model else {}).items()}

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        if self.current_controlled:  # the controlling source must be a branch
            _control_branch(ix, self.element.control, self.name, self.pos)
        self.settings()
        super().setup(st, ix, smap)

    def settings(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def control(self) -> Signal:
        """The controlling voltage V(nc+, nc−) or current I(vname)."""
        if self.current_controlled:
            return I(self.element.control)
        return V(*self.element.nodes[2:4])

    def between(self) -> tuple[Rows, Signal]:
        """The switched rows (n+ → n−) and the voltage across them."""
        a, b = self.idx[0], self.idx[1]
        return [(a, 1.0), (b, -1.0)], V(*self.element.nodes[:2])


def switch_letter(el: C.Switch) -> str:
    return "w" if el.control is not None else "s"


@register(
    C.Switch,
    Signature(
        "s",
        "voltage-controlled switch",
        4,
        ("S n+ n- nc+ nc- model [ON|OFF]",),
        flags=("on", "off"),
        doc="Switch with a .MODEL of type SW or VSWITCH.",
        models=("sw", "vswitch"),
        build="circsim.elaborate.elements:build_s",
        example="S1 a b c 0 smod ON\n.model smod sw(vt=0.5 vh=0.1 ron=2.0)",
    ),
    Signature(
        "w",
        "current-controlled switch",
        2,
        ("W n+ n- vname model [ON|OFF]",),
        flags=("on", "off"),
        doc="Switch with a .MODEL of type CSW or ISWITCH, controlled by I(vname).",
        models=("csw", "iswitch"),
        build="circsim.elaborate.elements:build_w",
        example="V1 c 0 1.0\nW1 a b V1 wmod OFF\n.model wmod iswitch(ion=0.002)",
    ),
    models=MODEL_PARAMS,
    make=make_switch,
    printer="circsim.netlist.printer:switch_card",
    letter_of=switch_letter,
)
class HystereticSwitch(_SwitchBase):
    """ngspice's SW/CSW, described once (circsim.devices.equations): a conductance per
    state and the switching function with its hysteresis, as trees over STATE."""

    has_events = True

    def settings(self) -> None:
        p = self.p
        cc = self.current_controlled
        self.vt = p.get("it" if cc else "vt", 0.0)
        self.vh = abs(p.get("ih" if cc else "vh", 0.0))
        ron, roff = p.get("ron", 1.0), p.get("roff", 1e12)
        if ron <= 0 or roff <= 0:
            raise ElaborationError(f"switch {self.name}: RON and ROFF must be positive", self.pos)
        self.gon, self.goff = 1.0 / ron, 1.0 / roff

    def contributions(self) -> list[Flow | Charge]:
        rows, v = self.between()
        g = Ternary(STATE, Const(self.gon), Const(self.goff))
        return [Flow(rows, Binary("*", g, v))]

    def event(self) -> Event:
        """On above VT+VH, off below VT−VH; the tolerance relative to the control."""
        ctrl, vt, vh = self.control(), Const(self.vt), Const(self.vh)
        turn_off = Binary("-", Binary("-", vt, vh), ctrl)
        turn_on = Binary("-", ctrl, Binary("+", vt, vh))
        scale = Call("max", (Call("abs", (vt,)), Call("abs", (ctrl,))))
        return Event(
            switching=Ternary(STATE, turn_off, turn_on),
            scale=scale,
            current=Const(1.0 if self.current_controlled else 0.0),
            peak=Const(0.0),
            initial=bool(self.element.initial_on),
        )


class SmoothSwitch(_SwitchBase):
    """PSPICE's smooth switch: a second device of the S/W kind (see make_switch),
    described once as its current through R(control), a tree."""

    nonlinear = True

    def settings(self) -> None:
        p = self.p
        cc = self.current_controlled
        self.ron = p.get("ron", 1.0)
        self.roff = p.get("roff", 1e6)
        self.xon = p.get("ion" if cc else "von", 1e-3 if cc else 1.0)
        self.xoff = p.get("ioff" if cc else "voff", 0.0)
        if self.ron <= 0 or self.roff <= 0:
            raise ElaborationError(f"switch {self.name}: RON and ROFF must be positive", self.pos)
        if self.xon == self.xoff:
            raise ElaborationError(
                f"switch {self.name}: the on and off controls are equal", self.pos
            )

    def resistance(self, xc: Expr) -> Expr:
        """R at control xc (the header's law; RON and ROFF beyond the controls)."""
        on, off = self.xon, self.xoff
        lm = math.log(math.sqrt(self.ron * self.roff))
        lr = math.log(self.ron / self.roff)
        u = Binary("/", Binary("-", xc, Const((on + off) / 2)), Const(on - off))
        law = Call(
            "exp",
            (
                Binary(
                    "-",
                    Binary("+", Const(lm), Binary("*", Const(1.5 * lr), u)),
                    Binary("*", Const(2 * lr), Binary("**", u, Const(3.0))),
                ),
            ),
        )
        inner = Ternary(Binary("<=", u, Const(-0.5)), Const(self.roff), law)
        return Ternary(Binary(">=", u, Const(0.5)), Const(self.ron), inner)

    def contributions(self) -> list[Flow | Charge]:
        rows, v = self.between()
        return [Flow(rows, Binary("/", v, self.resistance(self.control())))]
