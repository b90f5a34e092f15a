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
from circsim.solve.mna import Stamps, Unknowns


def _is_number(v) -> bool:
    return isinstance(v, (int, float))


class Resistor(Device):
    """R n+ n− value; a zero resistance becomes a 0 V branch (SPICE refuses R=0)."""

    def allocate_branches(self, ix: Unknowns) -> None:
        v = self.element.value
        self.branch = None
        if _is_number(v) and v == 0:
            self.branch = ix.add_branch(self.name)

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


class Capacitor(Device):
    """C n+ n− value [IC=v], C n+ n− C={expr}, or C n+ n− Q={expr} (charge form)."""

    def __init__(self, element, capmode: str = "charge"):
        super().__init__(element)
        self.capmode = capmode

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


class Inductor(Device):
    """L n+ n− value [IC=i]: branch current from n+ to n−, flux state on the branch row."""

    def allocate_branches(self, ix: Unknowns) -> None:
        self.branch = ix.add_branch(self.name)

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


class Coupling(Device):
    """K Lx Ly … k: mutual inductance between every pair of the named inductors."""

    def allocate(self, ix: Unknowns) -> None:
        self.idx = ()

    def setup_coupling(self, st: Stamps, inductors: dict[str, Inductor]) -> None:
        el = self.element
        if not -1.0 <= el.k <= 1.0:
            raise ElaborationError(f"coupling {self.name}: k={el.k:g} is outside [-1, 1]", self.pos)
        found = []
        for name in el.inductors:
            ind = inductors.get(name.lower())
            if ind is None:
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
        pass  # done by setup_coupling once all inductors exist
