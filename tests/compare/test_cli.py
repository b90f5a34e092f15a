"""`circsim compare` end to end through `circsim.cli.main`: foreign exports of the RC step
(PSPICE CSDF, LTspice text, ngspice raw) are accepted against circsim-written files of the
closed-form answer, a 3 %-off export is rejected naming the signal, and bad input gives
exit 2 with a message, never a traceback."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from circsim.cli import main
from circsim.results.csv_io import write_csv
from circsim.results.raw_io import write_raw
from circsim.results.waveforms import Result

DATA = Path(__file__).parent.parent / "readers" / "data"


def rc_result(r: float = 1e3, n: int = 400, tstop: float = 5e-3, rise: float = 1e-9) -> Result:
    """The closed-form RC step as simulators print it: the bias point (all zero) at t=0,
    the source at 1 V from t=rise (the end of the PULSE edge; rise=0: on from t=0)."""
    t = np.concatenate([[0.0], rise + np.geomspace(1e-7, tstop - rise, n)])
    if rise:
        t = np.insert(t, 1, rise)
    v = 1.0 - np.exp(-np.maximum(t - rise, 0) / (r * 1e-6))
    vin = np.where(t >= rise, 1.0, 0.0) if rise else np.ones_like(t)
    i = (vin - v) / r
    return Result(time=t, signals={"V(in)": vin, "V(out)": v, "I(R1)": i, "I(V1)": -i})


@pytest.fixture
def circsim_csv(tmp_path):
    p = tmp_path / "circsim.csv"
    write_csv(rc_result(), p)
    return p


@pytest.mark.parametrize(
    "foreign", ["pspice_rc.csd", "pspice_rc.out", "ltspice_rc.txt", "probe_rc.csv", "xyce_rc.prn"]
)
def test_foreign_exports_accepted(circsim_csv, foreign, capsys):
    code = main(["compare", str(DATA / foreign), str(circsim_csv)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "within tolerance" in out


def test_stepped_exports_accepted_run_by_run(tmp_path, capsys):
    runs = [rc_result(r) for r in (1e3, 2e3)]
    for run, r in zip(runs, (1e3, 2e3), strict=True):
        run.params = {"R": r}
    p = tmp_path / "stepped.csv"
    write_csv(Result(time=runs[0].time, signals=dict(runs[0].signals), runs=runs), p)
    for foreign in ("ltspice_rc_stepped.txt", "pspice_stepped.csd"):
        assert main(["compare", str(DATA / foreign), str(p)]) == 0, capsys.readouterr().out
    assert "[run 2]" in capsys.readouterr().out


def _scaled_copy(src: Path, dst: Path, column: int, factor: float) -> None:
    """A Probe-style export with one column scaled (a foreign file 3 % off)."""
    lines = src.read_bytes().decode("utf-8-sig").splitlines()
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        cells[column] = repr(float(cells[column]) * factor)
        out.append(",".join(cells))
    dst.write_text("\n".join(out) + "\n")


def test_three_percent_off_rejected_naming_the_signal(tmp_path, circsim_csv, capsys):
    bad = tmp_path / "probe_off.csv"
    _scaled_copy(DATA / "probe_rc.csv", bad, 1, 1.03)  # V(alias(OUT))
    code = main(["compare", str(bad), str(circsim_csv)])
    out = capsys.readouterr().out
    assert code == 1
    assert "FAIL: V(alias(OUT))" in out
    assert "FAIL: I(V_V1)" not in out


def test_json_report(circsim_csv, capsys):
    code = main(
        [
            "compare",
            str(DATA / "pspice_rc.csd"),
            str(circsim_csv),
            "--json",
            "--signals",
            "V(OUT)",
            "I(V_V1)",
        ]
    )
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["passed"] is True and rep["failed"] == []
    assert [(s["name"], s["candidate"]) for s in rep["signals"]] == [
        ("V(OUT)", "V(out)"),
        ("I(V_V1)", "I(V1)"),
    ]
    assert set(rep["signals"][0]) >= {"rms", "nrms", "max_abs", "t_max", "norm", "lag"}


def test_options_window_tolerances_and_map(tmp_path, circsim_csv, capsys):
    ref = tmp_path / "ref.csv"
    res = rc_result()
    write_csv(Result(time=res.time, signals={"OUTPUT": res["V(out)"] * 1.03}), ref)
    args = ["compare", str(ref), str(circsim_csv), "--map", "OUTPUT=V(out)"]
    assert main(args) == 1
    assert main([*args, "--reltol", "0.04"]) == 0
    assert main([*args, "--window", "4.9m:", "--abstol", "0.05"]) == 0
    assert main([*args, "--window", "4.9m:"]) == 1
    capsys.readouterr()
    assert main([*args, "--window", "1m:2m", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["window"] == [1e-3, 2e-3]


@pytest.mark.parametrize(
    "extra,msg",
    [
        (["--window", "5:1"], "T1 must exceed T0"),
        (["--window", "abc"], "T0:T1"),
        (["--map", "nonsense"], "--map wants"),
        (["--reltol", "-1"], "non-negative"),
        (["--signals", "V(nothere)"], "no signal 'V(nothere)'"),
    ],
)
def test_usage_errors_exit_2(circsim_csv, extra, msg, capsys):
    assert main(["compare", str(DATA / "pspice_rc.csd"), str(circsim_csv), *extra]) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


def test_unreadable_files_exit_2(tmp_path, circsim_csv, capsys):
    junk = tmp_path / "junk.csd"
    junk.write_bytes(b"#H\nNODES='1'\n#N\n'V(A)'\n#C 0 1\n1.0:zz\n")
    for args in ([str(tmp_path / "missing.raw"), str(circsim_csv)], [str(circsim_csv), str(junk)]):
        assert main(["compare", *args]) == 2
        err = capsys.readouterr().err
        assert "error" in err and "Traceback" not in err
    assert "junk.csd:6" in err  # file and line of the bad pair


def test_no_arguments_is_usage(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["compare"])
    assert ei.value.code == 2


def test_plot_png(tmp_path, circsim_csv, capsys):
    pytest.importorskip("matplotlib", reason="--plot needs the plot extra")
    png = tmp_path / "diff.png"
    assert main(["compare", str(DATA / "pspice_rc.csd"), str(circsim_csv), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10000


def test_plot_axes_have_units_and_legends_beside_them(tmp_path, circsim_csv, monkeypatch):
    pytest.importorskip("matplotlib", reason="--plot needs the plot extra")
    from matplotlib.figure import Figure

    seen = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: seen.append(fig))
    args = ["compare", str(DATA / "pspice_rc.csd"), str(circsim_csv), "--plot", "x.png"]
    assert main(args) == 0
    (fig,) = seen
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels and all(label.endswith("(V)") or label.endswith("(A)") for label in labels)
    for ax in fig.axes[::2]:  # each overlay's legend sits outside its axes
        assert ax.get_legend()._bbox_to_anchor is not None


def test_plot_without_matplotlib_says_how_to_install(monkeypatch, circsim_csv, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code = main(
        [
            "compare",
            str(DATA / "pspice_rc.csd"),
            str(circsim_csv),
            "--plot",
            str(tmp_path / "x.png"),
        ]
    )
    assert code == 2
    assert "pip install 'circsim[plot]'" in capsys.readouterr().err


def test_genuine_ngspice_raw_accepted_and_scaled_one_rejected(tmp_path, capsys):
    if shutil.which("ngspice") is None:
        pytest.skip("ngspice not on PATH: no genuine ngspice rawfile to compare against")
    deck = tmp_path / "rc.cir"
    deck.write_text(
        "rc step\nV1 in 0 PULSE(0 1 0 1n 1n 1 2)\nR1 in out 1k\nC1 out 0 1u\n"
        f".tran 10u 5m\n.control\nrun\nwrite {tmp_path}/ng.raw v(out) i(v1)\n.endc\n.end\n"
    )
    subprocess.run(["ngspice", "-b", str(deck)], capture_output=True, timeout=60)
    ours = tmp_path / "ours.raw"
    write_raw(rc_result(), ours, binary=True)
    code = main(["compare", str(tmp_path / "ng.raw"), str(ours)])
    out = capsys.readouterr().out
    assert code == 0, out
    off = rc_result()
    off.signals["V(out)"] = off.signals["V(out)"] * 1.03
    write_raw(off, ours)
    assert main(["compare", str(tmp_path / "ng.raw"), str(ours)]) == 1
    out = capsys.readouterr().out
    assert "FAIL: v(out)" in out and "FAIL: i(v1)" not in out


def test_role_option_adds_hemodynamic_section(tmp_path, capsys):
    pytest.importorskip("circsim.hemo", reason="circsim.hemo not available")
    t = np.linspace(0, 4.0, 4001)
    ph = np.mod(t, 0.8) / 0.8
    p = 80 + 40 * np.exp(-(((ph - 0.25) / 0.12) ** 2))
    ref, cand = tmp_path / "ref.csv", tmp_path / "cand.csv"
    write_csv(Result(time=t, signals={"V(ao)": p}), ref)
    write_csv(Result(time=t, signals={"V(AO)": p + 0.01}), cand)
    code = main(["compare", str(ref), str(cand), "--role", "aortic_pressure=V(ao)", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0
    assert rep["hemo"], rep["notes"]
    assert main(["compare", str(ref), str(cand), "--role", "nonsense"]) == 2
