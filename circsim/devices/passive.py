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

import math

import numpy as np

from circsim import circuit as C
from circsim.devices.base import (
    CompiledInputs,
    Device,
    NlBranchCurrent,
    NlCharge,
    NlValues,
    SignalMap,
    TvValues,
)
from circsim.errors import ElaborationError, NotSupportedError
from circsim.mna import Stamps, Unknowns
from circsim.registry import Param, Signature, register

_TC = (
    Param("tc1", "1/°C", 0.0, "first-order temperature coefficient"),
    Param("tc2", "1/°C²", 0.0, "second-order temperature coefficient"),
    Param("tc", "1/°C", 0.0, "TC=tc1[,tc2] (PSPICE/Capture form)"),
)
_M = Param("m", "", 1.0, "parallel multiplier: M elements in parallel")


def _is_number(v) -> bool:
    return isinstance(v, (int, float))


@register(
    C.Resistor,
    Signature(
        "r",
        "resistor",
        2,
        ("R n+ n- value [TC=tc1[,tc2]]", "R n+ n- R={expr}", "R n+ n- {expr of time/V()/I()}"),
        positional=(Param("value", "Ω", None, "resistance, or an expression (behavioural)"),),
        keywords=(Param("r", "Ω", None, "resistance (keyword form)"), _M, *_TC),
        doc="Linear resistor; an expression of time or signals makes it behavioural.",
        build="circsim.elaborate.elements:build_r",
        example="R1 a b 2.5 tc1=0.001 tc2=0.0",
    ),
    printer="circsim.netlist.printer:resistor_card",
)
class Resistor(Device):
    """R n+ n− value; a zero resistance becomes a 0 V branch (SPICE refuses R=0)."""

    emitter = "_resistor"

    @property
    def needs_branch(self) -> bool:
        v = self.element.value
        return _is_number(v) and v == 0

    def linear_current(self) -> tuple[list[int], list[float]] | None:
        v = self.element.value
        if _is_number(v) and v != 0:
            a, b = self.idx
            idx, coef = [], []
            for i, c in ((a, 1.0 / v), (b, -1.0 / v)):
                if i >= 0:
                    idx.append(i)
                    coef.append(c)
            return idx, coef
        return None

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        a, b = self.idx
        v = self.element.value
        if _is_number(v):
            if self.branch is not None:
                st.add_voltage_branch(a, b, self.branch)
            else:
                st.add_conductance(a, b, 1.0 / v)
            return
        self.ci = CompiledInputs(v, smap, self.pos, extra_cols=(a, b))
        if not self.ci.signals:
            self.time_varying = True
            self.slots = [st.tv_g_slot(r, c) for r in (a, b) for c in (a, b)]
        else:
            self.nonlinear = True
            self.cur = NlBranchCurrent(st, [(a, 1.0), (b, -1.0)], self.ci.cols)
            self.ia = self.ci.col_pos.get(a)
            self.ib = self.ci.col_pos.get(b)

    def update(self, t: float, tv: TvValues) -> None:
        r = self.ci.value(t, ())
        g = 1.0 / r
        tv.g[self.slots] = (g, -g, -g, g)

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        r, dr = self.ci.value_and_dx(t, x)
        va = x[self.idx[0]] if self.idx[0] >= 0 else 0.0
        vb = x[self.idx[1]] if self.idx[1] >= 0 else 0.0
        v = va - vb
        i = v / r
        k = -v / (r * r)
        di = [k * d for d in dr]
        if self.ia is not None:
            di[self.ia] += 1.0 / r
        if self.ib is not None:
            di[self.ib] -= 1.0 / r
        self.cur.write(nl, x, i, di)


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
            *_TC,
        ),
        doc="Capacitor, linear, behavioural (q = C(.)·v) or in charge form.",
        build="circsim.elaborate.elements:build_c",
        example="C1 a 0 {1e-06 * (1.0 + 0.5 * sin(6.283 * time))} IC=2.0",
    ),
    printer="circsim.netlist.printer:capacitor_card",
)
class Capacitor(Device):
    """C n+ n− value [IC=v], C n+ n− C={expr}, or C n+ n− Q={expr} (charge form)."""

    conducts_dc = False
    initial_condition = "voltage"
    emitter = "_capacitor"

    def __init__(self, element, capmode: str = "charge"):
        super().__init__(element)
        self.capmode = capmode

    @classmethod
    def from_element(cls, element, env) -> Capacitor:
        return cls(element, capmode=env.options.capmode)

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        a, b = self.idx
        el = self.element
        rows = [(a, 1.0), (b, -1.0)]
        if el.charge is not None:
            self.ci = CompiledInputs(el.charge, smap, self.pos, extra_cols=(a, b))
            self.nonlinear = True
            self.charge_form = True
            self.q = NlCharge(st, self.name, rows, self.ci.cols)
            return
        self.charge_form = False
        v = el.value
        if _is_number(v):
            self.k = st.add_state(self.name, rows)
            st.add_s(self.k, a, v)
            st.add_s(self.k, b, -v)
            return
        self.ci = CompiledInputs(v, smap, self.pos, extra_cols=(a, b))
        if not self.ci.signals:
            self.time_varying = True
            self.k = st.add_state(self.name, rows)
            self.slots = [st.tv_s_slot(self.k, a), st.tv_s_slot(self.k, b)]
            if self.capmode == "ngspice":
                from circsim.expr import compile_expr, diff

                # i = C·dv/dt = d(C·v)/dt − v·dC/dt: the extra conductance −dC/dt.
                self.dcdt = compile_expr(diff(v, "time"), [])
                self.g_slots = [st.tv_g_slot(r, c) for r in (a, b) for c in (a, b)]
            return
        if self.capmode == "ngspice":
            raise NotSupportedError(
                "not supported yet: CAPMODE=NGSPICE for a capacitor whose value depends on "
                f"signals ({self.name})",
                self.pos,
            )
        self.nonlinear = True
        self.q = NlCharge(st, self.name, rows, self.ci.cols)
        self.ia = self.ci.col_pos.get(a)
        self.ib = self.ci.col_pos.get(b)

    def update(self, t: float, tv: TvValues) -> None:
        c = self.ci.value(t, ())
        tv.s[self.slots] = (c, -c)
        if self.capmode == "ngspice":
            g = 0.0 if tv.dc else -float(self.dcdt.value(t, ()))
            tv.g[self.g_slots] = (g, -g, -g, g)

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        if self.charge_form:
            q, dq = self.ci.value_and_dx(t, x)
            self.q.write(nl, q, dq)
            return
        c, dc = self.ci.value_and_dx(t, x)
        va = x[self.idx[0]] if self.idx[0] >= 0 else 0.0
        vb = x[self.idx[1]] if self.idx[1] >= 0 else 0.0
        v = va - vb
        dq = [v * d for d in dc]
        if self.ia is not None:
            dq[self.ia] += c
        if self.ib is not None:
            dq[self.ib] -= c
        self.q.write(nl, c * v, dq)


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
            *_TC,
        ),
        doc="Inductor; an expression makes it behavioural (flux = L·i).",
        build="circsim.elaborate.elements:build_l",
        example="L1 a b 0.01 IC=0.5",
    ),
    printer="circsim.netlist.printer:inductor_card",
)
class Inductor(Device):
    """L n+ n− value [IC=i]: branch current from n+ to n−, flux state on the branch row."""

    needs_branch = True
    voltage_branch = True  # at DC
    initial_condition = "current"
    default_output = True
    emitter = "_inductor"

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        a, b = self.idx
        br = self.branch
        st.add_voltage_branch(a, b, br)
        rows = [(br, -1.0)]  # v(a,b) − dφ/dt = 0
        v = self.element.value
        if _is_number(v):
            self.k = st.add_state(self.name, rows)
            st.add_s(self.k, br, v)
            return
        self.ci = CompiledInputs(v, smap, self.pos, extra_cols=(br,))
        if not self.ci.signals:
            self.time_varying = True
            self.k = st.add_state(self.name, rows)
            self.slot = st.tv_s_slot(self.k, br)
        else:
            self.nonlinear = True
            self.q = NlCharge(st, self.name, rows, self.ci.cols)
            self.ibr = self.ci.col_pos[br]

    def update(self, t: float, tv: TvValues) -> None:
        tv.s[self.slot] = self.ci.value(t, ())

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        l_val, dl = self.ci.value_and_dx(t, x)
        i = x[self.branch]
        dq = [i * d for d in dl]
        dq[self.ibr] += l_val
        self.q.write(nl, l_val * i, dq)


@register(
    C.Coupling,
    Signature(
        "k",
        "coupled inductors",
        0,
        ("K L1 L2 [L3 ...] k",),
        positional=(Param("k", "", None, "coupling coefficient, 0 < k <= 1"),),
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
