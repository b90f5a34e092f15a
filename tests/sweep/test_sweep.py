"""`circsim sweep` on a tiny RC netlist: one row per run with the closed-form charge, failed
runs recorded with their error, up-front refusals, incremental writing, interruption and
resume (skipping runs already ok, re-running failed ones, refusing another sweep's table),
and Parquet output."""

from __future__ import annotations

import math
import sys

import pytest
from sweep_helpers import TSTOP, rc_netlist, read_table, without_wall_time

from circsim import sweep as sw
from circsim.cli import main
from circsim.errors import UsageError


def _run(capsys, *argv) -> tuple[int, str]:
    rc = main(["sweep", *map(str, argv)])
    return rc, capsys.readouterr().err


def test_grid_rows_follow_the_closed_form_and_record_failures(tmp_path, capsys):
    net = rc_netlist(tmp_path)
    out = tmp_path / "t.csv"
    rc, err = _run(capsys, net, "--grid", "R=0:2k:3", "--grid", "C=1u:2u:2", "-o", out)
    assert rc == 0, err
    assert "6 runs (4 ok, 2 failed)" in err
    rows = read_table(out)
    assert list(rows[0]) == [
        "run", "R", "C", "status", "error", "wall_time_s", "steps",
        "V(in):final", "V(in):min", "V(in):max", "V(out):final", "V(out):min", "V(out):max",
        "I(v1):final", "I(v1):min", "I(v1):max",
    ]  # fmt: skip
    assert [int(r["run"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    for r in rows:
        R, C = float(r["R"]), float(r["C"])
        assert float(r["wall_time_s"]) > 0
        if R == 0:  # a zero resistance is refused by the elaborator: recorded, not lost
            assert r["status"] == "error"
            assert "resistance is zero" in r["error"] and "rc.cir:4:1" in r["error"]
            assert r["V(out):final"] == "" and r["steps"] == ""
            continue
        assert r["status"] == "ok" and r["error"] == ""
        assert int(r["steps"]) > 10
        exact = 1 - math.exp(-TSTOP / (R * C))
        assert float(r["V(out):final"]) == pytest.approx(exact, rel=1e-3)
        assert float(r["V(out):min"]) == pytest.approx(0.0, abs=1e-9)
        assert float(r["V(out):max"]) == pytest.approx(exact, rel=1e-3)
        # the charging current starts at VIN/R and the source delivers it (I(v1) < 0)
        assert float(r["I(v1):min"]) == pytest.approx(-1 / R, rel=1e-2)


def test_signal_choice_and_fixed_params(tmp_path, capsys):
    net = rc_netlist(tmp_path)
    out = tmp_path / "t.csv"
    rc, err = _run(
        capsys, net, "--sample", "R=500:2k", "--n", "4", "--signal", "v(out)",
        "--param", "VIN=2", "-o", out,
    )  # fmt: skip
    assert rc == 0, err
    rows = read_table(out)
    assert [k for k in rows[0] if ":" in k] == ["V(out):final", "V(out):min", "V(out):max"]
    for r in rows:
        exact = 2 * (1 - math.exp(-TSTOP / (float(r["R"]) * 1e-6)))
        assert float(r["V(out):final"]) == pytest.approx(exact, rel=1e-3)
        assert 500 <= float(r["R"]) <= 2000


@pytest.mark.parametrize(
    "extra, message, code",
    [
        (["--grid", "NOPE=1:2:2"], "--grid nope: no such .PARAM", 1),
        (["--sample", "NOPE=1:2", "--n", "2"], "--sample nope: no such .PARAM", 1),
        (["--grid", "R=1k:2k:2", "--param", "ZZ=1"], "--param zz: no such .PARAM", 1),
        (["--grid", "R=1k:2k:2", "--param", "r=3"], "also swept", 2),
        (["--grid", "R=1k:2k:2", "--signal", "V(nowhere)"], "nowhere", 1),
        (["--grid", "R=1k:2k:2", "--hemo"], "needs hemodynamic roles", 2),
        (["--grid", "R=1k:2k:2", "--workers", "0"], "at least 1", 2),
        (["--grid", "R=1k:2k:2", "--workers", "2", "--dask", "tcp://127.0.0.1:1"], "not both", 2),
        (["--grid", "R=1k:2k:2", "--beats", "2"], "with --hemo", 2),
    ],
)
def test_refused_before_any_run(tmp_path, capsys, extra, message, code):
    net = rc_netlist(tmp_path)
    out = tmp_path / "t.csv"
    rc, err = _run(capsys, net, *extra, "-o", out)
    assert rc == code and message in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_bad_output_extension_and_missing_model(tmp_path, capsys):
    net = rc_netlist(tmp_path)
    rc, err = _run(capsys, net, "--grid", "R=1k:2k:2", "-o", tmp_path / "t.xlsx")
    assert rc == 2 and ".csv or .parquet" in err
    rc, err = _run(capsys, tmp_path / "none.cir", "--grid", "R=1k:2k:2", "-o", tmp_path / "t.csv")
    assert rc == 2 and "no such file" in err


def test_quiet_says_only_what_failed(tmp_path, capsys, monkeypatch):
    # -q as run -q: no note, progress or summary, on a terminal too; a failed run is still said
    net = rc_netlist(tmp_path)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    loud, quiet = tmp_path / "loud.csv", tmp_path / "quiet.csv"
    rc, err = _run(capsys, net, "--grid", "R=0:2k:3", "-o", loud)
    assert rc == 0 and "3 runs (2 ok, 1 failed)" in err and "\rcircsim sweep: " in err, err
    rc, err = _run(capsys, net, "--grid", "R=0:2k:3", "-o", quiet, "-q")
    assert rc == 0
    assert err == (
        "circsim sweep: 1 failed run(s) have status 'error' and their message in the table; "
        "--resume runs them again\n"
    )
    assert without_wall_time(read_table(quiet)) == without_wall_time(read_table(loud))
    rc, err = _run(capsys, net, "--sample", "R=500:2k", "--n", "3", "-o", quiet, "-q")
    assert (rc, err) == (0, "")  # not even the note that 3 is not a power of 2
    rc, err = _run(capsys, net, "--sample", "R=500:2k", "--n", "3", "-o", loud)
    assert "not a power of 2" in err


def test_stepped_netlist_is_refused(tmp_path, capsys):
    net = tmp_path / "step.cir"
    net.write_text(
        rc_netlist(tmp_path).read_text().replace(".END", ".STEP PARAM C LIST 1u 2u\n.END")
    )
    rc, err = _run(capsys, net, "--grid", "R=1k:2k:2", "-o", tmp_path / "t.csv")
    assert rc == 1 and "not supported yet" in err and ".STEP" in err


def _job_and_runs(tmp_path, n=6):
    net = rc_netlist(tmp_path)
    runs = sw.plan(sw.grid_points({"R": sw.linspace_axis(0.0, 2000.0, n)}))
    return sw.prepare(net, {}, runs[0].params, signals=["V(out)"]), runs


class _Stop(Exception):
    pass


def test_interrupted_sweep_keeps_finished_rows_and_resume_completes_it(tmp_path):
    job, runs = _job_and_runs(tmp_path)
    full = tmp_path / "full.csv"
    sw.sweep(job, runs, full)
    out = tmp_path / "t.csv"

    def stop_after_3(row, summary):
        # what finished is already on disk, flushed, before the next run starts
        assert len(read_table(out)) == summary.ok + summary.failed
        if summary.ok + summary.failed == 3:
            raise _Stop

    with pytest.raises(_Stop):
        sw.sweep(job, runs, out, on_row=stop_after_3)
    kept = read_table(out)
    assert [r["run"] for r in kept] == ["1", "2", "3"]
    assert kept[0]["status"] == "error"  # R = 0

    summary = sw.sweep(job, runs, out, resume=True)
    # runs 2 and 3 were ok and are skipped; the failed run 1 runs again (and fails again)
    assert (summary.planned, summary.skipped, summary.ok, summary.failed) == (6, 2, 3, 1)
    final = read_table(out)
    assert [r["run"] for r in final] == [str(i) for i in range(1, 7)]  # one row per run
    assert without_wall_time(final) == without_wall_time(read_table(full))
    # the skipped runs were not run again: their rows are the first sweep's
    assert [r["wall_time_s"] for r in final[1:3]] == [r["wall_time_s"] for r in kept[1:3]]


def test_resume_after_a_torn_last_record(tmp_path):
    job, runs = _job_and_runs(tmp_path, 3)
    out = tmp_path / "t.csv"
    sw.sweep(job, runs, out)
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:3]) + lines[3][:9])  # killed while writing run 3
    summary = sw.sweep(job, runs, out, resume=True)
    # run 2 is kept; run 1 (R=0) fails again and run 3, torn, runs again
    assert (summary.skipped, summary.ok, summary.failed) == (1, 1, 1)
    rows = read_table(out)
    assert [r["run"] for r in rows] == ["1", "2", "3"]
    assert rows[2]["status"] == "ok"


def test_resume_refuses_another_sweeps_table(tmp_path):
    job, runs = _job_and_runs(tmp_path, 3)
    out = tmp_path / "t.csv"
    sw.sweep(job, runs, out)
    other = sw.plan(sw.grid_points({"R": sw.linspace_axis(0.0, 3000.0, 3)}))
    with pytest.raises(UsageError, match="run 2 has R=1000.0, this sweep's run 2 has R=1500.0"):
        sw.sweep(job, other, out, resume=True)
    renamed = sw.plan(sw.grid_points({"C": [1e-6, 2e-6, 3e-6]}))
    with pytest.raises(UsageError, match="not the same sweep"):
        sw.sweep(job, renamed, out, resume=True)
    smaller = sw.plan(sw.grid_points({"R": sw.linspace_axis(0.0, 1000.0, 2)}))
    with pytest.raises(UsageError, match="this sweep has runs 1..2"):
        sw.sweep(job, smaller, out, resume=True)


def test_resume_on_the_command_line_without_a_table_starts_fresh(tmp_path, capsys):
    net = rc_netlist(tmp_path)
    out = tmp_path / "t.csv"
    rc, err = _run(capsys, net, "--grid", "R=1k:2k:2", "-o", out, "--resume")
    assert rc == 0 and "2 runs (2 ok, 0 failed)" in err
    rc, err = _run(capsys, net, "--grid", "R=1k:2k:2", "-o", out, "--resume")
    assert rc == 0 and "2 runs (0 ok, 0 failed, 2 already done)" in err
    assert len(read_table(out)) == 2


def test_parquet_table_matches_csv_and_resumes(tmp_path):
    pd = pytest.importorskip("pandas", reason="pandas is not installed (circsim[parquet])")
    pytest.importorskip(
        "pyarrow", reason="pyarrow is not installed (pip install 'circsim[parquet]'; CI has it)"
    )
    job, runs = _job_and_runs(tmp_path, 4)
    csv_out, pq_out = tmp_path / "t.csv", tmp_path / "t.parquet"
    sw.sweep(job, runs, csv_out)
    sw.sweep(job, runs, pq_out)
    assert not (tmp_path / "t.parquet.partial.csv").exists()
    df = pd.read_parquet(pq_out)
    ref = pd.read_csv(csv_out)
    assert list(df.columns) == list(ref.columns)
    assert list(df["run"]) == [1, 2, 3, 4] and str(df["run"].dtype) == "Int64"
    assert list(df["status"]) == ["error", "ok", "ok", "ok"]
    assert "resistance is zero" in df["error"][0] and pd.isna(df["error"][1])
    for col in ("R", "V(out):final", "V(out):max"):
        assert df[col].tolist()[1:] == ref[col].tolist()[1:]
    summary = sw.sweep(job, runs, pq_out, resume=True)
    assert summary.skipped == 3 and summary.failed == 1
    again = pd.read_parquet(pq_out)
    assert again.drop(columns="wall_time_s").equals(df.drop(columns="wall_time_s"))


def test_parquet_refused_without_pyarrow(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    net = rc_netlist(tmp_path)
    rc, err = _run(capsys, net, "--grid", "R=1k:2k:2", "-o", tmp_path / "t.parquet")
    assert rc == 2 and "pip install 'circsim[parquet]'" in err
    assert not list(tmp_path.glob("t.parquet*"))


def test_dask_refused_without_distributed(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    net = rc_netlist(tmp_path)
    rc, err = _run(
        capsys, net, "--grid", "R=1k:2k:2", "-o", tmp_path / "t.csv", "--dask", "tcp://x:1"
    )
    assert rc == 2 and "pip install 'circsim[dask]'" in err


def test_probed_signals_are_the_default_summary(tmp_path, capsys):
    net = tmp_path / "probe.cir"
    net.write_text(rc_netlist(tmp_path).read_text().replace(".END", ".PROBE V(out)\n.END"))
    out = tmp_path / "t.csv"
    rc, err = _run(capsys, net, "--grid", "R=1k:2k:2", "-o", out)
    assert rc == 0, err
    assert [k for k in read_table(out)[0] if ":" in k] == [
        "V(out):final",
        "V(out):min",
        "V(out):max",
    ]
