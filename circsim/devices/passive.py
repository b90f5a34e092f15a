"""Resistors, capacitors, inductors and their mutual coupling, constant or behavioural.

Each value may be a number, an expression of time only (stamped once per step), or an
expression of signals (stamped every Newton iteration). Capacitors and inductors are
charge/flux based, so a time-varying C conserves charge (blood volume):

    R:  i = v/R                         G stamp ±1/R between the terminals
    C:  q = C(t, v)·v  or  q = Q(expr)  state q, i = dq/dt leaves n+ and enters n−
    L:  v = dφ/dt, φ = L(t, i)·i        branch current i (n+ → n−), state φ on its row
    K:  φ1 += M·i2, φ2 += M·i1          M = k·√(L1·L2)

Parameters: R in ohms (mmHg·s/mL), C in farads (mL/mmHg), L in henries (mmHg·s²/mL).
With `.OPTIONS CAPMODE=NGSPICE` a time-varying capacitor draws i = C(t)·dv/dt instead
(ngspice's behaviour; it drops v·dC/dt and does not conserve charge). No device here does
I/O or knows the integration method.
"""

from __future__ import annotations

import dataclasses
import math

from circsim import circuit as C
from circsim.devices.base import CompiledInputs, Device, SignalMap
from circsim.devices.equations import Charge, EquationDevice, Flow, I, V, linear_form
from circsim.errors import ElaborationError, NotSupportedError
from circsim.expr.nodes import Binary, Const, Expr, Unary
from circsim.mna import Stamps, Unknowns
from circsim.registry import Param, Signature, register

_TC = (
    Param("tc1", "1/°C", 0.0, "first-order temperature coefficient"),
    Param("tc2", "1/°C²", 0.0, "second-order temperature coefficient"),
    Param("tc", "1/°C", 0.0, "TC=tc1[,tc2] (PSPICE/Capture form)"),
)
_M = Param("m", "", 1.0, "parallel multiplier: M elements in parallel")
_SCALE = Param("scale", "", 1.0, "ngspice: the value is multiplied by it")
TNOM = 27.0  # °C: the temperature element values and TC1/TC2 refer to (SPICE's default)
# LTspice's parasitics of L and C: elaborated into extra elements (circsim.elaborate.elements)
_RSER = Param("rser", "Ω", 0.0, "LTspice: series resistance (a resistor and an internal node)")
_RPAR = Param("rpar", "Ω", None, "LTspice: parallel resistance (a resistor across the element)")
_CPAR = Param("cpar", "F", 0.0, "LTspice: parallel capacitance (a capacitor across)")
_LSER = Param("lser", "H", 0.0, "LTspice: series inductance (an inductor and an internal node)")


def _is_number(v) -> bool:
    return isinstance(v, (int, float))


def _value_fault(dev: Device, what: str, x, t: float, smap: SignalMap) -> str | None:
    """The text "the resistance of r1 is 0 at t=… s" when the behavioural value of an R,
    C or L is 0 or not finite at (x, t) (an infinite conductance, or a row of the matrix
    lost or poisoned). Evaluated only after a failed solve, never in the step loop."""
    value = dev.element.value
    if value is None or _is_number(value):
        return None
    try:
        v = CompiledInputs(value, smap, dev.pos).value(t, x)
    except (ArithmeticError, ValueError):
        v = math.nan
    if v != 0.0 and math.isfinite(v):
        return None
    return f"the {what} of {dev.name} is {v:g} at t={t:.9g} s"


@register(
    C.Resistor,
    Signature(
        "r",
        "resistor",
        2,
        (
            "R n+ n- value [TC=tc1[,tc2]]",
            "R n+ n- R={expr}",
            "R n+ n- {expr of time/V()/I()}",
            "R n+ n- [value] rmodel [L=l] [W=w] (ngspice R model)",
            "R n+ n- resmodel value (PSPICE RES model)",
        ),
        positional=(Param("value", "Ω", None, "resistance, or an expression (behavioural)"),),
        keywords=(
            Param("r", "Ω", None, "resistance (keyword form)"),
            Param("l", "m", None, "length, with an R model's RSH (default 10 µm)"),
            Param("w", "m", None, "width, with an R model's RSH (default the model's DEFW)"),
            Param("ac", "Ω", None, "ngspice: the resistance in .AC (default the resistance)"),
            _M,
            _SCALE,
            *_TC,
        ),
        doc="Linear resistor; an expression of time or signals makes it behavioural.",
        models=("r", "res"),
        build="circsim.elaborate.elements:build_r",
        example="R1 a b 2.5 tc1=0.001 tc2=0.0",
    ),
    models={
        "r": (
            Param("rsh", "Ω", 0.0, "sheet resistance: R = RSH·(L − 2·SHORT)/(W − 2·NARROW)"),
            Param("defw", "m", 10e-6, "default width W"),
            Param("narrow", "m", 0.0, "narrowing of the width on each side"),
            Param("short", "m", 0.0, "shortening of the length at each end"),
            Param("r", "Ω", None, "resistance when the card gives no value and RSH is 0"),
            Param("tc1", "1/°C", 0.0, "first-order temperature coefficient"),
            Param("tc2", "1/°C²", 0.0, "second-order temperature coefficient"),
        ),
        "res": (
            Param("r", "", 1.0, "PSPICE: multiplier of the card's value"),
            Param("tc1", "1/°C", 0.0, "first-order temperature coefficient"),
            Param("tc2", "1/°C²", 0.0, "second-order temperature coefficient"),
        ),
    },
    printer="circsim.netlist.printer:resistor_card",
)
class Resistor(EquationDevice):
    """R n+ n− value; a zero resistance becomes a 0 V branch (SPICE refuses R=0).

    i = V(n+,n−)/R from n+ to n−; R = 0: a branch current I(R) with V(n+,n−) = 0."""

    @classmethod
    def from_element(cls, element, env) -> Resistor:
        """At a `.TEMP` other than TNOM (27 °C) the value is R·(1 + TC1·ΔT + TC2·ΔT²), as
        SPICE does; the circuit's element keeps the nominal value."""
        dt = env.temp - TNOM
        if dt and (element.tc1 or element.tc2):
            f = 1.0 + element.tc1 * dt + element.tc2 * dt * dt
            if not f > 0:
                raise ElaborationError(
                    f"{element.name}: TC1/TC2 make the resistance {f:g} times its value at "
                    f"{env.temp:g} °C (it must stay positive)",
                    element.pos,
                )
            v = element.value
            scaled = v * f if _is_number(v) else Binary("*", v, Const(f))
            ac = element.ac * f if element.ac is not None else None
            element = dataclasses.replace(element, value=scaled, ac=ac)
        return cls(element)

    @property
    def needs_branch(self) -> bool:
        v = self.element.value
        return _is_number(v) and v == 0

    def _current(self) -> Expr:
        na, nb = self.element.nodes[:2]
        r = self.element.value
        return Binary("/", V(na, nb), Const(float(r)) if _is_number(r) else r)

    def contributions(self) -> list[Flow | Charge]:
        a, b = self.idx
        if self.branch is not None:
            na, nb = self.element.nodes[:2]
            return [
                Flow([(a, 1.0), (b, -1.0)], I(self.name)),
                Flow([(self.branch, 1.0)], V(na, nb)),
            ]
        return [Flow([(a, 1.0), (b, -1.0)], self._current())]

    def linear_current(self) -> tuple[list[int], list[float]] | None:
        if self.branch is not None or not _is_number(self.element.value):
            return None
        _, [(_, g)] = linear_form(self._current())
        idx, coef = [], []
        for k, c in zip(self.idx, (1.0, -1.0), strict=True):
            if k >= 0:
                idx.append(k)
                coef.append(g * c)
        return idx, coef

    def value_fault(self, x, t: float, smap: SignalMap) -> str | None:
        return _value_fault(self, "resistance", x, t, smap)


@register(
    C.Capacitor,
    Signature(
        "c",
        "capacitor",
        2,
        ("C n+ n- value [IC=v]", "C n+ n- C={expr} [IC=v]", "C n+ n- Q={expr} (charge form)"),
        positional=(Param("value", "F", None, "capacitance, or an expression"),),
        keywords=(
            Param("c", "F", None, "capacitance (keyword form)"),
            Param("q", "C", None, "charge as an expression of V(n+,n-) and time"),
            Param("ic", "V", None, "initial voltage"),
            _M,
            _SCALE,
            *_TC,
            _RSER,
            _LSER,
            _RPAR,
            _CPAR,
        ),
        doc="Capacitor, linear, behavioural (q = C(.)·v) or in charge form.",
        build="circsim.elaborate.elements:build_c",
        example="C1 a 0 {1e-06 * (1.0 + 0.5 * sin(6.283 * time))} IC=2.0",
    ),
    printer="circsim.netlist.printer:capacitor_card",
)
class Capacitor(EquationDevice):
    """C n+ n− value [IC=v], C n+ n− C={expr}, or C n+ n− Q={expr} (charge form)."""

    conducts_dc = False
    initial_condition = "voltage"

    def __init__(self, element, capmode: str = "charge"):
        super().__init__(element)
        self.capmode = capmode

    @classmethod
    def from_element(cls, element, env) -> Capacitor:
        return cls(element, capmode=env.options.capmode)

    def contributions(self) -> list[Flow | Charge]:
        a, b = self.idx
        el = self.element
        rows = [(a, 1.0), (b, -1.0)]
        if el.charge is not None:
            return [Charge(rows, el.charge)]
        vab = V(*el.nodes[:2])
        c = Const(float(el.value)) if _is_number(el.value) else el.value
        out: list[Flow | Charge] = [Charge(rows, Binary("*", c, vab))]
        if self.capmode == "ngspice" and not _is_number(el.value):
            from circsim.expr import diff, signals_of

            if signals_of(el.value):
                raise NotSupportedError(
                    "not supported yet: CAPMODE=NGSPICE for a capacitor whose value depends "
                    f"on signals ({self.name})",
                    self.pos,
                )
            # i = C·dv/dt = d(C·v)/dt − v·dC/dt: the extra conductance −dC/dt
            out.append(Flow(rows, Binary("*", Unary("-", diff(el.value, "time")), vab), True))
        return out

    def uic_charge(self, ic: float) -> tuple[int, float] | None:
        """(state, charge) that IC= sets under UIC, whatever the node voltages: C·IC for a
        constant or time-varying C; None for a charge form or a C of signals."""
        el = self.element
        if el.charge is not None:
            return None
        if _is_number(el.value):
            return self.eq.state(), el.value * ic
        from circsim.expr import compile_expr, signals_of

        if signals_of(el.value):
            return None
        return self.eq.state(), compile_expr(el.value, []).value(0.0, ()) * ic

    def value_fault(self, x, t: float, smap: SignalMap) -> str | None:
        return _value_fault(self, "capacitance", x, t, smap)


@register(
    C.Inductor,
    Signature(
        "l",
        "inductor",
        2,
        ("L n+ n- value [IC=i]", "L n+ n- L={expr} [IC=i]"),
        positional=(Param("value", "H", None, "inductance, or an expression"),),
        keywords=(
            Param("l", "H", None, "inductance (keyword form)"),
            Param("ic", "A", None, "initial current"),
            _M,
            _SCALE,
            *_TC,
            _RSER,
            _RPAR,
            _CPAR,
        ),
        doc="Inductor; an expression makes it behavioural (flux = L·i).",
        build="circsim.elaborate.elements:build_l",
        example="L1 a b 0.01 IC=0.5",
    ),
    printer="circsim.netlist.printer:inductor_card",
)
class Inductor(EquationDevice):
    """L n+ n− value [IC=i]: branch current from n+ to n−, flux state on the branch row."""

    needs_branch = True
    voltage_branch = True  # at DC
    initial_condition = "current"
    default_output = True

    def contributions(self) -> list[Flow | Charge]:
        a, b = self.idx
        br = self.branch
        el = self.element
        value = Const(float(el.value)) if _is_number(el.value) else el.value
        return [
            Flow([(a, 1.0), (b, -1.0)], I(self.name)),  # the branch current, n+ → n−
            Flow([(br, 1.0)], V(*el.nodes[:2])),  # v(a,b) − dφ/dt = 0
            Charge([(br, -1.0)], Binary("*", value, I(self.name))),
        ]

    @property
    def k(self) -> int:
        return self.eq.state()

    def value_fault(self, x, t: float, smap: SignalMap) -> str | None:
        return _value_fault(self, "inductance", x, t, smap)


@register(
    C.Coupling,
    Signature(
        "k",
        "coupled inductors",
        0,
        ("K L1 L2 [L3 ...] k",),
        positional=(Param("k", "", None, "coupling coefficient, -1 <= k <= 1"),),
        doc="Mutual coupling between two or more inductors.",
        build="circsim.elaborate.elements:build_k",
        example="L1 a 0 0.001\nL2 b 0 0.004\nK1 L1 L2 0.5",
    ),
    printer="circsim.netlist.printer:coupling_card",
)
class Coupling(Device):
    """K Lx Ly … k: mutual inductance between every pair of the named inductors."""

    conducts_dc = False  # no terminals of its own

    def allocate(self, ix: Unknowns) -> None:
        self.idx = ()

    def link(self, st: Stamps, devices: dict[str, Device]) -> None:
        el = self.element
        if not -1.0 <= el.k <= 1.0:
            raise ElaborationError(f"coupling {self.name}: k={el.k:g} is outside [-1, 1]", self.pos)
        found = []
        for name in el.inductors:
            ind = devices.get(name.lower())
            if not isinstance(ind, Inductor):
                raise ElaborationError(
                    f"coupling {self.name}: '{name}' is not an inductor in the circuit", self.pos
                )
            if not _is_number(ind.element.value):
                raise NotSupportedError(
                    f"not supported yet: coupling a behavioural inductor ({name})", self.pos
                )
            found.append(ind)
        for i, l1 in enumerate(found):
            for l2 in found[i + 1 :]:
                m = el.k * math.sqrt(l1.element.value * l2.element.value)
                st.add_s(l1.k, l2.branch, m)
                st.add_s(l2.k, l1.branch, m)

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        pass  # done by link() once all inductors exist
