"""Every analysis of a deck runs (circsim.solve.analyses), through one protocol.

They run in deck order, each to its own output (circsim.results.analysis_files: one CSV
each, named by the analysis, or one raw file of plots), and are kept in `Result.analyses`
by name; the last one is the Result itself. A failure of one of them is reported, costs
nothing of the others' outputs and makes `circsim run` exit 1. `.OP` and `.DC` take
sources at their DC value where one is given (SPICE's MODEDCOP), a transient's bias point
at their waveform's value at t = 0.
"""

import numpy as np
import pytest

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


def test_a_failing_analysis_is_reported_and_the_others_are_written(tmp_path, capsys):
    net = tmp_path / "bad_dc.cir"
    net.write_text(DECK.replace(".DC V1 0 5 1", ".DC R1 1 5 1"))  # R cannot be swept
    out = tmp_path / "out.csv"
    assert main(["run", str(net), "-o", str(out)]) == 1  # an analysis wrote nothing
    err = capsys.readouterr().err
    assert "the dc analysis failed" in err and "r1" in err.lower()
    assert not (tmp_path / "out.dc.csv").exists()
    r = circsim.read(tmp_path / "out.tran.csv")
    assert len(r.time) > 100  # the transient was written in full
    assert circsim.read(tmp_path / "out.op.csv")["V(b)"][0] == 2.0


def test_the_last_analysis_failing_raises_after_the_others_ran(tmp_path, capsys):
    bad = DECK.replace(".TRAN 10u 10m", ".DC R1 1 5 1")  # op, dc, then dc2 fails
    with pytest.raises(circsim.NetlistError, match="r1"):
        circsim.simulate(bad)
    net = tmp_path / "d.cir"
    net.write_text(bad)
    assert main(["run", str(net), "-q", "-o", str(tmp_path / "d.csv")]) == 1
    assert "the other analyses were written" in capsys.readouterr().err
    assert circsim.read(tmp_path / "d.op.csv").analysis == "op"
    np.testing.assert_allclose(circsim.read(tmp_path / "d.dc.csv").time, [0, 1, 2, 3, 4, 5])
    assert not (tmp_path / "d.dc2.csv").exists()


def test_only_op_and_dc_decks_are_unchanged():
    op = circsim.simulate(DECK.replace(".DC V1 0 5 1\n", "").replace(".TRAN 10u 10m\n", ""))
    assert op.analysis == "op" and list(op.analyses) == ["op"]
    dc = circsim.simulate(DECK.replace(".TRAN 10u 10m\n", ""))
    assert dc.analysis == "dc" and list(dc.analyses) == ["op", "dc"]
