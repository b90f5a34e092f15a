"""The issue's "done when": circsim simulates the RC step, and foreign exports of the same
circuit (the PSPICE CSDF, .out and LTspice text fixtures, and an ngspice rawfile produced
here) are read, matched by name and accepted; an export with one signal 3 % off is rejected
naming that signal; `circsim run --compare` does both in one go."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from circsim.cli import main

DATA = Path(__file__).parent.parent / "readers" / "data"

DECK = """rc step, the circuit of tests/readers/data
V1 in 0 PULSE(0 1 0 1n 1n 1 2)
R1 in out 1k
C1 out 0 1u
.tran 10u 5m
.end
"""


@pytest.fixture(scope="module")
def circsim_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("e2e")
    (d / "rc.cir").write_text(DECK)
    for out in ("rc.csv", "rc.raw"):
        assert main(["run", str(d / "rc.cir"), "-o", str(d / out), "-q"]) == 0
    return d


@pytest.mark.parametrize("foreign", ["pspice_rc.csd", "pspice_rc.out", "ltspice_rc.txt"])
@pytest.mark.parametrize("ours", ["rc.csv", "rc.raw"])
def test_foreign_exports_accept_circsims_run(circsim_run, foreign, ours, capsys):
    code = main(["compare", str(DATA / foreign), str(circsim_run / ours)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "V(OUT)" in out or "V(out)" in out


def test_three_percent_off_export_is_rejected_by_name(circsim_run, tmp_path, capsys):
    src = (DATA / "ltspice_rc.txt").read_text().splitlines()
    rows = [src[0]]
    for ln in src[1:]:
        t, v_out, v_in = ln.split("\t")
        rows.append(f"{t}\t{float(v_out) * 1.03!r}\t{v_in}")
    bad = tmp_path / "off.txt"
    bad.write_text("\n".join(rows) + "\n")
    code = main(["compare", str(bad), str(circsim_run / "rc.csv")])
    out = capsys.readouterr().out
    assert code == 1
    assert "FAIL: V(out)" in out and "FAIL: V(in)" not in out


def test_genuine_ngspice_rawfile_accepts_circsims_run(circsim_run, tmp_path, capsys):
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH: no genuine ngspice rawfile to compare against")
    deck = tmp_path / "ng.cir"
    deck.write_text(
        DECK.replace(".end\n", f".control\nrun\nwrite {tmp_path}/ng.raw\n.endc\n.end\n")
    )
    subprocess.run(["ngspice", "-b", str(deck)], capture_output=True, timeout=60)
    code = main(["compare", str(tmp_path / "ng.raw"), str(circsim_run / "rc.raw")])
    out = capsys.readouterr().out
    assert code == 0, out
    for name in ("v(in)", "v(out)", "i(v1)"):
        assert name in out


def test_run_with_compare_in_one_go(circsim_run, capsys):
    deck = circsim_run / "rc.cir"
    out = circsim_run / "again.csv"
    assert (
        main(["run", str(deck), "-o", str(out), "-q", "--compare", str(DATA / "pspice_rc.csd")])
        == 0
    )
    assert "within tolerance" in capsys.readouterr().out
    missing = circsim_run / "missing.csd"
    assert main(["run", str(deck), "-o", str(out), "-q", "--compare", str(missing)]) == 2
