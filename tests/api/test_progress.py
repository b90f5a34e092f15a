"""Progress on stderr for `circsim run`: forced with --progress even when stderr is not a
terminal, absent by default when it is not, and silenced by -q. The bar is tqdm's (the
`progress` extra); without tqdm these tests skip."""

from __future__ import annotations

import pytest

from circsim.cli import main

pytest.importorskip("tqdm", reason="tqdm (the progress extra) is not installed")

RC = """RC with many steps
V1 in 0 SIN(0 1 50)
R1 in out 1k
C1 out 0 1u
.TRAN 10u 0.02 0 10u
.END
"""


@pytest.fixture
def netlist(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "rc.cir"
    path.write_text(RC)
    return path


def test_progress_forced(netlist, capsys):
    assert main(["run", str(netlist), "--progress"]) == 0
    err = capsys.readouterr().err
    assert "tran" in err and "%|" in err and "steps" in err
    assert "100%" in err  # the bar is closed at the end
    assert ", ," not in err and ", ]" not in err  # no empty postfix fields


def test_no_progress_when_stderr_is_not_a_terminal(netlist, capsys):
    assert main(["run", str(netlist)]) == 0
    err = capsys.readouterr().err
    assert "%|" not in err
    assert "simulated in" in err  # the one-line summary still comes


def test_quiet_silences_progress_and_summary(netlist, capsys):
    assert main(["run", str(netlist), "--progress", "-q"]) == 0
    assert capsys.readouterr().err == ""
