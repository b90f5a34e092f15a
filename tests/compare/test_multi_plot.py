"""`circsim compare` on files of several analyses: the matching plot is compared.

ngspice's `-r` file of a deck with `.OP`, `.DC` and `.TRAN` holds three plots; circsim's
run of the same deck writes one CSV per analysis (or one raw file). Each CSV is judged
against the reference's plot of its analysis, `--analysis` names one in two multi-plot
files, and `run --compare` picks the run's analysis that the reference holds.
"""

from __future__ import annotations

import shutil
import subprocess

import pytest

from circsim.cli import main

DECK = """three analyses
V1 a 0 DC 2 PULSE(0 1 1m 1m 1m 5m 10m)
R1 a b 1k
C1 b 0 1u
I2 0 b DC 1m
.OP
.DC V1 0 5 1
.TRAN 10u 3m
.END
"""


@pytest.fixture
def ngspice_raw(tmp_path):
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH")
    deck = tmp_path / "ng.cir"
    deck.write_text(DECK.replace(".TRAN 10u 3m", ".TRAN 10u 3m\n.options reltol=1e-6"))
    raw = tmp_path / "ng.raw"
    subprocess.run(["ngspice", "-b", "-r", str(raw), str(deck)], capture_output=True, check=True)
    return raw


def _window(out: str) -> str:
    return next(ln for ln in out.splitlines() if ln.startswith("window"))


def test_each_csv_is_compared_with_the_plot_of_its_analysis(tmp_path, ngspice_raw, capsys):
    net = tmp_path / "d.cir"
    net.write_text(DECK)
    assert main(["run", str(net), "-q", "-o", str(tmp_path / "d.csv")]) == 0
    capsys.readouterr()
    for key, window in (("dc", "0 .. 5"), ("op", "0 .. 0"), ("tran", "0 .. 0.003")):
        assert main(["compare", str(ngspice_raw), str(tmp_path / f"d.{key}.csv")]) == 0, key
        out = capsys.readouterr().out
        assert _window(out).startswith(f"window {window} "), out
        assert "all 3 signals within tolerance" in out
    # a DC that differs is judged so (R1 = 2k moves v(b) by I2·1k)
    net.write_text(DECK.replace("R1 a b 1k", "R1 a b 2k"))
    assert main(["run", str(net), "-q", "-o", str(tmp_path / "e.csv")]) == 0
    assert main(["compare", str(ngspice_raw), str(tmp_path / "e.dc.csv")]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_analysis_names_the_plot_and_run_compare_picks_the_reference_s(
    tmp_path, ngspice_raw, capsys
):
    net = tmp_path / "d.cir"
    net.write_text(DECK)
    ours = tmp_path / "d.raw"
    assert main(["run", str(net), "-q", "-o", str(ours)]) == 0
    capsys.readouterr()
    assert main(["compare", str(ngspice_raw), str(ours)]) == 0  # both: the transient
    assert _window(capsys.readouterr().out).startswith("window 0 .. 0.003 ")
    assert main(["compare", str(ngspice_raw), str(ours), "--analysis", "dc"]) == 0
    assert _window(capsys.readouterr().out).startswith("window 0 .. 5 ")
    assert main(["compare", str(ngspice_raw), str(ours), "--analysis", "ac"]) == 2
    assert "in neither file" in capsys.readouterr().err
    dc_only = tmp_path / "dc.csv"
    net2 = tmp_path / "dc_only.cir"
    net2.write_text(DECK.replace(".OP\n", "").replace(".TRAN 10u 3m\n", ""))
    assert main(["run", str(net2), "-q", "-o", str(dc_only)]) == 0
    capsys.readouterr()
    # the run's analyses (op, dc, tran) against a file of one (the DC): the run's DC
    assert (
        main(["run", str(net), "-q", "-o", str(tmp_path / "f.csv"), "--compare", str(dc_only)]) == 0
    )
    assert _window(capsys.readouterr().out).startswith("window 0 .. 5 ")
