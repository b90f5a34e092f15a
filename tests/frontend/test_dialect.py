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
