"""ngspice `.control` blocks, run by ngspice 39 and by `circsim run` on the same deck.

Both write the files the block asks for (`write`, `wrdata`, with `set filetype`,
`wr_singlescale`, `wr_vecnames`, `appendwrite`), each in a directory of its own, and the
files are held to each other: the same plots and vectors, an `.OP` and a `.DC` to 1e-9
relative, a transient on ngspice's time points within 1e-2 of the signal's range (NRMS;
both at the deck's tolerances). `alter`, `option`, `alterparam` with `reset` and `run` are
judged by what they change in the files. Commands circsim does not carry out warn with
file:line:col; loops fail loudly.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import harness as h
import numpy as np
import pytest

import circsim
from circsim.cli import main

BODY = """control block
.param rv=1k
V1 a 0 DC 2 PULSE(0 1 1m 1m 1m 5m 10m)
R1 a b {rv}
C1 b 0 1u
I2 0 b DC 1m
"""

CONTROL = """.control
set filetype=ascii
op
write op.raw
dc V1 0 5 0.5
wrdata dc.txt v(b) i(v1)
set wr_vecnames
set wr_singlescale
wrdata dc_named.txt v(b) v(a)
tran 20u 4m
write tran.raw v(b) i(v1)
alter R1 = 2k
option reltol=1e-4
tran 20u 4m
unset filetype
write tran2.raw v(b)
alterparam rv=3k
reset
op
wrdata op3.txt v(b) v(a)
echo done
.endc
.end
"""


def _both(tmp_path: Path, text: str, capsys) -> tuple[Path, Path, str]:
    """Run ngspice and circsim on `text`, each in its own directory; (ngspice's directory,
    circsim's, circsim's stderr)."""
    exe = h.require_ngspice()
    ng, cs = tmp_path / "ng", tmp_path / "cs"
    for d in (ng, cs):
        d.mkdir()
        (d / "deck.cir").write_text(text)
    proc = subprocess.run(
        [exe, "-b", "deck.cir"], cwd=ng, capture_output=True, text=True, timeout=120
    )
    # (ngspice -b exits 1 when the deck has no analysis card, "no simulations run", and
    # reruns the cards after the block; the files the block wrote are what is judged)
    assert proc.stdout, proc.stderr
    capsys.readouterr()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(cs)
        assert main(["run", "deck.cir", "-q"]) == 0
    return ng, cs, capsys.readouterr().err


def _unsigned_zeros(line: str) -> str:
    return line.replace("-0.00000000e+00", " 0.00000000e+00")


def _close_on_ngspice_grid(ref, ours, names) -> None:
    for n in names:
        y = np.asarray(ref[n], float)
        span = max(float(np.ptp(y)), 1e-12)
        err = np.interp(ref.time, ours.time, np.asarray(ours[n], float)) - y
        assert np.sqrt(np.mean(err**2)) <= 1e-2 * span, n
        assert np.max(np.abs(err)) <= 5e-2 * span, n


def test_a_deck_whose_analyses_are_only_in_control_runs_as_ngspice_runs_it(tmp_path, capsys):
    ng, cs, err = _both(tmp_path, BODY + CONTROL, capsys)
    # the .OP: v(b) = V1 + I2·R1 = 3
    ng_op, cs_op = circsim.read(ng / "op.raw"), circsim.read(cs / "op.raw")
    assert cs_op.analysis == "op" and b"Values:" in (cs / "op.raw").read_bytes()
    for n in ("v(a)", "v(b)", "i(v1)"):
        np.testing.assert_allclose(cs_op[n], ng_op[n], rtol=1e-9)
    assert cs_op["v(b)"][0] == pytest.approx(3.0)
    # wrdata: x y pairs, then one scale with a header of the names (ngspice's layout)
    np.testing.assert_allclose(
        np.loadtxt(cs / "dc.txt"), np.loadtxt(ng / "dc.txt"), rtol=1e-9, atol=1e-15
    )
    ng_named = (ng / "dc_named.txt").read_text().splitlines()
    cs_named = (cs / "dc_named.txt").read_text().splitlines()
    assert cs_named[0] == ng_named[0]  # " v-sweep         v(b)            v(a)           "
    # every number "% .8e " (a zero's sign is the LU's rounding, in either simulator)
    assert _unsigned_zeros(cs_named[1]) == _unsigned_zeros(ng_named[1])
    np.testing.assert_allclose(np.loadtxt(cs_named[1:]), np.loadtxt(ng_named[1:]), rtol=1e-9)
    # the transients: before and after `alter R1 = 2k` (v(b) starts at I2·R1)
    t1 = (circsim.read(ng / "tran.raw"), circsim.read(cs / "tran.raw"))
    t2 = (circsim.read(ng / "tran2.raw"), circsim.read(cs / "tran2.raw"))
    assert list(t1[1].signals) == ["v(b)", "v1#branch"] and list(t2[1].signals) == ["v(b)"]
    _close_on_ngspice_grid(t1[0], t1[1], [("v(b)"), "i(v1)"])
    _close_on_ngspice_grid(t2[0], t2[1], ["v(b)"])
    assert (t1[1]["v(b)"][0], t2[1]["v(b)"][0]) == (pytest.approx(1.0), pytest.approx(2.0))
    assert b"Binary:" in (cs / "tran2.raw").read_bytes()  # unset filetype: binary again
    # alterparam rv=3k takes effect at reset, which also undoes the alter: v(b) = 2 + 3
    ng_op3 = np.loadtxt((ng / "op3.txt").read_text().splitlines()[1:], ndmin=2)
    cs_op3_lines = (cs / "op3.txt").read_text().splitlines()
    assert cs_op3_lines[0] == (ng / "op3.txt").read_text().splitlines()[0]
    np.testing.assert_allclose(np.loadtxt(cs_op3_lines[1:], ndmin=2), ng_op3, rtol=1e-9)
    assert ng_op3[0, 1] == pytest.approx(5.0)
    # circsim's own outputs: one CSV per analysis, named after it
    assert sorted(p.name for p in cs.glob("deck.*.csv")) == [
        "deck.dc.csv", "deck.op.csv", "deck.op2.csv", "deck.tran.csv", "deck.tran2.csv"
    ]  # fmt: skip
    assert "deck.cir:27:1: warning: .control: 'echo' is not carried out by circsim" in err


def test_run_alterparam_without_reset_and_appendwrite(tmp_path, capsys):
    text = BODY + (
        ".op\n.dc V1 0 2 1\n.control\nset filetype=ascii\nset appendwrite\nrun\n"
        "write all.raw\nalterparam rv=2k\nop\nwrite all.raw v(b)\nreset\ndc V1 0 2 1\n"
        "write all.raw\n.endc\n.end\n"
    )
    ng, cs, err = _both(tmp_path, text, capsys)
    assert "alterparam rv=2000 is not in effect for this analysis" in err
    ng_all, cs_all = circsim.read(ng / "all.raw"), circsim.read(cs / "all.raw")
    # `run` runs the cards in ngspice's order (DC, OP): its last plot is the .op; the op
    # written alone (with its first vector, v(a), as ngspice); the dc after the reset
    assert list(cs_all.analyses) == list(ng_all.analyses) == ["op", "op2", "dc"]
    for key in cs_all.analyses:
        ours, ref = cs_all.analysis_named(key), ng_all.analysis_named(key)
        assert list(ours.signals)[:2] == list(ref.signals)[:2] == ["v(a)", "v(b)"]
        np.testing.assert_allclose(ours["v(b)"], ref["v(b)"], rtol=1e-9)
    # without reset, rv is still 1k (v(b) = 2 + 1); after it 2k (v(b) = V1 + 2)
    assert cs_all.analysis_named("op2")["v(b)"][0] == pytest.approx(3.0)
    np.testing.assert_allclose(cs_all.analysis_named("dc")["v(b)"], [2, 3, 4])


def test_commands_circsim_does_not_carry_out(tmp_path, capsys):
    net = tmp_path / "d.cir"
    net.write_text(BODY + ".tran 20u 1m\n.control\nset color0=white\nplot v(b)\nrun\n.endc\n.end\n")
    assert main(["run", str(net), "-q", "-o", str(tmp_path / "d.csv")]) == 0
    err = capsys.readouterr().err
    assert f"{net}:9:5: warning: .control: 'set color0' has no effect in circsim" in err
    assert f"{net}:10:1: warning: .control: 'plot' is not carried out by circsim; ignored" in err
    assert circsim.read(tmp_path / "d.csv").analysis == "tran"  # `run`: the .tran
    for bad, what in (
        ("while v(a) > 1\nop\nend", "not supported yet: 'while' on 'v(a) > 1'"),
        ("if $?nosuchvar\nop\nend", "not supported yet: 'if' on '$?nosuchvar'"),
        ("let n = 0\nwhile n < 1\nop\nend", "a .control loop of over 10000"),
        ("repeat\nop\nend", "not supported yet: 'repeat' without a whole count"),
        ("op\ngoto here", "not supported yet: 'goto' in a .control block"),
        ("alter C1 capacitance = 2u\nalter I2 acmag = 1", "not supported yet: alter of i2's"),
        ("alter R9 = 1k", "alter: no element named 'r9'"),
        ("alterparam nosuch = 1", "alterparam: no parameter named 'nosuch'"),
        ("write x.raw @r1[i]", "arithmetic expressions of them"),
    ):
        net.write_text(BODY + f".control\n{bad}\nop\n.endc\n.end\n")
        with pytest.raises(circsim.NetlistError, match=re.escape(what)) as exc:
            circsim.simulate(net)
        assert exc.value.pos is not None and exc.value.pos.line >= 8


def test_a_block_that_runs_nothing_leaves_the_deck_s_analyses(tmp_path):
    r = circsim.simulate(BODY + ".op\n.control\nset filetype=ascii\nwrite x.raw\n.endc\n.end\n")
    assert r.analysis == "op" and r["V(b)"][0] == pytest.approx(3.0)
    c = circsim.check(BODY + ".tran 1m 2m\n.control\nop\n.endc\n.end\n")
    assert [type(a).__name__ for a in c.analyses] == ["Op"]
    assert any(".TRAN is not run: the .control block runs its own" in w.message for w in c.warnings)


def test_ac_in_a_control_block_runs_the_ac_analysis_as_ngspice_does(tmp_path, capsys):
    """`ac …` in `.control` runs an .AC: its `write` (a complex raw plot) and `wrdata`
    (frequency, real and imaginary part per vector) match ngspice's files."""
    text = (
        BODY.replace("DC 2 PULSE", "DC 2 AC 1 PULSE")
        + ".control\nset filetype=ascii\nac dec 5 1 10k\nwrite ac.raw v(b) v(a)\n"
        + "set wr_vecnames\nwrdata ac.txt v(b) v(a)\n.endc\n.end\n"
    )
    ng, cs, _ = _both(tmp_path, text, capsys)
    ref, ours = circsim.read(ng / "ac.raw"), circsim.read(cs / "ac.raw")
    assert ours.analysis == ref.analysis == "ac" and ours.meta["plotname"] == "AC Analysis"
    np.testing.assert_allclose(ours.time, ref.time, rtol=1e-12)
    for n in ("v(b)", "v(a)"):
        assert np.iscomplexobj(ours[n])
        np.testing.assert_allclose(ours[n], ref[n], rtol=1e-9, atol=1e-15)
    ng_lines = (ng / "ac.txt").read_text().splitlines()
    cs_lines = (cs / "ac.txt").read_text().splitlines()
    assert cs_lines[0] == ng_lines[0]  # frequency v(b) v(b) frequency v(a) v(a)
    np.testing.assert_allclose(
        np.loadtxt(cs_lines[1:]), np.loadtxt(ng_lines[1:]), rtol=1e-9, atol=1e-15
    )
    assert circsim.read(cs / "deck.csv").analysis == "ac"  # circsim's own output


def test_write_and_wrdata_of_vector_expressions_as_ngspice_writes_them(tmp_path, capsys):
    """`wrdata f v(a)-v(b) 2*i(v1)` and `write f v(b)/(v(a)+1)`: arithmetic of signals,
    evaluated on the analysis's vectors, named as written; in an AC plot a linear
    combination of phasors (a product is refused, with the write's position)."""
    deck = BODY + (
        ".control\nset filetype=ascii\ndc V1 0 5 1\nwrdata dc.txt v(a)-v(b) 2*i(v1) v(b)\n"
        "write dc.raw v(a)-v(b) v(b)/(v(a)+1)\nac dec 2 10 1k\nwrdata ac.txt v(a)-v(b) 2*v(b)\n"
        "wrdata acbad.txt v(a)*v(b)\n.endc\n.end\n"
    ).replace("V1 a 0 DC 2", "V1 a 0 DC 2 AC 1")
    ng, cs, err = _both(tmp_path, deck, capsys)
    for name in ("dc.txt", "ac.txt"):
        np.testing.assert_allclose(
            np.loadtxt(cs / name), np.loadtxt(ng / name), rtol=1e-9, atol=1e-15, err_msg=name
        )
    ours, ref = circsim.read(cs / "dc.raw"), circsim.read(ng / "dc.raw")
    assert list(ours.signals) == ["v(a)-v(b)", "v(b)/(v(a)+1)"]
    for n in ours.signals:
        np.testing.assert_allclose(ours[n], ref[n], rtol=1e-9, atol=1e-15, err_msg=n)
    assert "deck.cir:14:1: wrdata acbad.txt" in err and "only linear combinations" in err
    assert not (cs / "acbad.txt").exists()


def test_foreach_and_repeat_loops_run_as_ngspice_runs_them(tmp_path, capsys):
    """`foreach var v1 v2 …` and `repeat n` (nested too): each pass runs its body with
    `$var` (and `{$var}`) replaced, alter/alterparam/reset and analyses inside."""
    deck = BODY + (
        ".control\nset filetype=ascii\nforeach rv 1k 3k\n  alter R1 = $rv\n  op\n"
        "  wrdata op_{$rv}.txt v(b)\n  foreach cv 1u 2u\n    alterparam rv=$rv\n    reset\n"
        "    alter C1 = $cv\n    tran 20u 2m\n    wrdata tran_{$cv}_{$rv} v(b)\n  end\nend\n"
        "repeat 2\n  dc V1 0 1 0.5\n  set appendwrite\n  wrdata dc.txt v(b)\nend\n.endc\n.end\n"
    )
    ng, cs, err = _both(tmp_path, deck, capsys)
    for rv in ("1k", "3k"):
        np.testing.assert_allclose(
            np.loadtxt(cs / f"op_{rv}.txt"), np.loadtxt(ng / f"op_{rv}.txt"), rtol=1e-9
        )
        for cv in ("1u", "2u"):
            a, b = np.loadtxt(ng / f"tran_{cv}_{rv}"), np.loadtxt(cs / f"tran_{cv}_{rv}")
            span = np.ptp(a[:, 1])
            err_ = np.interp(a[:, 0], b[:, 0], b[:, 1]) - a[:, 1]
            assert np.sqrt(np.mean(err_**2)) <= 1e-2 * span, (cv, rv)
    dc_ng, dc_cs = np.loadtxt(ng / "dc.txt"), np.loadtxt(cs / "dc.txt")
    assert dc_cs.shape == dc_ng.shape == (6, 2)  # two passes appended
    np.testing.assert_allclose(dc_cs, dc_ng, rtol=1e-9, atol=1e-15)


def test_while_if_and_let_scalars_run_as_ngspice_runs_them(tmp_path, capsys):
    """ngspice's own examples/various/param_sweep.cir pattern: `let` scalars, a `while`
    with word operators, `alter r1 r_act` reading a scalar, `run` and an appended `write`
    inside; `if`/`else` and `dowhile` choose and repeat as ngspice does. (The `let`s come
    before the analyses: ngspice keeps a `let` made after one in that analysis's plot.)"""
    deck = BODY + (
        ".dc V1 0 1 0.5\n.control\nset filetype=ascii\nlet n = 0\nlet r_act = 1k\n"
        "let stop_r = 3k\ndowhile n < 2\n  let n = n + 1\nend\n"
        "while r_act le stop_r\n  alter R1 r_act\n  run\n  write sweep.raw v(b)\n"
        "  set appendwrite\n  let r_act = r_act + 1k\nend\nunset appendwrite\n"
        "if n eq 2\n  alterparam rv = 5k\nelse\n  alterparam rv = 7k\nend\nreset\nop\n"
        "wrdata op_1.txt v(b)\nif $?batchmode\n  op\n  wrdata batch.txt v(b)\nend\n"
        ".endc\n.end\n"
    )
    ng, cs, err = _both(tmp_path, deck, capsys)
    ours, ref = circsim.read(cs / "sweep.raw"), circsim.read(ng / "sweep.raw")
    assert len(ours.runs) == len(ref.runs) == 3
    for a, b in zip(ours.runs, ref.runs, strict=True):
        np.testing.assert_allclose(a["v(b)"], b["v(b)"], rtol=1e-9, atol=1e-15)
    assert np.loadtxt(cs / "op_1.txt")[1] == pytest.approx(2 + 5)  # V1 + I2·rv, rv = 5k: n = 2
    for name in ("op_1.txt", "batch.txt"):
        np.testing.assert_allclose(
            np.loadtxt(cs / name), np.loadtxt(ng / name), rtol=1e-9, err_msg=name
        )
