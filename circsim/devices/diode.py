"""Diodes: the SPICE Shockley junction and the ideal (piecewise-linear) valve diode.

Shockley (`.MODEL D D(IS N RS BV IBV CJO VJ M FC TT)`), with GMIN in parallel:
    id = IS·(exp(vd/(N·Vt)) − 1) + GMIN·vd                    vd ≥ −3·N·Vt
    id = −IS·(1 + (3·N·Vt/(e·vd))³) + GMIN·vd                 −BV ≤ vd < −3·N·Vt
    id = −IS·exp(−(BV' + vd)/(N·Vt)) + GMIN·vd                 vd < −BV' (breakdown)
  BV' is SPICE's adjusted breakdown voltage, for which the current at −BV is IBV (1 mA).
    q  = TT·id + CJO·VJ/(1−M)·(1 − (1 − vd/VJ)^(1−M))          (linear beyond FC·VJ)
  The junction voltage is limited each Newton iteration with SPICE's `pnjlim`. RS > 0 adds
  an internal node. IS [A], N [-], RS [Ω], BV [V], IBV [A], CJO [F], VJ [V], M [-], TT [s].

Ideal diode (`.MODEL D D(RON= ROFF= VFWD=)`, LTspice's names; selected when any of RON,
ROFF, VFWD or IDEAL is given, whatever its value). Two states with a branch current i
(anode → cathode):
    on:   vd − Vfwd = RON·(i − Vfwd/ROFF)      (RON = 0: the zero-loss limit, vd = Vfwd)
    off:  i = vd/ROFF                          (ROFF = ∞: an open valve, i = 0)
  Defaults RON = 0 Ω, ROFF = ∞, VFWD = 0 V. The state flips by event location: while off
  the engine watches vd − Vfwd, while on the current; a sign change is located on the step
  and the step ends exactly there. Within a state the device is linear, so a circuit of
  linear parts and ideal valves needs one linear solve per step.
"""

from __future__ import annotations

import math

import numpy as np

from circsim import circuit as C
from circsim.devices.base import (
    VT_300K,
    Device,
    NlBranchCurrent,
    NlCharge,
    NlValues,
    SignalMap,
    TvValues,
)
from circsim.errors import ElaborationError, UnresolvedNameError
from circsim.mna import GROUND_INDEX, Stamps, Unknowns
from circsim.registry import Param, Signature, register

IDEAL_KEYS = ("ron", "roff", "vfwd", "ideal")

# `.MODEL name D(...)` parameters as the classes below read them. Names not listed are
# accepted and ignored. tests/api/test_model_params.py checks these defaults against the
# devices built from empty models, and the names against the `p.get` calls.
MODEL_PARAMS = (
    Param("is", "A", 1e-14, "saturation current; times the area"),
    Param("n", "", 1.0, "emission coefficient"),
    Param("rs", "Ω", 0.0, "series resistance; divided by the area; > 0 adds a node"),
    Param("bv", "V", math.inf, "reverse breakdown voltage"),
    Param("ibv", "A", 1e-3, "reverse current at −BV; times the area"),
    Param("cjo", "F", 0.0, "zero-bias junction capacitance (also CJ0); times the area"),
    Param("vj", "V", 1.0, "junction potential"),
    Param("m", "", 0.5, "grading coefficient"),
    Param("fc", "", 0.5, "depletion capacitance linear beyond FC·VJ"),
    Param("tt", "s", 0.0, "transit time (diffusion charge TT·id)"),
    Param("ron", "Ω", 0.0, "ideal valve: on resistance (0: the zero-loss limit)"),
    Param("roff", "Ω", math.inf, "ideal valve: off resistance (∞ or ≤ 0: open)"),
    Param("vfwd", "V", 0.0, "ideal valve: forward voltage at which it opens"),
    Param(
        "ideal",
        "",
        None,
        "given with any value, or any of RON, ROFF, VFWD given: the ideal valve "
        "(not scaled by the area), else the Shockley junction",
    ),
)


def is_ideal_model(params: dict[str, float]) -> bool:
    return any(k in params for k in IDEAL_KEYS)


def make_diode(element, env) -> Device:
    """The ideal valve when its model names any ideal key, else the Shockley junction."""
    if element.model is None:
        raise UnresolvedNameError(f"diode {element.name} has no model", element.pos)
    if is_ideal_model(element.model.params):
        return IdealDiode(element)
    return ShockleyDiode(element, env.temp)


def pnjlim(vnew: float, vold: float, vt: float, vcrit: float) -> tuple[float, bool]:
    """SPICE's junction voltage limiting: step at most logarithmically above vcrit."""
    if vnew > vcrit and abs(vnew - vold) > 2 * vt:
        if vold > 0:
            arg = 1 + (vnew - vold) / vt
            vnew = vold + vt * math.log(arg) if arg > 0 else vcrit
        else:
            vnew = vt * math.log(vnew / vt)
        return vnew, True
    return vnew, False


@register(
    C.Diode,
    Signature(
        "d",
        "diode",
        2,
        ("D anode cathode model [area] [OFF] [IC=v]",),
        positional=(Param("area", "", 1.0, "area factor"),),
        keywords=(
            Param("area", "", 1.0, "area factor"),
            Param("ic", "V", None, "initial voltage"),
            Param("m", "", 1.0, "parallel multiplier (multiplies the area)"),
        ),
        flags=("off",),
        doc="Diode with a .MODEL of type D.",
        models=("d",),
        build="circsim.elaborate.elements:build_d",
        example="D1 a b dmod 2.0 OFF\n.model dmod d(is=1e-12 n=1.5)",
    ),
    models={"d": MODEL_PARAMS},
    make=make_diode,
    printer="circsim.netlist.printer:diode_card",
)
class ShockleyDiode(Device):
    nonlinear = True
    emitter = "_shockley"
    has_flow = True

    def __init__(self, element, temp: float = 27.0):
        super().__init__(element)
        p = dict(element.model.params) if element.model else {}
        area = 1.0 if element.area is None else element.area
        if area <= 0:
            raise ElaborationError(f"diode {element.name}: area must be positive", element.pos)
        self.is_ = p.get("is", 1e-14) * area
        self.n = p.get("n", 1.0)
        self.rs = p.get("rs", 0.0) / area
        self.bv = p.get("bv", math.inf)
        self.cjo = p.get("cjo", p.get("cj0", 0.0)) * area
        self.vj = p.get("vj", 1.0)
        self.m = p.get("m", 0.5)
        self.fc = p.get("fc", 0.5)
        self.tt = p.get("tt", 0.0)
        if self.is_ <= 0 or self.n <= 0:
            raise ElaborationError(f"diode {self.name}: IS and N must be positive", self.pos)
        vt = 1.380649e-23 * (temp + 273.15) / 1.602176634e-19 if temp != 27.0 else VT_300K
        self.vte = self.n * vt
        self.vcrit = self.vte * math.log(self.vte / (math.sqrt(2) * self.is_))
        self.ibv = p.get("ibv", 1e-3) * area
        self.xbv = self._breakdown_voltage()

    def _breakdown_voltage(self) -> float:
        """SPICE's adjusted breakdown voltage: the reverse current at vd = −BV is IBV."""
        bv, vt, is_ = self.bv, self.vte, self.is_
        if math.isinf(bv):
            return bv
        cbv = self.ibv
        if cbv < is_ * bv / vt:
            return bv
        xbv = bv - vt * math.log(1 + cbv / is_)
        for _ in range(25):
            xbv = bv - vt * math.log(cbv / is_ + 1 - xbv / vt)
            xcbv = is_ * (math.exp((bv - xbv) / vt) - 1 + xbv / vt)
            if abs(xcbv - cbv) <= 1e-3 * cbv:
                break
        return xbv

    def allocate(self, ix: Unknowns) -> None:
        super().allocate(ix)
        a, c = self.idx
        self.anode_int = a
        if self.rs > 0:
            self.anode_int = ix.add_node(f"{self.name}#internal")
            ix.internal.add(f"{self.name}#internal")

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        a, c = self.idx
        ai = self.anode_int
        if self.rs > 0:
            st.add_conductance(a, ai, 1.0 / self.rs)
        cols = [ai, c]
        self.cur = NlBranchCurrent(st, [(ai, 1.0), (c, -1.0)], cols)
        self.charge = None
        if self.cjo > 0 or self.tt > 0:
            self.charge = NlCharge(st, self.name, [(ai, 1.0), (c, -1.0)], cols)
        self.vd_old = 0.0
        self.last_lin: tuple[float, float, float] | None = None  # (vd, id, gd) of the last load

    def init_newton(self, x: np.ndarray) -> None:
        self.vd_old = self._vd(x)

    def _vd(self, x: np.ndarray) -> float:
        va = x[self.anode_int] if self.anode_int != GROUND_INDEX else 0.0
        vc = x[self.idx[1]] if self.idx[1] != GROUND_INDEX else 0.0
        return va - vc

    def current(self, vd: float, gmin: float) -> tuple[float, float]:
        vte, is_ = self.vte, self.is_
        if vd >= -3 * vte:
            u = vd / vte
            if u > 700.0:  # beyond exp's range: continue linearly, value and slope agreeing
                e = math.exp(700.0)
                return is_ * (e * (1 + u - 700.0) - 1) + gmin * vd, is_ * e / vte + gmin
            e = math.exp(u)
            return is_ * (e - 1) + gmin * vd, is_ * e / vte + gmin
        if vd >= -self.xbv:
            arg = 3 * vte / (vd * math.e)
            arg = arg**3
            return -is_ * (1 + arg) + gmin * vd, is_ * 3 * arg / vd + gmin
        e = math.exp(min(-(self.xbv + vd) / vte, 700.0))
        return -is_ * e + gmin * vd, is_ * e / vte + gmin

    def flow(self, x: np.ndarray, gmin: float) -> float | None:
        return self.current(self._vd(x), gmin)[0]

    def charge_of(self, vd: float, id_: float, gd: float) -> tuple[float, float]:
        q, cap = self.tt * id_, self.tt * gd
        if self.cjo > 0:
            vj, m, fc = self.vj, self.m, self.fc
            if vd < fc * vj:
                arg = 1 - vd / vj
                q += self.cjo * vj / (1 - m) * (1 - arg ** (1 - m))
                cap += self.cjo * arg ** (-m)
            else:
                f1 = vj / (1 - m) * (1 - (1 - fc) ** (1 - m))
                f2 = (1 - fc) ** (1 + m)
                f3 = 1 - fc * (1 + m)
                q += self.cjo * (
                    f1 + (f3 * (vd - fc * vj) + m / (2 * vj) * (vd**2 - (fc * vj) ** 2)) / f2
                )
                cap += self.cjo / f2 * (f3 + m * vd / vj)
        return q, cap

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        vd = self._vd(x)
        xbv = self.xbv
        if vd < min(0.0, -xbv + 10 * self.vte):
            # in breakdown the reverse junction is limited like a forward one (SPICE)
            vt_lim, limited = pnjlim(-(vd + xbv), -(self.vd_old + xbv), self.vte, self.vcrit)
            vd_lim = -(vt_lim + xbv)
        else:
            vd_lim, limited = pnjlim(vd, self.vd_old, self.vte, self.vcrit)
        if limited:
            nl.limited = True
        self.vd_old = vd_lim
        id_, gd = self.current(vd_lim, nl.gmin)
        # SPICE's device convergence test: the last linearisation must predict the current
        # at this point (node-voltage tolerances alone accept a steep junction too early)
        if self.last_lin is not None and not limited:
            v0, i0, g0 = self.last_lin
            predicted = i0 + g0 * (vd_lim - v0)
            if abs(predicted - id_) > nl.reltol * max(abs(predicted), abs(id_)) + nl.abstol:
                nl.limited = True
        self.last_lin = (vd_lim, id_, gd)
        # Linearised at the limited voltage: i(x) ≈ id + gd·(vd(x) − vd_lim).
        di = (gd, -gd)
        i_at_x = id_ + gd * (vd - vd_lim)
        self.cur.write(nl, x, i_at_x, di)
        if self.charge is not None:
            q, cap = self.charge_of(vd_lim, id_, gd)
            self.charge.write(nl, q + cap * (vd - vd_lim), (cap, -cap))


class IdealDiode(Device):
    """The ideal valve: a second device of the D kind (see make_diode)."""

    time_varying = True
    has_events = True
    needs_branch = True  # conducts DC: when on; the operating point decides its state
    emitter = "_ideal"
    has_flow = True

    def __init__(self, element):
        super().__init__(element)
        p = element.model.params if element.model else {}
        self.ron = float(p.get("ron", 0.0))
        roff = float(p.get("roff", math.inf))
        self.goff = 0.0 if math.isinf(roff) or roff <= 0 else 1.0 / roff
        self.vfwd = float(p.get("vfwd", 0.0))
        if self.ron < 0:
            raise ElaborationError(f"diode {self.name}: RON must not be negative", self.pos)
        self.on = False
        self.i_scale = 0.0
        self._stamped: bool | None = None

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        a, c = self.idx
        br = self.branch
        st.add_branch_kcl(a, c, br)
        self.slots = [st.tv_g_slot(br, a), st.tv_g_slot(br, c), st.tv_g_slot(br, br)]
        self.b_slot = st.tv_b_slot(br)

    def update(self, t: float, tv: TvValues) -> None:
        if self._stamped == self.on:
            return  # the slots still hold this state's stamp
        self._stamped = self.on
        if self.on:
            # vd − RON·i = Vfwd − RON·Goff·Vfwd
            tv.g[self.slots] = (1.0, -1.0, -self.ron)
            tv.b[self.b_slot] = self.vfwd * (1.0 - self.ron * self.goff)
        else:
            # Goff·vd − i = 0
            tv.g[self.slots] = (self.goff, -self.goff, -1.0)
            tv.b[self.b_slot] = 0.0

    def vd(self, x: np.ndarray) -> float:
        a, c = self.idx
        return (x[a] if a >= 0 else 0.0) - (x[c] if c >= 0 else 0.0)

    def flow(self, x: np.ndarray, gmin: float) -> float | None:
        return float(x[self.branch]) if self.on else None

    def switching(self, x: np.ndarray) -> float:
        """Positive when the present state is wrong (the valve should flip)."""
        if self.on:
            return -(x[self.branch] - self.goff * self.vfwd)
        return self.vd(x) - self.vfwd

    def tolerance(self, x: np.ndarray, reltol: float, vntol: float, abstol: float) -> float:
        if self.on:
            self.i_scale = max(self.i_scale, abs(x[self.branch]))
            return 1e-3 * reltol * self.i_scale + abstol
        a, c = self.idx
        scale = max(abs(x[a]) if a >= 0 else 0.0, abs(x[c]) if c >= 0 else 0.0)
        return 1e-3 * reltol * scale + vntol

    def flip(self) -> None:
        self.on = not self.on
