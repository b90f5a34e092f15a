"""Dialect forms of other simulators that the front end reads (issue 13): LTspice's
one-argument `.tran` and its L/C parasitics, ngspice's `.if` blocks, `.save` forms,
parenthesised node pairs, `.ic` forms, resistor models and unknown options. Simulation
differences are checked against ngspice in tests/ngspice; here, what elaboration makes."""

from __future__ import annotations

import numpy as np
import pytest

from circsim.api import simulate
from circsim.circuit import Capacitor, Inductor, Resistor, Tran
from circsim.elaborate import load
from circsim.errors import NetlistError, NetlistSyntaxError

RC = "rc\nV1 in 0 PULSE(0 1 0 1m 1m 5m 10m)\nR1 in out 1k\nC1 out 0 1u\n"


@pytest.mark.parametrize(
    ("card", "expect"),
    [
        (".tran 20m", (0.0, 20e-3, 0.0, None)),  # LTspice: Tstop alone
        (".tran 0 20m", (0.0, 20e-3, 0.0, None)),
        (".tran 0 20m 5m", (0.0, 20e-3, 5e-3, None)),
        (".tran 0 20m 0 0.1m", (0.0, 20e-3, 0.0, 1e-4)),
        (".tran 20m UIC", (0.0, 20e-3, 0.0, None)),
    ],
)
def test_tran_forms(card, expect) -> None:
    (tran,) = load(RC + card + "\n").analyses
    assert isinstance(tran, Tran)
    assert (tran.tstep, tran.tstop, tran.tstart, tran.tmax) == expect


def test_one_argument_tran_runs_as_tran_0_tstop() -> None:
    a = simulate(RC + ".tran 20m\n")
    b = simulate(RC + ".tran 0 20m\n")
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a["V(out)"], b["V(out)"])
    assert a.time[-1] == pytest.approx(20e-3)


def test_tran_without_numbers_is_an_error() -> None:
    with pytest.raises(NetlistSyntaxError, match=r"\[tstep\] tstop"):
        load(RC + ".tran UIC\n")


def test_parasitics_elaborate_into_elements_and_internal_nodes() -> None:
    c = load(
        "p\nL1 a b 1m Rser=2 Rpar=5k Cpar=10n\nC1 b 0 10u Rser=0.5 Lser=2u\n"
        "L2 a 0 1m Rser=0 Cpar=0\n"
    )
    got = [(type(e).__name__, e.name, e.nodes, e.value) for e in c.elements]
    assert got == [
        ("Inductor", "l1", ("a", "l1#ser"), 1e-3),
        ("Resistor", "l1#rser", ("l1#ser", "b"), 2.0),
        ("Resistor", "l1#rpar", ("a", "b"), 5e3),
        ("Capacitor", "l1#cpar", ("a", "b"), 10e-9),
        ("Capacitor", "c1", ("b", "c1#ser"), 10e-6),
        ("Resistor", "c1#rser", ("c1#ser", "c1#ser2"), 0.5),
        ("Inductor", "c1#lser", ("c1#ser2", "0"), 2e-6),
        ("Inductor", "l2", ("a", "0"), 1e-3),  # zero parasitics add nothing
    ]
    assert [type(e) for e in c.elements[:2]] == [Inductor, Resistor]
    assert isinstance(c.elements[4], Capacitor)


def test_parasitics_inside_a_subcircuit_get_hierarchical_names() -> None:
    c = load("p\n.subckt s a b\nC1 a b 1u Rser=1\n.ends\nX1 n 0 s\nR9 n 0 1\n")
    names = {e.name: e.nodes for e in c.elements}
    assert names["x1.c1"] == ("n", "x1.c1#ser") and names["x1.c1#rser"] == ("x1.c1#ser", "0")
    assert isinstance(c.elements[1], Resistor)


@pytest.mark.parametrize("bad", ["Rser=-1", "Rpar=0", "Cpar=-1p"])
def test_bad_parasitics_are_errors_at_the_value(bad) -> None:
    with pytest.raises(NetlistError) as err:
        load(f"p\nL1 a 0 1m {bad}\n")
    assert err.value.pos.line == 2 and err.value.pos.col == 12 + len(bad.split("=")[0])  # the value


SAVE = """save forms
V1 in 0 SIN(0 1 50)
R1 in a 1k
B1 b 0 I={V(a)*1m}
R2 b 0 {1k*(1 + 0.1*time)}
C1 a 0 1u
L1 a c 1m
K1 L1 L2 0.5
L2 c 0 1m
"""


def test_save_allv_alli_expand_on_the_flat_circuit() -> None:
    c = load(SAVE + ".save allv\n.save alli\n")
    assert c.outputs[:3] == ["V(in)", "V(a)", "V(b)"] and "V(c)" in c.outputs
    currents = [s for s in c.outputs if s.startswith("I(")]
    assert currents == ["I(v1)", "I(r1)", "I(b1)", "I(r2)", "I(c1)", "I(l1)", "I(l2)"]
    # B1 (I=), the behavioural R2 and C1 have no current unknown: a 0 V source carries it
    sensed = sorted(e.name for e in c.elements if e.name.endswith("#i"))
    assert sensed == ["b1#i", "c1#i", "r2#i"]
    assert c.element("b1").nodes == ("b1#i", "0") and c.element("b1#i").nodes == ("b", "b1#i")
    assert "V(b1#i)" not in c.outputs  # allv is the circuit's own nodes


def test_unknown_outputs_warn_and_the_run_goes_on() -> None:
    c = load(SAVE + ".save v(a) v(nosuch) i(nosuch) i(k1) @r1[i]\n.tran 1m 10m\n")
    assert c.outputs == ["V(a)"]
    text = "\n".join(w.message for w in c.warnings)
    assert "V(nosuch): no node named 'nosuch'" in text
    assert "I(nosuch): no element named 'nosuch'" in text
    assert "I(k1): k1 carries no current" in text and "'@r1[i]'" in text
    r = simulate(SAVE + ".save v(a) v(nosuch)\n.tran 1m 10m\n")
    assert list(r.signals) == ["V(a)"]


def test_a_sensed_current_under_step_keeps_its_sense_source() -> None:
    deck = SAVE + ".param rv=1k\n.save i(r2) v(b)\n.tran 1m 10m\n.step param rv list 1k 2k\n"
    r = simulate(deck.replace("{1k*(1 + 0.1*time)}", "{rv*(1 + 0.1*time)}"))
    assert r.stats["variants_rebuilt"] == 2
    for run, rv in zip(r.runs, (1e3, 2e3), strict=True):  # I(r2) = V(b)/R2(t), per variant
        expect = np.asarray(run["V(b)"]) / (rv * (1 + 0.1 * run.time))
        np.testing.assert_allclose(run["I(r2)"], expect, rtol=1e-9, atol=1e-15)


def test_f_h_and_expressions_read_the_current_of_any_element() -> None:
    """F controlled by a B I= source and by a capacitor, an I() of a behavioural R in an
    expression: each gets a sense source, and the values are the closed forms."""
    deck = """controls
V1 in 0 SIN(0 1 50)
B1 a 0 I={2m*V(in)}
R1 a 0 1k
F1 f 0 B1 3
RF f 0 1
C1 in c 1u
RC c 0 10
H1 h 0 C1 100
RH h 0 1
R2 in d {1k*(1 + time)}
RD d 0 1
B2 g 0 V={1000*I(R2)}
RG g 0 1
.tran 0.05m 20m
"""
    r = simulate(deck + ".save v(in) v(f) v(h) v(g) i(c1) i(b1) v(d)\n")
    vin = np.asarray(r["V(in)"])
    np.testing.assert_allclose(r["I(b1)"], 2e-3 * vin, rtol=1e-9, atol=1e-15)
    # F: current 3·I(B1) from f through F1 to ground, so V(f) = -3·I(B1)·1 ohm
    np.testing.assert_allclose(r["V(f)"], -3 * 2e-3 * vin, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(r["V(h)"], 100 * np.asarray(r["I(c1)"]), rtol=1e-9, atol=1e-12)
    i_r2 = (vin - np.asarray(r["V(d)"])) / (1e3 * (1 + r.time))
    np.testing.assert_allclose(r["V(g)"], 1000 * i_r2, rtol=1e-6, atol=1e-9)


def test_parenthesised_node_pairs() -> None:
    c = load("p\nE1 (a 0) (c d) 10\nG1 (b 0) (c d) 1m\nR1 (x y) 1k\nD1 (x 0) dm\n.model dm d\n")
    e1, g1, r1, d1 = c.elements
    assert e1.nodes == ("a", "0", "c", "d") and e1.gain == 10
    assert g1.nodes == ("b", "0", "c", "d") and g1.gain == 1e-3
    assert r1.nodes == ("x", "y") and d1.nodes == ("x", "0")


def test_unknown_options_warn_and_are_ignored_bad_values_are_errors() -> None:
    """An option circsim does not use warns and is ignored, as ngspice does (issue 13); a
    bad value of one it uses is an error naming the card (issue 17: tests/frontend/
    test_input_checks.py has every domain)."""
    deck = RC + ".options foo=3 nopage abstol=1e-10 interp\n.tran 1m 5m\n"
    c = load(deck)
    msgs = {w.message: w.pos for w in c.warnings}
    assert msgs[".OPTIONS FOO=3 is not an option circsim uses; ignored"].col == 14
    assert msgs[".OPTIONS NOPAGE is not an option circsim uses; ignored"].col == 16
    assert len(msgs) == 2  # abstol and interp are used
    assert c.options["abstol"] == 1e-10 and c.options["interp"] is True
    r = simulate(deck)
    assert r.time[-1] == pytest.approx(5e-3)
    for bad, said in (("method=bogus", "expected TRAP, GEAR or EULER"), ("reltol=abc", "number")):
        with pytest.raises(NetlistError, match=said):
            load(RC + f".options {bad}\n.tran 1m 5m\n")


IF = """if blocks
.param mode=2
V1 in 0 SIN(0 1 50)
.if (mode == 1)
R1 in out 1k
.elseif (mode == 2)
R1 in out 2k
.else
R1 in out 3k
* a branch not taken is not read: Q1 would be refused
Q1 c b e qmod
.endif
R2 out 0 1k
"""


@pytest.mark.parametrize(("mode", "r1"), [(1, 1e3), (2, 2e3), (7, None)])
def test_if_blocks_choose_by_parameters(mode, r1) -> None:
    if r1 is None:
        with pytest.raises(NetlistError, match="bipolar"):
            load(IF, {"mode": mode})
        return
    c = load(IF, {"mode": mode})
    assert [(e.name, e.value) for e in c.elements if e.name.startswith("r")] == [
        ("r1", r1),
        ("r2", 1e3),
    ]


@pytest.mark.parametrize(
    ("text", "words", "line"),
    [
        ("t\n.else\nR1 a 0 1\n", ".ELSE without .IF", 2),
        ("t\nR1 a 0 1\n.endif\n", ".ENDIF without .IF", 3),
        ("t\n.if (1)\nR1 a 0 1\n", ".IF without .ENDIF", 2),
        ("t\n.if (1)\n.else\n.elseif (1)\n.endif\nR1 a 0 1\n", ".ELSEIF after .ELSE", 4),
        ("t\n.if (time > 1)\n.endif\nR1 a 0 1\n", "expression of parameters", 2),
        ("t\n.if (nosuch)\n.endif\nR1 a 0 1\n", "nosuch", 2),
    ],
)
def test_bad_if_blocks_are_errors_at_their_card(text, words, line) -> None:
    with pytest.raises(NetlistError) as err:
        load(text)
    errs = getattr(err.value, "errors", [err.value])
    hit = [e for e in errs if words in e.message]
    assert hit and hit[0].pos.line == line, [e.message for e in errs]


def test_a_stepped_parameter_in_an_if_condition_elaborates_each_variant() -> None:
    r = simulate(IF.replace("Q1 c b e qmod\n", "") + ".tran 1m 20m\n.step param mode list 1 2\n")
    assert "reaches .IF" in r.stats["variant_note"] or "reaches .ELSEIF" in r.stats["variant_note"]
    a, b = (np.asarray(run["V(out)"]) for run in r.runs)
    assert abs(a).max() == pytest.approx(0.5, rel=2e-2)  # 1k/(1k+1k)
    assert abs(b).max() == pytest.approx(1 / 3, rel=2e-2)  # 1k/(2k+1k)


def test_device_ic_without_uic_says_where_circsim_differs_from_ngspice() -> None:
    """docs/semantics.md: device IC= without UIC is held during the bias point (PSPICE);
    ngspice ignores it, so circsim says so (Xyce's BUG_201_SON/bug201b.cir starts 36 V
    apart from ngspice for it); with UIC every simulator starts from the values."""
    deck = "t\nI1 1 0 10\nR1 1 2 3\nR2 2 0 3\nL1 2 0 1 IC=2\nC1 1 0 1u IC=1\n.tran 10m 1{}\n"
    said = [w for w in load(deck.format("")).warnings if "without UIC" in w.message]
    assert len(said) == 1 and said[0].message.startswith("l1, c1: IC= without UIC is held")
    assert "ngspice ignores" in said[0].message and said[0].pos.line == 5
    assert not [w for w in load(deck.format(" UIC")).warnings if "UIC" in w.message]
    assert not [
        w for w in load(deck.replace(".tran 10m 1{}", ".op")).warnings if "UIC" in w.message
    ]
