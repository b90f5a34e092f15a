"""Progress on stderr for `circsim run`, of the transient and of a stepped run's CSV written
when every variant is done: forced with --progress even when stderr is not a terminal,
absent by default when it is not, and silenced by -q; the CSV writer tells its progress in
rows. The bar is tqdm's (a base dependency); without tqdm these tests skip."""

from __future__ import annotations

import re

import pytest

from circsim.cli import main

pytest.importorskip("tqdm", reason="tqdm (a base dependency) is not installed")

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


STEPPED = """RC stepped, written when every run is done
.PARAM R=1k
V1 in 0 SIN(0 1 50)
R1 in out {R}
C1 out 0 1u
.TRAN 10u 0.02 0 10u
.STEP PARAM R LIST 1k 2k 3k
.END
"""


def test_a_stepped_csv_shows_its_writing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.cir").write_text(STEPPED)
    assert main(["run", "s.cir", "-o", "s.csv", "--progress"]) == 0
    err = capsys.readouterr().err
    rows = sum(1 for _ in open(tmp_path / "s.csv")) - 1  # the header
    assert rows > 3 * 2000
    # the bar counts the file's rows, to the last one
    shown = re.findall(r"writing s\.csv +(\d+)%\|[^|]*\| (\S+)/(\S+) rows", err)
    assert shown and shown[-1][0] == "100" and shown[-1][1] == shown[-1][2], err
    assert main(["run", "s.cir", "-o", "q.csv"]) == 0  # not a terminal: no bar
    assert "writing" not in capsys.readouterr().err
    assert main(["run", "s.cir", "-o", "q.csv", "--progress", "-q"]) == 0
    assert capsys.readouterr().err == ""


def test_the_csv_writer_tells_every_row_it_writes(tmp_path, monkeypatch):
    import numpy as np

    from circsim.results import floattext
    from circsim.results.csv_io import write_csv
    from circsim.results.waveforms import Result

    monkeypatch.setattr(floattext, "BUFFER_BYTES", 4096)  # many pieces
    t = np.linspace(0.0, 1.0, 5001)
    runs = [
        Result(time=t[: 5001 - k], signals={"V(a)": np.sin(t[: 5001 - k]) * (k + 1)},
               analysis="tran", params={"R": float(k)})
        for k in range(3)
    ]  # fmt: skip
    stepped = Result(time=t, signals=runs[0].signals, analysis="tran", runs=runs)
    for result, total in ((runs[0], 5001), (stepped, 5001 + 5000 + 4999)):
        calls: list[tuple[int, int]] = []
        write_csv(result, tmp_path / "p.csv", lambda done, n, told=calls: told.append((done, n)))
        write_csv(result, tmp_path / "plain.csv")
        assert (tmp_path / "p.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()
        assert len(calls) > 3 and {n for _, n in calls} == {total}
        done = [d for d, _ in calls]
        assert done == sorted(set(done)) and done[-1] == total


@pytest.mark.parametrize("fmt", ["raw", "rawbin"])
def test_a_raw_file_shows_its_writing_as_a_csv_does(netlist, capsys, fmt):
    """A raw file is assembled when the run is done (its header needs the point count):
    that write has a bar of its own, counted in points, as the stepped CSV's rows."""
    from circsim.results.readers import read

    assert main(["run", str(netlist), "-o", "rc.raw", "--format", fmt, "--progress"]) == 0
    err = capsys.readouterr().err
    points = len(read(netlist.parent / "rc.raw").time)
    shown = re.findall(r"writing rc\.raw +(\d+)%\|[^|]*\| (\S+)/(\S+) rows", err)
    assert shown and shown[-1][0] == "100" and shown[-1][1] == shown[-1][2], err
    assert shown[-1][2] == f"{points / 1000:.2f}k"  # tqdm's count: every point of the file
    assert main(["run", str(netlist), "-o", "q.raw", "--format", fmt]) == 0  # no terminal
    assert "writing" not in capsys.readouterr().err
    assert main(["run", str(netlist), "-o", "q.raw", "--progress", "-q"]) == 0
    assert capsys.readouterr().err == ""


def test_a_stepped_raw_file_shows_its_writing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.cir").write_text(STEPPED)
    assert main(["run", "s.cir", "-o", "s.raw", "--progress"]) == 0
    err = capsys.readouterr().err
    shown = re.findall(r"writing s\.raw +(\d+)%\|[^|]*\| (\S+)/(\S+) rows", err)
    assert shown and shown[-1][0] == "100" and shown[-1][1] == shown[-1][2], err


def test_the_raw_writer_tells_every_point_and_writes_the_same_file(tmp_path, monkeypatch):
    import numpy as np

    from circsim.results import raw_io
    from circsim.results.waveforms import Result

    monkeypatch.setattr(raw_io, "_ASCII_BLOCK", 700)  # many blocks
    # the header's Date is the clock's second: two writes may straddle one (CI, 2026-12-18)
    monkeypatch.setattr(raw_io._time, "strftime", lambda fmt: "Fri Dec 18 19:09:09  2026")
    t = np.linspace(0.0, 1.0, 5001)
    r = Result(time=t, signals={"V(a)": np.sin(t)}, analysis="tran")
    for binary in (False, True):
        calls: list[tuple[int, int]] = []
        raw_io.write_raw(r, tmp_path / "p.raw", binary, lambda d, n, c=calls: c.append((d, n)))
        raw_io.write_raw(r, tmp_path / "plain.raw", binary)
        assert (tmp_path / "p.raw").read_bytes() == (tmp_path / "plain.raw").read_bytes()
        assert calls[-1] == (5001, 5001) and {n for _, n in calls} == {5001}
        assert len(calls) == (1 if binary else 8)
