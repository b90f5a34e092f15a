"""The table of good netlists: every dialect quirk, with concrete elaborated values.

Each case is a file under tests/netlists/data/ (PSPICE Capture style, ngspice style, ABM,
charge-form capacitors, subcircuits with PARAMS:, a closed-loop heart model ...) and a
check function asserting what elaboration must produce. The numbers asserted are worked
out by hand from the netlist text, not read back from circsim.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from circsim.circuit import (
    CCCS,
    CCVS,
    VCCS,
    VCVS,
    BehavioralSource,
    Capacitor,
    Coupling,
    CurrentSource,
    Diode,
    Inductor,
    Resistor,
    Switch,
    Tran,
    VoltageSource,
)
from circsim.elaborate import load
from circsim.expr import Const, compile_expr, signals_of

DATA = Path(__file__).parent / "data"


def _eval(expr, signals: dict[str, float] | None = None, time: float = 0.0) -> float:
    """Value of an elaborated expression, compiled as the engine compiles it; `signals`
    maps 'v(a)', 'v(a,b)', 'i(v1)' to values."""
    signals = signals or {}
    sigs = signals_of(expr)
    compiled = compile_expr(expr, sigs)
    return compiled.value(time, [signals[str(s)] for s in sigs])


def check_capture_rc(c):
    assert c.title.startswith("** Profile:")
    r1 = c.element("r_r1")
    assert isinstance(r1, Resistor) and r1.value == 1000.0 and r1.nodes == ("n00123", "out")
    assert (r1.tc1, r1.tc2) == (0.0, 0.0)
    c1 = c.element("c_c1")
    assert isinstance(c1, Capacitor) and c1.value == 1e-6 and c1.ic == 0.0
    v1 = c.element("v_v1")
    assert v1.waveform.kind == "pulse" and v1.waveform.args == (0, 5, 0, 1e-9, 1e-9, 1e-3, 2e-3)
    buf = c.element("x_u1.e_e1")
    assert isinstance(buf, VCVS) and buf.gain == 2.0
    assert buf.nodes == ("x_u1.buf", "0", "out", "0")
    assert c.element("x_u1.r_rb").value == 1e6
    abm = c.element("e_abm1")
    assert isinstance(abm, BehavioralSource) and abm.kind == "v"
    assert _eval(abm.expr, {"v(out)": 3.0}) == 1.5
    tran = c.tran
    assert (tran.tstep, tran.tstop, tran.tstart, tran.tmax) == (0.0, 0.01, 0.0, 1e-5)
    assert c.options == {"advconv": True, "reltol": 1e-4, "abstol": 1e-9, "itl4": 40.0}
    assert c.outputs is None  # V(alias(*)) = everything
    assert any("nom.lib" in w.message for w in c.warnings)
    # positions point into the included file
    assert r1.pos.file.endswith("capture_rc-SCHEMATIC1.net") and r1.pos.line == 2


def check_rlc_ngspice(c):
    vin = c.element("vin")
    assert vin.dc == 0.0 and vin.dc_given and vin.ac == (1.0, 0.0)
    assert vin.waveform.kind == "sin" and vin.waveform.args == (0, 1, 1000, 0, 0, 90)
    assert c.element("r1").value == 10.0
    l1 = c.element("l1")
    assert isinstance(l1, Inductor) and l1.value == 0.01 and l1.ic == 1e-3
    assert c.element("c1").ic == 0.5
    assert c.element("rload").value == 10000.0  # .param rl = 2 * 5k, defined after use
    assert c.ic == {"b": 0.5}
    assert c.options == {"reltol": 1e-4, "method": "gear", "maxord": 2.0, "gmin": 1e-13}
    assert c.outputs == ["V(b)", "I(l1)", "V(a,b)", "V(in)"]
    tran = c.tran
    assert (tran.tstep, tran.tstop, tran.tmax, tran.uic) == (1e-6, 5e-3, 1e-6, True)
    assert any(".control" in w.message for w in c.warnings)


def check_rectifier(c):
    diodes = [e for e in c.elements if isinstance(e, Diode)]
    assert [d.nodes for d in diodes] == [
        ("ac1", "out"),
        ("ac2", "out"),
        ("0", "ac1"),
        ("0", "ac2"),
    ]
    m = diodes[0].model
    assert m.name == "d1n4148" and m.kind == "d"
    assert m.params["is"] == pytest.approx(2.52e-9) and m.params["rs"] == 0.568
    assert m.params["iave"] == pytest.approx(0.2) and m.params["vpk"] == 75.0
    assert all(d.model is m for d in diodes)  # one resolved model shared
    assert c.element("cf").value == pytest.approx(1e-4)  # 100uF
    assert c.element("rg").value == 1e6  # 1MEG
    assert c.element("v1").waveform.args == (0, 10, 50)


def check_abm(c):
    s = c.element("e_sine")
    assert _eval(s.expr, time=0.125) == pytest.approx(5 * math.sin(2 * math.pi * 2 * 0.125))
    t = c.element("e_tab")
    assert t.expr.func == "table"
    assert [a.value for a in t.expr.args[1:]] == [-5, -1, 0, 0, 5, 1]
    assert _eval(t.expr, {"v(s)": 2.5}) == pytest.approx(0.5)
    assert _eval(t.expr, {"v(s)": 9}) == pytest.approx(1.0)  # clamped
    g = c.element("g_clip")
    assert isinstance(g, BehavioralSource) and g.kind == "i" and g.nodes == ("0", "c")
    assert _eval(g.expr, {"v(s)": 10.0}) == pytest.approx(1e-3)  # LIMIT clamps at 1
    assert _eval(g.expr, {"v(s)": 2.5}) == pytest.approx(0.5e-3)
    sat = c.element("e_sat")
    assert isinstance(sat.expr, Const | type(sat.expr))
    assert _eval(sat.expr, {"v(in)": 1.0}) == 3.0
    assert _eval(sat.expr, {"v(in)": -1.0}) == -2.0
    p = c.element("e_pwr")
    assert _eval(p.expr, {"v(in)": 3.0}) == pytest.approx(10.0)  # PWR(3,2) + LOG(e)
    assert c.outputs == ["V(s)", "V(t)", "V(c)"]


def check_charge_cap(c):
    q = c.element("c_q")
    assert q.value is None
    assert _eval(q.charge, {"v(b)": 2.0}, time=0.25) == pytest.approx(1e-6 * 1.5 * 2.0)
    ng = c.element("c_ng")
    assert q.charge is not None and ng.charge is None
    assert _eval(ng.value, time=0.25) == pytest.approx(1.5e-6)
    rv = c.element("r_v")
    assert _eval(rv.value, {"v(b)": 1.0}) == pytest.approx(110.0)
    lv = c.element("l_v")
    assert _eval(lv.value, time=1.0) == pytest.approx(2e-3) and lv.ic == 0.0
    lin = c.element("c_lin")
    assert lin.value == 1e-6 and lin.ic == 1.0


def check_subckt_params(c):
    # X_D1: R1=2k given, R2 = R1*SCALE = 4k, RMID = 3k
    assert c.element("x_d1.r1").value == 2000.0
    assert c.element("x_d1.r2").value == 4000.0
    assert c.element("x_d1.r3").value == 3000.0
    # X_D2 without PARAMS:, R2 given 500, R1 default 1k, RMID = 750
    assert c.element("x_d2.r1").value == 1000.0
    assert c.element("x_d2.r2").value == 500.0
    assert c.element("x_d2.r3").value == 750.0
    assert c.element("x_d1.r1").nodes == ("top", "x_d1.mid")
    assert c.element("x_d1.r3").nodes == ("o1", "0")
    e1 = c.element("x_d1.e1")
    sigs = {str(s) for s in signals_of(e1.expr)}
    assert sigs == {"v(x_d1.mid)", "i(x_d1.vs)"}
    assert e1.nodes == ("x_d1.sense", "0")
    # nested definitions and instances
    assert c.element("xt.x1.r1").value == 7.0
    assert c.element("xt.x2.r1").value == 5.0
    assert c.element("xt.x1.r1").nodes == ("o1", "xt.m")
    assert c.element("xt.x2.r1").nodes == ("xt.m", "o2")
    assert c.element("r9").value == 100.0
    assert len(c.elements) == 16


def check_heart(c):
    tc = 60 / 75
    ts = 0.3 * math.sqrt(tc)
    e = c.element("e_lv")
    # end-diastole (activation 0): P = EMIN*(V - V0); peak (t = TS): EMAX*(V - V0)
    assert _eval(e.expr, {"v(vol)": 120.0}, time=0.0) == pytest.approx(0.06 * 110)
    assert _eval(e.expr, {"v(vol)": 120.0}, time=ts) == pytest.approx(2.5 * 110)
    assert _eval(e.expr, {"v(vol)": 120.0}, time=tc + ts) == pytest.approx(2.5 * 110)
    dmv, dav = c.element("d_mv"), c.element("d_av")
    assert dmv.model.params == {"is": 1e-12, "n": 0.01} and dav.model is dmv.model
    gin = c.element("g_in")
    assert [str(s) for s in signals_of(gin.expr)] == ["i(v_mv)"]
    assert c.element("c_vol").ic == 120.0 and c.element("c_a").value == 1.33
    assert c.element("r_s").nodes == ("art", "la")
    assert c.tran.uic and c.tran.tstop == 4.8
    assert c.annotations == [("role", "lv_pressure V(lv)"), ("role", "aortic_flow I(V_AV)")]
    assert c.params["tc"] == pytest.approx(tc)
    assert len(c.outputs) == 6


def check_sources(c):
    assert c.element("v_dc").dc == 5.0
    assert c.element("v_acd").ac == (2.0, 45.0) and c.element("v_acd").dc == 1.0
    assert c.element("v_pulse").waveform.args == (0, 1, 1e-3, 1e-6, 1e-6, 2e-3, 5e-3)
    assert c.element("v_sin").waveform.args == (0.5, 2, 1000, 1e-3, 10, 90)
    assert c.element("v_exp").waveform.kind == "exp"
    assert c.element("v_sffm").waveform.args == (0, 1, 1000, 5, 100)
    w = c.element("v_pwl").waveform
    assert w.points == ((0, 0), (1e-3, 1), (2e-3, 0))
    assert (w.repeat, w.repeat_from, w.delay) == (-1, 1e-3, 5e-4)
    assert c.element("v_pwlp").waveform.points == ((0, 0), (1e-3, 1), (2e-3, 0))
    rep = c.element("v_rep").waveform
    assert rep.repeat is None and len(rep.points) == 7 and rep.points[-1] == (6e-3, 0)
    forever = c.element("v_forever").waveform
    assert forever.points == ((0, 5), (5e-4, 0), (1e-3, 5)) and forever.repeat == -1
    assert c.element("v_file").waveform.points == ((0, 0), (1e-3, 1), (2e-3, 0.5))
    ifile = c.element("i_file")
    assert isinstance(ifile, CurrentSource)
    assert ifile.waveform.points == ((0, 0), (2e-3, 10), (4e-3, 5))
    assert c.element("i_dc").dc == 1e-3 and c.element("i_dc").nodes == ("0", "m")


def check_controlled(c):
    e1 = c.element("e1")
    assert isinstance(e1, VCVS) and e1.gain == 3.0 and e1.nodes == ("e", "0", "in", "0")
    e2 = c.element("e2")
    assert isinstance(e2, VCVS) and e2.nodes == ("e2", "0", "in", "0") and e2.gain == 0.5
    g1 = c.element("g1")
    assert isinstance(g1, VCCS) and g1.gain == 2e-3
    f1 = c.element("f1")
    assert isinstance(f1, CCCS) and f1.control == "vsense" and f1.gain == 10.0
    h1 = c.element("h1")
    assert isinstance(h1, CCVS) and h1.control == "vsense" and h1.gain == 100.0
    ep = c.element("epoly")  # 1 + 0.5*v(in) + 0.25*v(e)
    assert _eval(ep.expr, {"v(in)": 2.0, "v(e)": 4.0}) == pytest.approx(3.0)
    fp = c.element("fpoly")  # POLY(1) with c0=0, c1=2
    assert fp.kind == "i" and _eval(fp.expr, {"i(vsense)": 0.5}) == pytest.approx(1.0)
    hp = c.element("hpoly")  # one coefficient: the linear gain
    assert hp.kind == "v" and _eval(hp.expr, {"i(vsense)": 0.5}) == pytest.approx(2.5)
    k = c.element("k12")
    assert isinstance(k, Coupling) and k.inductors == ("l1", "l2") and k.k == 0.98
    s1 = c.element("s1")
    assert isinstance(s1, Switch) and s1.nodes == ("in", "sw", "e", "0")
    assert s1.model.kind == "vswitch" and s1.model.params["roff"] == 1e6
    assert s1.initial_on is False
    w1 = c.element("w1")
    assert w1.control == "vsense" and w1.model.kind == "csw" and w1.nodes == ("in", "w")
    assert w1.model.params["it"] == 1e-3


def check_ngspice_b(c):
    b1 = c.element("b1")
    assert b1.kind == "v"
    assert _eval(b1.expr, {"v(in)": 1.0}) == 1.0
    assert _eval(b1.expr, {"v(in)": 0.1}) == 0.0
    b2 = c.element("b2")
    assert b2.kind == "i" and _eval(b2.expr, {"v(in)": 0.0}) == pytest.approx(1.0)
    b3 = c.element("b3")
    assert _eval(b3.expr, {"v(in)": 1.0}) == 3.0


def check_lib_sections(c):
    d1, d2 = c.element("d1"), c.element("d2")
    assert d1.model.name == "dfast" and d1.model.params["tt"] == 1e-9
    assert d2.model.params == {"is": 1e-12, "n": 2.0} and d2.area == 2.0 and d2.off
    assert c.element("r1").value == 10.0 + 50.0  # rslow = rbase*10 from the nested include
    assert d2.model.pos.file.endswith("models.lib")
    steps = {(s.name, s.values) for s in c.steps}
    assert ("rbase", (1.0, 2.0, 3.0)) in steps
    assert ("rfast", (1.0, 2.0, 5.0)) in steps
    assert ("rbase", (1.0, 2.0, 4.0)) in steps
    dec = next(s for s in c.steps if s.name == "rslow")
    assert dec.values == pytest.approx((1, 10**0.5, 10, 10**1.5, 100))
    v1step = next(s for s in c.steps if s.name == "v1")
    assert v1step.device and v1step.values == (0, 0.5, 1, 1.5, 2)  # V1's DC value stepped
    assert "v1" not in c.params  # its hidden parameter is not one of the deck's
    dc = c.analyses[0]
    assert dc.sweeps == [("v1", (0, 0.25, 0.5, 0.75, 1.0))]
    assert c.temp == 37.0
    assert c.options["method"] == "trapezoidal" and c.options["nopage"] is True
    assert c.options["itl1"] == 100.0 and c.options["chgtol"] == 1e-14
    assert c.nodeset == {"b": 0.6}


def check_ng_subckt(c):
    assert c.element("xc.x1.rin").value == 75.0  # rs={r}, r=75 from the instance
    assert c.element("xc.x2.rin").value == 150.0  # rs={2*r}
    e1, e2 = c.element("xc.x1.e1"), c.element("xc.x2.e1")
    assert (e1.gain, e2.gain) == (2.0, 3.0)
    assert e1.nodes == ("xc.m", "0", "xc.x1.mid", "0")
    assert c.element("xc.x2.rpull").nodes == ("xc.x2.mid", "vcc")  # .global vcc
    assert c.element("xc.x2.rpull").value == 1000.0


def check_ng_controlled(c):
    s1 = c.element("s1")
    assert s1.model.kind == "sw" and s1.model.params == {
        "vt": 1.0,
        "vh": 0.2,
        "ron": 1.0,
        "roff": 1e6,
    }
    assert c.element("w1").model.params["ih"] == pytest.approx(0.2e-3)
    assert c.element("k12").inductors == ("l1", "l2")


GOOD_FILES = [
    ("ng_subckt.cir", check_ng_subckt),
    ("ng_controlled.cir", check_ng_controlled),
    ("capture_rc.cir", check_capture_rc),
    ("rlc_ngspice.cir", check_rlc_ngspice),
    ("rectifier.cir", check_rectifier),
    ("abm.cir", check_abm),
    ("charge_cap.cir", check_charge_cap),
    ("subckt_params.cir", check_subckt_params),
    ("heart.cir", check_heart),
    ("sources.cir", check_sources),
    ("controlled.cir", check_controlled),
    ("ngspice_b.cir", check_ngspice_b),
    ("lib_sections.cir", check_lib_sections),
]


@pytest.mark.parametrize("name, check", GOOD_FILES, ids=[n for n, _ in GOOD_FILES])
def test_good_file(name, check):
    check(load(DATA / name))


# Small inline quirks: (netlist text, check)
QUIRKS = [
    # ground spellings, .END text ignored, Capture letter from the first character
    (
        "t\nR_R1 a GND 1k\nR2 a gnd 2\nC_C1 a 0 1u\n.end\nthis is ignored {(\n",
        lambda c: [e.nodes[1] for e in c.elements] == ["0", "0", "0"],
    ),
    # suffixes: M milli, MEG mega, 1F femto, MIL, ignored trailing letters
    (
        "t\nR1 a 0 1M\nR2 a 0 1MEG\nC1 a 0 1F\nR3 a 0 25MIL\nR4 a 0 2.2kOhm\n",
        lambda c: (
            [e.value for e in c.elements] == pytest.approx([1e-3, 1e6, 1e-15, 25 * 25.4e-6, 2200])
        ),
    ),
    # params order-independent and case-insensitive, bare param names as values (ngspice)
    (
        "t\n.PARAM A={B*2}\n.param b=3\nR1 x 0 a\nR2 x 0 {A+B}\n",
        lambda c: [e.value for e in c.elements] == [6.0, 9.0],
    ),
    # R= keyword form, TC1/TC2, .TRAN with tstep 0 and SKIPBP
    (
        "t\nR1 a 0 R={1k*2} tc1=0.01 tc2=0.001\n.tran 0 1 skipbp\n",
        lambda c: (
            (c.elements[0].value, c.elements[0].tc1, c.elements[0].tc2, c.tran.skipbp)
            == (2000.0, 0.01, 0.001, True)
        ),
    ),
    # .IC without '=' and PSPICE .PRINT TRAN
    (
        "t\nR1 a 0 1\nC1 a 0 1\n.ic V(a) 2\n.print tran v(a) i(C1)\n.tran 1m 1\n",
        lambda c: c.ic == {"a": 2.0} and c.outputs == ["V(a)", "I(c1)"],
    ),
    # .PROBE alone = all signals
    ("t\nR1 a 0 1\n.probe\n.probe V(a)\n", lambda c: c.outputs is None),
    # E VALUE of a constant, B with a braced expression, tran outputs default None
    (
        "t\nE1 a 0 VALUE={2*3}\nR1 a 0 1\n",
        lambda c: c.elements[0].expr == Const(6.0) and c.outputs is None,
    ),
    # Mixed-case directives and names
    (
        "t\n.Param Rx=5\nr_A1 N1 0 {rX}\n.TrAn 1m 10m\n",
        lambda c: c.elements[0].name == "r_a1" and c.elements[0].nodes == ("n1", "0"),
    ),
    # .TRAN/OP (PSPICE) and .OPTIONS flags
    (
        "t\nR1 a 0 1\n.tran/op 1m 10m\n.options noecho nomod\n",
        lambda c: isinstance(c.analyses[0], Tran) and c.options == {"noecho": True, "nomod": True},
    ),
    # .FUNC with '=' and unbraced body, .STEP name shorthand
    (
        "t\n.param k=2\n.func dbl(x) = {x*k}\nR1 a 0 {dbl(3)}\n.step k 1 3 1\n",
        lambda c: c.elements[0].value == 6.0 and c.steps[0].values == (1, 2, 3),
    ),
    # continuation lines with comments between them and a `+` glued to the value
    (
        "t\nV1 a 0 PWL(0 0\n* comment inside\n+1 1\n+ 2 0)\nR1 a 0 1\n",
        lambda c: c.elements[0].waveform.points == ((0, 0), (1, 1), (2, 0)),
    ),
    # .GLOBAL nodes are not prefixed inside subcircuits
    (
        "t\n.global vdd\n.subckt s a\nR1 a vdd 1\n.ends\nX1 n s\nV1 vdd 0 5\n",
        lambda c: c.element("x1.r1").nodes == ("n", "vdd"),
    ),
    # .IC of a node that does not exist: a warning with its position, and dropped
    (
        "t\nR1 a 0 1\n.ic V(zz)=1 V(a)=2\n",
        lambda c: c.ic == {"a": 2.0} and (c.warnings[0].pos.line, c.warnings[0].pos.col) == (3, 5),
    ),
    # ngspice .param functions
    (
        "t\n.param k=3 sq(x)={x*x*k} w=2\nR1 a 0 {sq(w)}\n",
        lambda c: c.elements[0].value == 12.0 and c.params == {"k": 3.0, "w": 2.0},
    ),
    # ngspice .title replaces the title line
    ("first line\nR1 a 0 1\n.title The real title\n", lambda c: c.title == "The real title"),
    # ngspice SINE spelling, with and without parentheses; PULSE with unit letters
    (
        "t\nV1 a 0 SINE(0 5 50 0 0 90)\nV2 b 0 SINE 0 5 50\nV3 c 0 PULSE 0V 6V 3.68us 41ns\n",
        lambda c: (
            [e.waveform.kind for e in c.elements] == ["sin"] * 2 + ["pulse"]
            and c.elements[1].waveform.args == (0, 5, 50)
            and c.elements[2].waveform.args == pytest.approx((0, 6, 3.68e-6, 41e-9))
        ),
    ),
    # M= multiplier: R/M, C*M, L/M, diode area*M
    (
        "t\nR1 a 0 1k m=4\nC1 a 0 1u M=2\nL1 a 0 1m m=2\nD1 a 0 dd m=3\n.model dd D\n",
        lambda c: (
            [c.elements[0].value, c.elements[1].value, c.elements[2].value]
            == pytest.approx([250.0, 2e-6, 0.5e-3])
            and c.elements[3].area == 3.0
        ),
    ),
    # TABLE pairs grouped any way
    (
        "t\nV1 a 0 1\nE1 b 0 TABLE {V(a)} ((0 1)) ((1m,2) (2m,3))\n",
        lambda c: [x.value for x in c.element("e1").expr.args[1:]] == [0, 1, 1e-3, 2, 2e-3, 3],
    ),
    # Unsimulated directives are accepted with a warning naming them
    (
        "t\nR1 a 0 1\n.WATCH DC V(a)\n.MC 10 TRAN V(a) YMAX\n"
        ".WCASE TRAN V(a) YMAX\n.TEXT foo\n.NOISE V(a) V1\n.TF V(a) V1\n.SENS V(a)\n",
        lambda c: (
            len(c.warnings) == 7
            and {"transfer-function analysis (.TF)", "noise analysis (.NOISE)"}
            <= {w.message.split(" is not")[0] for w in c.warnings}
        ),
    ),
]


@pytest.mark.parametrize("text, check", QUIRKS)
def test_quirk(text, check):
    c = load(text)
    assert check(c), c


def test_overrides_replace_global_params():
    c = load(DATA / "heart.cir", overrides={"EMAX": 1.0, "hr": 60})
    assert c.params["emax"] == 1.0 and c.params["tc"] == pytest.approx(1.0)


def test_every_element_kind_is_covered():
    kinds = set()
    for name, _ in GOOD_FILES:
        kinds |= {type(e) for e in load(DATA / name).elements}
    assert {
        Resistor,
        Capacitor,
        Inductor,
        Coupling,
        VoltageSource,
        CurrentSource,
        Diode,
        VCVS,
        VCCS,
        CCCS,
        CCVS,
        BehavioralSource,
        Switch,
    } <= kinds


def _renamed_back(c, back: dict[str, str]):
    """The reloaded circuit with printer names (`r.x1.r2`) mapped back to `x1.r2`."""
    import dataclasses

    from circsim.expr import rename_signals

    def name(n):
        return back.get(n, n)

    def val(v):
        if v is None or isinstance(v, float):
            return v
        return rename_signals(v, lambda n: n, name)

    els = []
    for el in c.elements:
        changes = {"name": name(el.name), "pos": None}
        for f in ("value", "charge", "expr"):
            if hasattr(el, f):
                changes[f] = val(getattr(el, f))
        if getattr(el, "control", None):
            changes["control"] = name(el.control)
        if hasattr(el, "inductors"):
            changes["inductors"] = tuple(name(n) for n in el.inductors)
        if getattr(el, "model", None) is not None:
            changes["model"] = dataclasses.replace(el.model, pos=None)
        els.append(dataclasses.replace(el, **changes))
    outs = (
        None
        if c.outputs is None
        else [f"I({name(o[2:-1])})" if o.startswith("I(") else o for o in c.outputs]
    )
    return els, outs


@pytest.mark.parametrize("name", [n for n, _ in GOOD_FILES])
def test_good_files_print_and_read_back(name):
    import dataclasses

    from circsim.netlist.printer import circuit_to_netlist, printed_name

    c = load(DATA / name)
    text = circuit_to_netlist(c)
    back_c = load(text)
    back = {printed_name(el): el.name for el in c.elements}
    els, outs = _renamed_back(back_c, back)
    want = []
    for el in c.elements:
        changes = {"pos": None}
        if getattr(el, "model", None) is not None:
            changes["model"] = dataclasses.replace(el.model, pos=None)
        want.append(dataclasses.replace(el, **changes))
    assert els == want
    assert outs == c.outputs
    assert back_c.params == c.params and back_c.options == c.options
    assert back_c.ic == c.ic and back_c.nodeset == c.nodeset and back_c.temp == c.temp
    assert [dataclasses.replace(a, pos=None) for a in back_c.analyses] == [
        dataclasses.replace(a, pos=None) for a in c.analyses
    ]
    assert back_c.annotations == c.annotations and back_c.title == c.title
    assert [dataclasses.replace(s, pos=None) for s in back_c.steps] == [
        dataclasses.replace(s, pos=None) for s in c.steps
    ]


def test_windows_include_paths(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "Part.NET").write_text("* part\nR1 a 0 1\n")
    (tmp_path / "top.cir").write_text('top\n.INC "sub\\PART.net"\n')
    c = load(tmp_path / "top.cir")
    assert c.element("r1").pos.file == str(tmp_path / "sub" / "Part.NET")
