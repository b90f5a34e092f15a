"""Every analysis of a deck runs (circsim.solve.analyses), through one protocol.

The primary one (the transient, else the DC sweep, else the operating point) goes to the
sinks and files as before; the others are computed too, each on a System of its own, and
kept in `Result.analyses` by name in deck order; a failure of one of them is reported, and
never costs the primary's output. `.OP` and `.DC` take sources at their DC value where one
is given (SPICE's MODEDCOP), a transient's bias point at their waveform's value at t = 0.
"""

import numpy as np

import circsim
from circsim.cli import main

DECK = """all three
V1 a 0 DC 2 PULSE(0 1 1m 1m 1m 5m 10m)
R1 a b 1k
C1 b 0 1u
.OP
.DC V1 0 5 1
.TRAN 10u 10m
.END
"""


def test_every_analysis_runs_and_the_transient_is_the_result():
    r = circsim.simulate(DECK)
    assert r.analysis == "tran"
    assert list(r.analyses) == ["op", "dc", "tran"]
    assert r.analyses["tran"] is r
    # .OP: the DC value 2 V (ngspice 39 prints v(b) = 2.000000e+00 for this deck)
    assert r.analyses["op"]["V(b)"][0] == 2.0
    dc = r.analyses["dc"]
    np.testing.assert_allclose(dc.time, [0, 1, 2, 3, 4, 5])
    np.testing.assert_allclose(dc["V(b)"], dc.time, atol=1e-9)
    # the transient's bias point: PULSE's v1 = 0 at t = 0, as ngspice's MODETRANOP
    assert abs(r["V(b)"][0]) < 1e-9


def test_a_failing_secondary_analysis_is_reported_and_the_primary_stands(tmp_path, capsys):
    net = tmp_path / "bad_dc.cir"
    net.write_text(DECK.replace(".DC V1 0 5 1", ".DC R1 1 5 1"))  # R cannot be swept
    out = tmp_path / "out.csv"
    assert main(["run", str(net), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: the .DC analysis failed" in err and "r1" in err.lower()
    r = circsim.read(out)
    assert len(r.time) > 100  # the transient was written in full


def test_only_op_and_dc_decks_are_unchanged():
    op = circsim.simulate(DECK.replace(".DC V1 0 5 1\n", "").replace(".TRAN 10u 10m\n", ""))
    assert op.analysis == "op" and list(op.analyses) == ["op"]
    dc = circsim.simulate(DECK.replace(".TRAN 10u 10m\n", ""))
    assert dc.analysis == "dc" and list(dc.analyses) == ["op", "dc"]
