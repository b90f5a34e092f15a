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

import numpy as np

from circsim import circuit as C
from circsim.devices.base import Device, NlBranchCurrent, NlValues, SignalMap, TvValues
from circsim.devices.controlled import _control_branch
from circsim.errors import ElaborationError
from circsim.mna import GROUND_INDEX, Stamps, Unknowns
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
# listed are accepted and ignored; tests/api/test_model_params.py holds them to the code).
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


class _SwitchBase(Device):
    def __init__(self, el):
        super().__init__(el)
        self.current_controlled = el.control is not None
        self.p = {k.lower(): v for k, v in (el.model.params if el.model else {}).items()}

    def setup_control(self, ix: Unknowns) -> None:
        if self.current_controlled:
            self.ctrl_cols = [_control_branch(ix, self.element.control, self.name, self.pos)]
            self.ctrl_coef = np.array([1.0])
        else:
            cp, cn = self.idx[2], self.idx[3]
            cols, coef = [], []
            for i, c in ((cp, 1.0), (cn, -1.0)):
                if i != GROUND_INDEX:
                    cols.append(i)
                    coef.append(c)
            self.ctrl_cols, self.ctrl_coef = cols, np.asarray(coef)

    def control(self, x) -> float:
        v = 0.0
        for i, c in zip(self.ctrl_cols, self.ctrl_coef, strict=True):
            v += c * x[i]
        return float(v)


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
    time_varying = True
    has_events = True
    emitter = "_sw"

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        self.setup_control(ix)
        p = self.p
        cc = self.current_controlled
        self.vt = p.get("it" if cc else "vt", 0.0)
        self.vh = abs(p.get("ih" if cc else "vh", 0.0))
        ron, roff = p.get("ron", 1.0), p.get("roff", 1e12)
        if ron <= 0 or roff <= 0:
            raise ElaborationError(f"switch {self.name}: RON and ROFF must be positive", self.pos)
        self.gon, self.goff = 1.0 / ron, 1.0 / roff
        self.on = bool(self.element.initial_on)
        a, b = self.idx[0], self.idx[1]
        self.slots = [st.tv_g_slot(r, c) for r in (a, b) for c in (a, b)]

    def update(self, t: float, tv: TvValues) -> None:
        g = self.gon if self.on else self.goff
        tv.g[self.slots] = (g, -g, -g, g)

    def switching(self, x: np.ndarray) -> float:
        c = self.control(x)
        return (self.vt - self.vh) - c if self.on else c - (self.vt + self.vh)

    def tolerance(self, x, reltol, vntol, abstol) -> float:
        return reltol * 1e-3 * max(abs(self.vt), abs(self.control(x))) + (
            abstol if self.current_controlled else vntol
        )

    def flip(self) -> None:
        self.on = not self.on


class SmoothSwitch(_SwitchBase):
    """PSPICE's smooth switch: a second device of the S/W kind (see make_switch)."""

    nonlinear = True
    emitter = "_vswitch"

    def setup(self, st: Stamps, ix: Unknowns, smap: SignalMap | None = None) -> None:
        self.setup_control(ix)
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
        a, b = self.idx[0], self.idx[1]
        self.cols = [c for c in (a, b) if c != GROUND_INDEX]
        self.n_ab = len(self.cols)
        for c in self.ctrl_cols:
            if c not in self.cols:
                self.cols.append(c)
        self.ctrl_pos = [self.cols.index(c) for c in self.ctrl_cols]
        self.cur = NlBranchCurrent(st, [(a, 1.0), (b, -1.0)], self.cols)

    def resistance(self, xc: float) -> tuple[float, float]:
        """R and dR/dx at control value xc."""
        on, off = self.xon, self.xoff
        lm = math.log(math.sqrt(self.ron * self.roff))
        lr = math.log(self.ron / self.roff)
        xm, xd = (on + off) / 2, on - off
        u = (xc - xm) / xd
        if u >= 0.5:
            return self.ron, 0.0
        if u <= -0.5:
            return self.roff, 0.0
        r = math.exp(lm + 1.5 * lr * u - 2 * lr * u**3)
        return r, r * (1.5 * lr - 6 * lr * u * u) / xd

    def load(self, x: np.ndarray, t: float, nl: NlValues) -> None:
        a, b = self.idx[0], self.idx[1]
        v = (x[a] if a >= 0 else 0.0) - (x[b] if b >= 0 else 0.0)
        r, dr = self.resistance(self.control(x))
        i = v / r
        di = [0.0] * len(self.cols)
        k = 0
        for node, sign in ((a, 1.0), (b, -1.0)):
            if node != GROUND_INDEX:
                di[self.cols.index(node)] += sign / r
                k += 1
        didr = -v / (r * r)
        for j, coef in zip(self.ctrl_pos, self.ctrl_coef, strict=True):
            di[j] += didr * dr * coef
        self.cur.write(nl, x, i, di)
