"""`circsim fit` on the command line: the JSON object, the `.PARAM` file (included, it
reproduces the target), the text report, the workers path, and the refusals before any
run (exit 2, no traceback)."""

from __future__ import annotations

import json

import pytest
from test_fit_closed_form import DIVIDER

from circsim import simulate
from circsim.cli import main


@pytest.fixture
def divider(tmp_path):
    path = tmp_path / "divider.cir"
    path.write_text(DIVIDER)
    return path


def _fit(capsys, *argv) -> tuple[int, str, str]:
    rc = main(["fit", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_json_and_param_file(divider, tmp_path, capsys):
    inc = tmp_path / "fitted.inc"
    rc, out, err = _fit(
        capsys, divider, "--free", "R1=100:10k", "--target", "vout=2.5±0.01",
        "--json", "--param-out", inc,
    )  # fmt: skip
    assert rc == 0, err
    d = json.loads(out)
    assert d["parameters"]["r1"] == pytest.approx(3e3, rel=1e-6)
    assert d["residuals"]["vout"] == pytest.approx(0.0, abs=1e-7)
    assert d["covariance"]["r1"]["r1"] == pytest.approx(16.0**2, rel=0.01)
    assert d["correlations"]["r1"]["r1"] == pytest.approx(1.0)
    assert d["identifiability"]["not_identifiable"] == []
    (line,) = [ln for ln in inc.read_text().splitlines() if ln.startswith(".PARAM")]
    assert float(line.split("=")[1].split(";")[0]) == pytest.approx(3e3, rel=1e-6)
    again = tmp_path / "again.cir"
    again.write_text(DIVIDER.replace(".TRAN", f'.INCLUDE "{inc}"\n.TRAN'))
    assert simulate(again).measures["vout"] == pytest.approx(2.5, rel=1e-6)


def test_text_report_warnings_and_workers(divider, capsys):
    rc, out, err = _fit(
        capsys, divider, "--free", "R1=100:10k", "--free", "R2=100:10k",
        "--target", "vout=2.5", "--workers", "2",
    )  # fmt: skip
    assert rc == 0, err
    assert "R1, R2 are not identifiable" in err and "circsim fit: warning" in err
    assert "not identifiable: R1, R2" in out
    assert "vout" in out and "model − target" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--free", "R1=100:10k", "--target", "nope=1"], "unknown target 'nope'"),
        (["--free", "R9=1:2", "--target", "vout=2"], "the netlist has no .PARAM R9"),
        (["--free", "R1=10k:100", "--target", "vout=2"], "LO must be below HI"),
        (["--free", "R1=1k", "--target", "vout=2"], "--free expects NAME=LO:HI"),
        (["--free", "R1=100:10k", "--target", "vout=abc"], "is not a number"),
        (["--free", "R1=100:10k", "--target", "vout=0"], "give its SD"),
        (["--free", "R1=100:10k"], "nothing to fit to"),
        (["--target", "vout=2"], "nothing to fit"),
        (["--free", "R1=100:10k", "--target", "aortic_mean_mmhg=90"], "needs the netlist's roles"),
        (
            ["--free", "R1=100:10k", "--waveform", "missing.csv", "V(out)=p"],
            "cannot read missing.csv",
        ),
        (["--free", "R1=100:10k", "--target", "vout=2", "--steady"], "not supported yet"),
        (["--free", "R1=100:10k", "--target", "vout=2", "--param", "R1=2k"], "one way"),
    ],
)
def test_refusals(divider, capsys, argv, message):
    rc, _, err = _fit(capsys, divider, *argv)
    assert rc in (1, 2) and message in err, err
    assert "Traceback" not in err
