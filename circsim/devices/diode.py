"""Diodes: the SPICE Shockley junction and the ideal (piecewise-linear) valve diode.

Shockley (`.MODEL D D(IS N RS BV IBV CJO VJ M FC TT)`), with GMIN in parallel:
    id = IS·(exp(vd/(N·Vt)) − 1) + GMIN·vd                    vd ≥ −3·N·Vt
    id = −IS·(1 + (3·N·Vt/(e·vd))³) + GMIN·vd                 −BV ≤ vd < −3·N·Vt
    id = −IS·exp(−(BV' + vd)/(N·Vt)) + GMIN·vd                 vd < −BV' (breakdown)
  BV' is SPICE's adjusted breakdown voltage, for which the current at −BV is IBV (1 mA).
  ngspice's forward additions (dioload.c), when given: the recombination current
  ISR·(exp(vd/(NR·Vt)) − 1)·((1 − vd/VJ)² + 0.005)^(M/2), and the high-injection knee
  id → id/(1 + √(id/IKF)) (both forward only, before GMIN).
    q  = TT·id + CJO·VJ/(1−M)·(1 − (1 − vd/VJ)^(1−M))          (linear beyond FC·VJ)
  Away from TNOM, IS and ISR follow EG and XTI, and CJO and VJ follow ngspice's diotemp.c
  (its default TLEVC = 0); VJ is limited to 1/FC as there.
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

from circsim import circuit as C
from circsim.devices.base import VT_300K, Device
from circsim.devices.equations import (
    GMIN,
    NEW,
    OLD,
    STATE,
    Charge,
    EquationDevice,
    Event,
    Flow,
    I,
    Limited,
    V,
)
from circsim.errors import ElaborationError, UnresolvedNameError
from circsim.expr.nodes import Binary, Call, Const, Expr, Signal, Ternary, Unary
from circsim.mna import Unknowns
from circsim.registry import Param, Signature, register

IDEAL_KEYS = ("ron", "roff", "vfwd", "ideal")

# `.MODEL name D(...)` parameters as the classes below read them. Names not listed are
# ignored with a warning (circsim.elaborate.elaborator). tests/api/test_model_params.py
# checks these defaults against the devices built from empty models, and the names against
# the `p.get` calls.
MODEL_PARAMS = (
    Param("is", "A", 1e-14, "saturation current (also JS); times the area", ("js",)),
    Param("n", "", 1.0, "emission coefficient"),
    Param("rs", "Ω", 0.0, "series resistance; divided by the area; > 0 adds a node"),
    Param("bv", "V", math.inf, "reverse breakdown voltage"),
    Param("ibv", "A", 1e-3, "reverse current at −BV (also IB); times the area", ("ib",)),
    Param(
        "cjo",
        "F",
        0.0,
        "zero-bias junction capacitance (also CJ0, CJ); times the area",
        ("cj0", "cj"),
    ),
    Param("vj", "V", 1.0, "junction potential (also PB)", ("pb",)),
    Param("m", "", 0.5, "grading coefficient (also MJ)", ("mj",)),
    Param("fc", "", 0.5, "depletion capacitance linear beyond FC·VJ"),
    Param("tt", "s", 0.0, "transit time (diffusion charge TT·id)"),
    Param("isr", "A", None, "recombination saturation current (ngspice); times the area"),
    Param("nr", "", 1.0, "recombination emission coefficient"),
    Param(
        "ikf", "A", None, "forward knee current, high injection (also IK); times the area", ("ik",)
    ),
    Param("eg", "eV", 1.11, "activation energy: IS's temperature dependence"),
    Param("xti", "", 3.0, "saturation current temperature exponent"),
    Param("tnom", "°C", 27.0, "the temperature the parameters are measured at"),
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


_KOVERQ = 1.380649e-23 / 1.602176634e-19
_REFTEMP = 300.15  # K: ngspice's REFTEMP, the reference of its junction-potential law


def _junction_at(cjo: float, vj: float, m: float, temp: float, tnom: float) -> tuple[float, float]:
    """CJO and VJ at `temp` for values measured at `tnom` (°C): ngspice's diotemp.c with
    TLEVC = 0, the silicon band gap's law for the junction potential."""
    k, q = 1.380649e-23, 1.602176634e-19

    def pb_shift(t: float) -> float:  # ngspice's pbfact at t kelvin
        egfet = 1.16 - 7.02e-4 * t * t / (t + 1108)
        arg = -egfet / (2 * k * t) + 1.1150877 / (2 * k * _REFTEMP)
        return -2 * _KOVERQ * t * (1.5 * math.log(t / _REFTEMP) + q * arg)

    t, tn = temp + 273.15, tnom + 273.15
    pbo = (vj - pb_shift(tn)) / (tn / _REFTEMP)
    gmaold = (vj - pbo) / pbo
    vj_t = pb_shift(t) + t / _REFTEMP * pbo
    gmanew = (vj_t - pbo) / pbo
    cj = cjo / (1 + m * (400e-6 * (tn - _REFTEMP) - gmaold))
    cj *= 1 + m * (400e-6 * (t - _REFTEMP) - gmanew)
    return cj, vj_t


def canonical_params(params: dict[str, float]) -> dict[str, float]:
    """The model's values under the table's names: ngspice 39's synonyms (JS, CJ0, CJ, PB,
    MJ, IB, IK) read as the parameter they name, the parameter's own name first."""
    out = dict(params)
    for p in MODEL_PARAMS:
        for alias in p.aliases:
            if alias in out:
                value = out.pop(alias)
                out.setdefault(p.name, value)
    return out


def is_ideal_model(params: dict[str, float]) -> bool:
    return any(k in params for k in IDEAL_KEYS)


def make_diode(element, env) -> Device:
    """The ideal valve when its model names any ideal key, else the Shockley junction."""
    if element.model is None:
        raise UnresolvedNameError(f"diode {element.name} has no model", element.pos)
    if is_ideal_model(element.model.params):
        return IdealDiode(element)
    return ShockleyDiode(element, env.temp)


def pnjlim(vnew: Expr, vold: Expr, vt: float, vcrit: float) -> tuple[Expr, Expr]:
    """SPICE's junction voltage limiting, as trees: (the limited value, the condition under
    which it acts). Above vcrit a step of more than 2·vt grows logarithmically."""
    vt_, step = Const(vt), Binary("-", vnew, vold)
    acts = Binary(
        "&&",
        Binary(">", vnew, Const(vcrit)),
        Binary(">", Call("abs", (step,)), Const(2 * vt)),
    )
    arg = Binary("+", Const(1.0), Binary("/", step, vt_))
    from_old = Binary("+", vold, Binary("*", vt_, Call("log", (arg,))))
    limited = Ternary(
        Binary(">", vold, Const(0.0)),
        Ternary(Binary(">", arg, Const(0.0)), from_old, Const(vcrit)),
        Binary("*", vt_, Call("log", (Binary("/", vnew, vt_),))),
    )
    return Ternary(acts, limited, vnew), acts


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
class ShockleyDiode(EquationDevice):
    """Described once (circsim.devices.equations): the current and the charge as trees of
    the junction voltage, which pnjlim limits (`limited_inputs`); the kernel's C, the
    Jacobian and the device convergence test come from them."""

    nonlinear = True
    has_flow = True

    def __init__(self, element, temp: float = 27.0):
        super().__init__(element)
        p = canonical_params(element.model.params) if element.model else {}
        area = 1.0 if element.area is None else element.area
        if area <= 0:
            raise ElaborationError(f"diode {element.name}: area must be positive", element.pos)
        self.is_ = p.get("is", 1e-14) * area
        self.n = p.get("n", 1.0)
        self.rs = p.get("rs", 0.0) / area
        self.bv = p.get("bv", math.inf)
        self.cjo = p.get("cjo", 0.0) * area
        self.vj = p.get("vj", 1.0)
        self.m = p.get("m", 0.5)
        self.fc = p.get("fc", 0.5)
        self.tt = p.get("tt", 0.0)
        if self.is_ <= 0 or self.n <= 0:
            raise ElaborationError(f"diode {self.name}: IS and N must be positive", self.pos)
        self.vt = vt = _KOVERQ * (temp + 273.15) if temp != 27.0 else VT_300K
        self.vte = self.n * vt
        self.eg, self.xti = p.get("eg", 1.11), p.get("xti", 3.0)
        tnom = p.get("tnom", 27.0)
        isr, self.nr, ikf = p.get("isr"), p.get("nr", 1.0), p.get("ikf")
        self.isr = None if isr is None else isr * area
        # ngspice drops a knee current below its EPSMIN (1e-28) as not given
        self.ikf = None if ikf is None or ikf < 1e-28 else ikf * area
        if self.nr <= 0 or (self.isr is not None and self.isr < 0):
            raise ElaborationError(f"diode {self.name}: ISR must be ≥ 0 and NR > 0", self.pos)
        if temp != tnom:
            # SPICE's IS(T) (ngspice diotemp.c): IS·e^((T/Tnom−1)·EG/(N·Vt))·(T/Tnom)^(XTI/N),
            # ISR's the same with NR
            ratio = (temp + 273.15) / (tnom + 273.15)
            arg = (ratio - 1) * self.eg / self.vte + self.xti / self.n * math.log(ratio)
            self.is_ *= math.exp(arg)
            if self.isr is not None:
                vtr = self.nr * vt
                self.isr *= math.exp(
                    (ratio - 1) * self.eg / vtr + self.xti / self.nr * math.log(ratio)
                )
            self.cjo, self.vj = _junction_at(self.cjo, self.vj, self.m, temp, tnom)
        if self.fc * self.vj > 1.0:  # ngspice's limit, at every temperature
            self.vj = 1.0 / self.fc
        self.vcrit = self.vte * math.log(self.vte / (math.sqrt(2) * self.is_))
        self.ibv = p.get("ibv", 1e-3) * area
        self.xbv = self._breakdown_voltage()

    def _breakdown_voltage(self) -> float:
        """SPICE's adjusted breakdown voltage: the reverse current at vd = −BV is IBV."""
        # ngspice's diotemp.c: N·Vt in the exponentials, Vt alone in the linear terms
        bv, vt, vte, is_ = self.bv, self.vt, self.vte, self.is_
        if math.isinf(bv):
            return bv
        cbv = self.ibv
        if cbv < is_ * bv / vt:
            return bv
        xbv = bv - vte * math.log(1 + cbv / is_)
        for _ in range(25):
            xbv = bv - vte * math.log(cbv / is_ + 1 - xbv / vt)
            xcbv = is_ * (math.exp((bv - xbv) / vte) - 1 + xbv / vt)
            if abs(xcbv - cbv) <= 1e-3 * cbv:
                break
        return xbv

    def allocate(self, ix: Unknowns) -> None:
        super().allocate(ix)
        self.anode_int = self.idx[0]
        self.junction = self.element.nodes[0]  # the junction's anode node, by name
        if self.rs > 0:
            self.junction = f"{self.name}#internal"
            self.anode_int = ix.add_node(self.junction)
            ix.internal.add(self.junction)

    def vd(self) -> Signal:
        """The junction voltage (after RS)."""
        return V(self.junction, self.element.nodes[1])

    def current(self, v: Expr) -> Expr:
        """The junction current at v, with GMIN in parallel (the header's three regions;
        beyond exp's range forward, continued linearly)."""
        is_, vte = Const(self.is_), Const(self.vte)
        with_gmin = lambda i: Binary("+", i, Binary("*", GMIN, v))  # noqa: E731
        u = Binary("/", v, vte)
        big = Binary(
            "*",
            is_,
            Binary(
                "-",
                Binary(
                    "*",
                    Const(math.exp(700.0)),
                    Binary("-", Binary("+", Const(1.0), u), Const(700.0)),
                ),
                Const(1.0),
            ),
        )
        normal = Binary("*", is_, Binary("-", Call("exp", (u,)), Const(1.0)))
        forward = Ternary(Binary(">", u, Const(700.0)), big, normal)
        if self.isr is not None:
            forward = Binary("+", forward, self._recombination(v))
        if self.ikf is not None:
            knee = Binary(
                "/",
                forward,
                Binary("+", Const(1.0), Call("sqrt", (Binary("/", forward, Const(self.ikf)),))),
            )
            forward = Ternary(Binary(">", forward, Const(1e-18)), knee, forward)
        forward = with_gmin(forward)
        arg = Binary("/", Const(3 * self.vte), Binary("*", v, Const(math.e)))
        reverse = Binary(
            "*", Unary("-", is_), Binary("+", Const(1.0), Binary("**", arg, Const(3.0)))
        )
        reverse = with_gmin(reverse)
        if not math.isinf(self.xbv):
            over = Binary("/", Unary("-", Binary("+", Const(self.xbv), v)), vte)
            down = Binary("*", Unary("-", is_), Call("exp", (Call("min", (over, Const(700.0))),)))
            reverse = Ternary(Binary(">=", v, Const(-self.xbv)), reverse, with_gmin(down))
        return Ternary(Binary(">=", v, Const(-3 * self.vte)), forward, reverse)

    def _recombination(self, v: Expr) -> Expr:
        """ngspice's recombination current ISR·(exp(v/(NR·Vt)) − 1)·((1 − v/VJ)² + 0.005)^(M/2)
        (dioload.c; exp's argument capped, as no forward current reaches it)."""
        u = Call("min", (Binary("/", v, Const(self.nr * self.vt)), Const(700.0)))
        rec = Binary("*", Const(self.isr), Binary("-", Call("exp", (u,)), Const(1.0)))
        arg = Binary("-", Const(1.0), Binary("/", v, Const(self.vj)))
        gen = Binary(
            "**", Binary("+", Binary("**", arg, Const(2.0)), Const(0.005)), Const(self.m / 2)
        )
        return Binary("*", rec, gen)

    def charge(self, v: Expr, i: Expr) -> Expr:
        """TT·i plus the depletion charge (linear in the capacitance beyond FC·VJ)."""
        q = Binary("*", Const(self.tt), i)
        if self.cjo <= 0:
            return q
        cjo, vj, m, fc = self.cjo, self.vj, self.m, self.fc
        arg = Binary("-", Const(1.0), Binary("/", v, Const(vj)))
        below = Binary(
            "*",
            Const(cjo * vj / (1 - m)),
            Binary("-", Const(1.0), Binary("**", arg, Const(1 - m))),
        )
        f1 = vj / (1 - m) * (1 - (1 - fc) ** (1 - m))
        f2 = (1 - fc) ** (1 + m)
        f3 = 1 - fc * (1 + m)
        square = Binary("-", Binary("**", v, Const(2.0)), Const((fc * vj) ** 2))
        above = Binary(
            "*",
            Const(cjo),
            Binary(
                "+",
                Const(f1),
                Binary(
                    "/",
                    Binary(
                        "+",
                        Binary("*", Const(f3), Binary("-", v, Const(fc * vj))),
                        Binary("*", Const(m / (2 * vj)), square),
                    ),
                    Const(f2),
                ),
            ),
        )
        return Binary("+", q, Ternary(Binary("<", v, Const(fc * vj)), below, above))

    def contributions(self) -> list[Flow | Charge]:
        a, c = self.idx
        ai, v = self.anode_int, self.vd()
        out: list[Flow | Charge] = []
        if self.rs > 0:
            out.append(
                Flow(
                    [(a, 1.0), (ai, -1.0)],
                    Binary("/", V(self.element.nodes[0], self.junction), Const(self.rs)),
                )
            )
        i = self.current(v)
        out.append(Flow([(ai, 1.0), (c, -1.0)], i, judged=True))
        if self.cjo > 0 or self.tt > 0:
            out.append(Charge([(ai, 1.0), (c, -1.0)], self.charge(v, i)))
        return out

    def limited_inputs(self) -> list[Limited]:
        """pnjlim on the junction voltage; in breakdown, on the reverse junction (SPICE)."""
        vte, vcrit = self.vte, self.vcrit
        value, acts = pnjlim(NEW, OLD, vte, vcrit)
        if not math.isinf(self.xbv):
            xbv = Const(self.xbv)
            flipped = lambda e: Unary("-", Binary("+", e, xbv))  # noqa: E731
            r_value, r_acts = pnjlim(flipped(NEW), flipped(OLD), vte, vcrit)
            reverse = Binary("<", NEW, Const(min(0.0, -self.xbv + 10 * vte)))
            value = Ternary(reverse, Unary("-", Binary("+", r_value, xbv)), value)
            acts = Ternary(reverse, r_acts, acts)
        return [Limited(self.vd(), value, acts)]


class IdealDiode(EquationDevice):
    """The ideal valve: a second device of the D kind (see make_diode). Described once
    (circsim.devices.equations): its branch law per state and its switching, as trees over
    STATE; the kernel's stamps and event functions come from them."""

    has_events = True
    needs_branch = True  # conducts DC: when on; the operating point decides its state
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

    def contributions(self) -> list[Flow | Charge]:
        a, c = self.idx
        anode, cathode = self.element.nodes[:2]
        i, vd = I(self.name), V(anode, cathode)
        ron, goff, vfwd = Const(self.ron), Const(self.goff), Const(self.vfwd)
        # on: vd − RON·i = Vfwd·(1 − RON·Goff); off: Goff·vd − i = 0
        on = Binary(
            "-",
            Binary("-", vd, Binary("*", ron, i)),
            Binary("*", vfwd, Binary("-", Const(1.0), Binary("*", ron, goff))),
        )
        off = Binary("-", Binary("*", goff, vd), i)
        return [
            Flow([(a, 1.0), (c, -1.0)], i, judged=True),
            Flow([(self.branch, 1.0)], Ternary(STATE, on, off)),
        ]

    def event(self) -> Event:
        """Open while the forward voltage exceeds Vfwd, shut when its current reverses;
        the tolerance follows the peak current while open, the node voltages while shut."""
        anode, cathode = self.element.nodes[:2]
        i = I(self.name)
        closing = Unary("-", Binary("-", i, Binary("*", Const(self.goff), Const(self.vfwd))))
        opening = Binary("-", V(anode, cathode), Const(self.vfwd))
        nodes = Call("max", (Call("abs", (V(anode),)), Call("abs", (V(cathode),))))
        return Event(
            switching=Ternary(STATE, closing, opening),
            scale=Ternary(STATE, Call("abs", (i,)), nodes),
            current=STATE,
            peak=STATE,
        )
