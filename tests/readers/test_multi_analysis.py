"""Each analysis of a deck to its own output, and files of several analyses read back.

`circsim run` writes one CSV per analysis (`name.op.csv`, `name.dc.csv`, `name.tran.csv`;
unchanged `name.csv` for a deck of one analysis) or one raw file with a plot per analysis
(circsim.results.analysis_files). A `.DC` CSV names its first column after the swept
source, an `.OP` CSV has none, nested `.DC` and `.STEP` give a `run` column. Raw files of
several plots (ours and ngspice's, AC plots among them) are read with every analysis in
`Result.analyses` and `plot=` choosing one; ngspice loads ours.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import circsim
from circsim.cli import main
from circsim.results.readers import ReadError

DECK = """three analyses
V1 a 0 DC 2 PULSE(0 1 1m 1m 1m 5m 10m)
V2 c 0 0
R1 a b 1k
R2 b c 1k
C1 b 0 1u
.OP
.DC V1 0 5 1
.TRAN 10u 3m
.END
"""


def _run(tmp_path, text: str, *args: str, name: str = "d") -> int:
    net = tmp_path / f"{name}.cir"
    net.write_text(text)
    return main(["run", str(net), "-q", *args])


def test_each_analysis_writes_its_own_csv_named_after_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _run(tmp_path, DECK) == 0
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["d.dc.csv", "d.op.csv", "d.tran.csv"]
    op_text = (tmp_path / "d.op.csv").read_text().splitlines()
    assert op_text == ["V(a),V(c),V(b),I(v1),I(v2)", "2.0,0.0,1.0,-0.001,0.001"]
    dc_head = (tmp_path / "d.dc.csv").read_text().splitlines()[0]
    assert dc_head == "v1,V(a),V(c),V(b),I(v1),I(v2)"  # the sweep column is the source
    assert (tmp_path / "d.tran.csv").read_text().startswith("time,V(a),")
    op, dc, tran = (circsim.read(tmp_path / f"d.{k}.csv") for k in ("op", "dc", "tran"))
    assert (op.analysis, dc.analysis, tran.analysis) == ("op", "dc", "tran")
    assert op["V(b)"][0] == 1.0 and dc.meta["sweep"] == "v1"
    np.testing.assert_allclose(dc.time, [0, 1, 2, 3, 4, 5])
    np.testing.assert_allclose(dc["V(b)"], dc.time / 2, atol=1e-12)
    # -o names them the same way; a deck of one analysis keeps the name it is given
    assert _run(tmp_path, DECK, "-o", str(tmp_path / "out.csv")) == 0
    assert all((tmp_path / f"out.{k}.csv").exists() for k in ("op", "dc", "tran"))
    assert not (tmp_path / "out.csv").exists()
    one = DECK.replace(".OP\n", "").replace(".DC V1 0 5 1\n", "")
    assert _run(tmp_path, one, "-o", str(tmp_path / "one.csv"), name="one") == 0
    assert circsim.read(tmp_path / "one.csv").analysis == "tran"
    assert not list(tmp_path.glob("one.*.csv"))


def test_a_nested_dc_and_a_step_give_a_run_column(tmp_path):
    nested = DECK.replace(".DC V1 0 5 1", ".DC V1 0 2 1 V2 0 1 1").replace(".TRAN 10u 3m\n", "")
    assert _run(tmp_path, nested, "-o", str(tmp_path / "n.csv")) == 0
    lines = (tmp_path / "n.dc.csv").read_text().splitlines()
    assert lines[0] == "run,v2,v1,V(a),V(c),V(b),I(v1),I(v2)"
    assert [ln.split(",")[:3] for ln in lines[1:]] == [
        ["1", "0.0", "0.0"], ["1", "0.0", "1.0"], ["1", "0.0", "2.0"],
        ["2", "1.0", "0.0"], ["2", "1.0", "1.0"], ["2", "1.0", "2.0"],
    ]  # fmt: skip
    dc = circsim.read(tmp_path / "n.dc.csv")
    assert dc.analysis == "dc" and [r.params for r in dc.runs] == [{"v2": 0.0}, {"v2": 1.0}]
    np.testing.assert_allclose(dc.runs[1]["V(b)"], (np.arange(3) + 1.0) / 2)

    stepped = DECK.replace("R2 b c 1k", "R2 b c {r}\n.PARAM r=1k\n.STEP PARAM r LIST 1k 3k")
    assert _run(tmp_path, stepped, "-o", str(tmp_path / "s.csv")) == 0
    op_lines = (tmp_path / "s.op.csv").read_text().splitlines()
    assert op_lines[0] == "run,r,V(a),V(c),V(b),I(v1),I(v2)" and len(op_lines) == 3
    op = circsim.read(tmp_path / "s.op.csv")
    assert op.analysis == "op" and [r.params for r in op.runs] == [{"r": 1e3}, {"r": 3e3}]
    np.testing.assert_allclose([r["V(b)"][0] for r in op.runs], [1.0, 1.5])
    dc = circsim.read(tmp_path / "s.dc.csv")
    assert dc.analysis == "dc" and dc.meta["sweep"] == "v1" and len(dc.runs) == 2
    np.testing.assert_allclose(dc.runs[1]["V(b)"], np.arange(6) * 0.75)
    tran = circsim.read(tmp_path / "s.tran.csv")
    assert tran.analysis == "tran" and len(tran.runs) == 2


def test_the_api_returns_every_analysis_and_the_last_is_the_result():
    # dc, tran, op: the op is last, and the Result
    r = circsim.simulate(DECK.replace(".OP\n", "").replace(".END", ".OP\n.END"))
    assert list(r.analyses) == ["dc", "tran", "op"] and r.analyses["op"] is r
    assert r.analysis == "op" and r["V(b)"][0] == 1.0
    stepped = circsim.simulate(
        DECK.replace("R2 b c 1k", "R2 b c {r}\n.PARAM r=1k\n.STEP PARAM r LIST 1k 3k")
    )
    assert list(stepped.analyses) == ["op", "dc", "tran"] and stepped.analyses["tran"] is stepped
    assert [len(stepped.analyses[k].runs) for k in ("op", "dc")] == [2, 2]


@pytest.mark.parametrize("fmt", ["raw", "rawbin"])
def test_one_raw_file_holds_a_plot_per_analysis(tmp_path, fmt):
    out = tmp_path / "all.raw"
    assert _run(tmp_path, DECK, "-o", str(out), "--format", fmt) == 0
    assert not list(tmp_path.glob("all.*.raw"))
    text = out.read_bytes()
    names = [ln.split(b": ", 1)[1] for ln in text.splitlines() if ln.startswith(b"Plotname:")]
    assert names == [b"Operating Point", b"DC transfer characteristic", b"Transient Analysis"]
    r = circsim.read(out)
    assert r.analysis == "tran" and list(r.analyses) == ["op", "dc", "tran"]
    op = circsim.read(out, plot="op")
    assert op.analysis == "op" and op["V(b)"][0] == 1.0 and "V(a)" in op
    dc = circsim.read(out, plot="DC transfer characteristic")
    np.testing.assert_allclose(dc.time, [0, 1, 2, 3, 4, 5])
    assert (
        circsim.read(out, plot="tran1") is not None and circsim.read(out, plot=2).analysis == "tran"
    )
    with pytest.raises(ReadError, match="no analysis 'ac'; there are: op, dc, tran"):
        circsim.read(out, plot="ac")
    sim = circsim.simulate(DECK)
    np.testing.assert_allclose(r["V(b)"], sim["V(b)"], rtol=1e-14)
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH: cannot check that it loads the file")
    deck = tmp_path / "load.cir"
    deck.write_text(
        f"load\n.control\nload {out}\nsetplot op1\nprint v(b) v1#branch\nsetplot dc1\n"
        f"set wr_singlescale\nwrdata {tmp_path}/dc.txt v(b)\nsetplot tran1\n"
        f"wrdata {tmp_path}/tran.txt v(b)\n.endc\n.end\n"
    )
    proc = subprocess.run(["ngspice", "-b", str(deck)], capture_output=True, text=True, timeout=60)
    assert "v(b) = 1.000000e+00" in proc.stdout, proc.stdout + proc.stderr
    ng_dc = np.loadtxt(tmp_path / "dc.txt")
    np.testing.assert_allclose(ng_dc, np.column_stack([dc.time, dc["V(b)"]]), rtol=1e-8)
    ng_tran = np.loadtxt(tmp_path / "tran.txt")
    np.testing.assert_allclose(ng_tran[:, 1], sim["V(b)"], rtol=1e-8, atol=1e-12)


def test_ngspice_multi_plot_raw_with_an_ac_plot_is_read(tmp_path):
    """ngspice's own `-r` file of a deck with .TRAN, .AC and .OP, ASCII and binary: the
    transient beside an AC plot is not refused; the AC plot is complex."""
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH")
    deck = tmp_path / "ac.cir"
    deck.write_text(
        "rc\nV1 a 0 DC 1 AC 1 SIN(0 1 1k)\nR1 a b 1k\nC1 b 0 1u\n"
        ".tran 10u 2m\n.ac dec 5 10 10k\n.op\n.end\n"
    )
    for ascii_ in (False, True):
        raw = tmp_path / f"ng{int(ascii_)}.raw"
        env = {"SPICE_ASCIIRAWFILE": "1"} if ascii_ else {}
        import os

        subprocess.run(
            ["ngspice", "-b", "-r", str(raw), str(deck)],
            capture_output=True, timeout=60, env={**os.environ, **env}, check=True,
        )  # fmt: skip
        assert (b"Values:" in raw.read_bytes()) == ascii_
        r = circsim.read(raw)
        assert r.analysis == "tran" and sorted(r.analyses) == ["ac", "op", "tran"]
        ac = circsim.read(raw, plot="ac")
        f = ac.time
        np.testing.assert_allclose(f[[0, -1]], [10.0, 1e4])
        h = 1 / (1 + 2j * np.pi * f * 1e-3)
        np.testing.assert_allclose(ac["v(b)"], h, rtol=1e-9)
        assert circsim.read(raw, plot="op")["v(b)"][0] == pytest.approx(1.0)
        with pytest.raises(circsim.NetlistError, match="not supported yet: writing an AC"):
            ac.to_csv(tmp_path / "ac.csv")  # until circsim writes AC results
        assert not (tmp_path / "ac.csv").exists()


def test_an_analysis_read_from_a_raw_file_round_trips_through_csv(tmp_path):
    out = tmp_path / "all.raw"
    assert _run(tmp_path, DECK, "-o", str(out)) == 0
    for key in ("op", "dc"):
        r = circsim.read(out, plot=key)  # ngspice's names: v(b), v1#branch, v-sweep
        r.to_csv(tmp_path / f"{key}.csv")
        back = circsim.read(tmp_path / f"{key}.csv")
        assert back.analysis == key and list(back.signals) == list(r.signals)
        np.testing.assert_array_equal(back.time, r.time)
        np.testing.assert_array_equal(back["v1#branch"], r["I(v1)"])
    assert circsim.read(tmp_path / "dc.csv").meta["sweep"] == "v-sweep"


def test_a_failed_analysis_leaves_the_raw_file_as_partial_with_the_others(tmp_path, capsys):
    out = tmp_path / "x.raw"
    out.write_text("older")
    bad = DECK.replace(".DC V1 0 5 1", ".DC R1 1 5 1")  # R cannot be swept
    assert _run(tmp_path, bad, "-o", str(out)) == 1
    assert out.read_text() == "older"  # left as it was
    partial = circsim.read(tmp_path / "x.partial.raw")
    assert list(partial.analyses) == ["op", "tran"]
    err = capsys.readouterr().err
    assert "the dc analysis failed" in err
