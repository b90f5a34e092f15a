"""The element signature table: which fields each element letter takes.

ONE table, keyed by the element letter, says for every element: its node count, the
positional values and `KEY=value` parameters it accepts (with unit, default and a one-line
doc), its flags (`OFF`, `UIC` ...) and the card forms. Elaboration uses it to split a card
into nodes, positional values, keywords and flags and to reject unknown keywords; the device
reference in the docs is generated from it (`reference_markdown`), and from `MODEL_PARAMS`,
the `.MODEL` parameters of each model type. The grammar knows none of this. This module is
data plus that one splitting helper: it must not build elements.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Param:
    """One value an element takes: positional (in `Signature.positional` order) or `KEY=`."""

    name: str
    unit: str
    default: Any
    doc: str


@dataclass(frozen=True)
class Signature:
    letter: str
    kind: str  # the circsim.circuit class it becomes
    title: str
    nodes: int  # fixed leading nodes (X: 0, variable; K: 0, takes inductor names)
    forms: tuple[str, ...]
    positional: tuple[Param, ...] = ()
    keywords: tuple[Param, ...] = ()
    flags: tuple[str, ...] = ()
    doc: str = ""
    extra: dict[str, str] = field(default_factory=dict)

    def keyword(self, name: str) -> Param | None:
        for p in self.keywords:
            if p.name == name:
                return p
        return None


_TC = (
    Param("tc1", "1/°C", 0.0, "first-order temperature coefficient"),
    Param("tc2", "1/°C²", 0.0, "second-order temperature coefficient"),
    Param("tc", "1/°C", 0.0, "TC=tc1[,tc2] (PSPICE/Capture form)"),
)

_M = Param("m", "", 1.0, "parallel multiplier: M elements in parallel")

_WAVEFORMS = (
    "PULSE(v1 v2 td tr tf pw per)",
    "SIN(vo va freq td theta phase)",
    "EXP(v1 v2 td1 tau1 td2 tau2)",
    "SFFM(vo va fc mdi fs)",
    "PWL(t1 v1 t2 v2 ...) [r=t] [td=t]",
    "PWL REPEAT FOR n (t,v)... ENDREPEAT | PWL REPEAT FOREVER (t,v)... ENDREPEAT",
    "PWL FILE name | PWL file=name",
)

SIGNATURES: dict[str, Signature] = {
    s.letter: s
    for s in (
        Signature(
            "r",
            "Resistor",
            "resistor",
            2,
            ("R n+ n- value [TC=tc1[,tc2]]", "R n+ n- R={expr}", "R n+ n- {expr of time/V()/I()}"),
            positional=(Param("value", "Ω", None, "resistance, or an expression (behavioural)"),),
            keywords=(Param("r", "Ω", None, "resistance (keyword form)"), _M, *_TC),
            doc="Linear resistor; an expression of time or signals makes it behavioural.",
        ),
        Signature(
            "c",
            "Capacitor",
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
        ),
        Signature(
            "l",
            "Inductor",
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
        ),
        Signature(
            "k",
            "Coupling",
            "coupled inductors",
            0,
            ("K L1 L2 [L3 ...] k",),
            positional=(Param("k", "", None, "coupling coefficient, 0 < k <= 1"),),
            doc="Mutual coupling between two or more inductors.",
        ),
        Signature(
            "v",
            "VoltageSource",
            "independent voltage source",
            2,
            ("V n+ n- [DC] v [AC mag [phase]] [waveform]", *_WAVEFORMS),
            positional=(Param("dc", "V", 0.0, "DC value"),),
            keywords=(Param("dc", "V", 0.0, "DC value (keyword form)"),),
            doc="Independent voltage source.",
        ),
        Signature(
            "i",
            "CurrentSource",
            "independent current source",
            2,
            ("I n+ n- [DC] i [AC mag [phase]] [waveform]", *_WAVEFORMS),
            positional=(Param("dc", "A", 0.0, "DC value"),),
            keywords=(Param("dc", "A", 0.0, "DC value (keyword form)"),),
            doc="Independent current source; current flows from n+ through it to n-.",
        ),
        Signature(
            "d",
            "Diode",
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
        ),
        Signature(
            "e",
            "VCVS",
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
        ),
        Signature(
            "g",
            "VCCS",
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
        ),
        Signature(
            "f",
            "CCCS",
            "current-controlled current source",
            2,
            ("F n+ n- vname gain", "F n+ n- POLY(n) v1 ... vn c0 c1 ..."),
            positional=(Param("gain", "A/A", None, "current gain"),),
            doc="Current gain·I(vname) from n+ through the element to n-.",
        ),
        Signature(
            "h",
            "CCVS",
            "current-controlled voltage source",
            2,
            ("H n+ n- vname r", "H n+ n- POLY(n) v1 ... vn c0 c1 ..."),
            positional=(Param("gain", "Ω", None, "transresistance"),),
            doc="v(n+,n-) = r·I(vname).",
        ),
        Signature(
            "b",
            "BehavioralSource",
            "behavioural source (ngspice)",
            2,
            ("B n+ n- V={expr}", "B n+ n- I={expr}"),
            keywords=(
                Param("v", "V", None, "voltage expression"),
                Param("i", "A", None, "current expression"),
            ),
            doc="ngspice B source; in PSPICE B is a GaAsFET (not supported).",
        ),
        Signature(
            "s",
            "Switch",
            "voltage-controlled switch",
            4,
            ("S n+ n- nc+ nc- model [ON|OFF]",),
            flags=("on", "off"),
            doc="Switch with a .MODEL of type SW or VSWITCH.",
        ),
        Signature(
            "w",
            "Switch",
            "current-controlled switch",
            2,
            ("W n+ n- vname model [ON|OFF]",),
            flags=("on", "off"),
            doc="Switch with a .MODEL of type CSW or ISWITCH, controlled by I(vname).",
        ),
        Signature(
            "x",
            "(flattened)",
            "subcircuit instance",
            0,
            ("X n1 n2 ... subname [PARAMS:] [p=v ...]",),
            doc="Instance of a .SUBCKT; flattened with hierarchical names x1.r2.",
        ),
    )
}

# Letters SPICE knows but circsim does not simulate: a plain "not supported yet".
UNSUPPORTED: dict[str, str] = {
    "q": "bipolar transistors (Q)",
    "m": "MOSFETs (M)",
    "j": "JFETs (J)",
    "z": "MESFETs (Z)",
    "t": "transmission lines (T)",
    "o": "lossy transmission lines (O)",
    "u": "uniform RC lines / digital primitives (U)",
    "a": "XSPICE code models (A)",
    "n": "digital input/output models (N)",
    "p": "coupled multiconductor lines (P)",
    "y": "ngspice Y elements",
}

# Model types per element letter.
MODEL_KINDS: dict[str, tuple[str, ...]] = {
    "d": ("d",),
    "s": ("sw", "vswitch"),
    "w": ("csw", "iswitch"),
}

_INF = float("inf")
_SW_ON_OFF = (
    Param("ron", "Ω", 1.0, "on resistance"),
    Param("roff", "Ω", 1e12, "off resistance (ngspice: 1/GMIN)"),
)
_SMOOTH_ON_OFF = (
    Param("ron", "Ω", 1.0, "resistance at and beyond the on control"),
    Param("roff", "Ω", 1e6, "resistance at and beyond the off control"),
)

# `.MODEL` parameters per model type (the keys are the types of `MODEL_KINDS`): name, unit,
# default and meaning, as circsim/devices/diode.py and switch.py read them. Parameter names
# not listed are accepted and ignored. tests/api/test_model_params.py checks the defaults
# against the devices built from empty models, so this table cannot drift from the code.
MODEL_PARAMS: dict[str, tuple[Param, ...]] = {
    "d": (
        Param("is", "A", 1e-14, "saturation current; times the area"),
        Param("n", "", 1.0, "emission coefficient"),
        Param("rs", "Ω", 0.0, "series resistance; divided by the area; > 0 adds a node"),
        Param("bv", "V", _INF, "reverse breakdown voltage"),
        Param("ibv", "A", 1e-3, "reverse current at −BV; times the area"),
        Param("cjo", "F", 0.0, "zero-bias junction capacitance (also CJ0); times the area"),
        Param("vj", "V", 1.0, "junction potential"),
        Param("m", "", 0.5, "grading coefficient"),
        Param("fc", "", 0.5, "depletion capacitance linear beyond FC·VJ"),
        Param("tt", "s", 0.0, "transit time (diffusion charge TT·id)"),
        Param("ron", "Ω", 0.0, "ideal valve: on resistance (0: the zero-loss limit)"),
        Param("roff", "Ω", _INF, "ideal valve: off resistance (∞ or ≤ 0: open)"),
        Param("vfwd", "V", 0.0, "ideal valve: forward voltage at which it opens"),
        Param(
            "ideal",
            "",
            None,
            "given with any value, or any of RON, ROFF, VFWD given: the ideal valve "
            "(not scaled by the area), else the Shockley junction",
        ),
    ),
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


def reference_markdown() -> str:
    """The element reference for the docs, generated from the table."""
    out = ["# Element reference", ""]
    for sig in SIGNATURES.values():
        out.append(f"## {sig.letter.upper()}: {sig.title}")
        out.append("")
        out.append(sig.doc)
        out.append("")
        for form in sig.forms:
            out.append(f"    {form}")
        out.append("")
        params = [*sig.positional, *sig.keywords]
        if params:
            out.append("| name | unit | default | meaning |")
            out.append("|---|---|---|---|")
            for p in params:
                out.append(f"| {p.name} | {p.unit} | {p.default} | {p.doc} |")
            out.append("")
    return "\n".join(out)
