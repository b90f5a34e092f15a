"""`circsim hemo` on waveform files: circsim CSV and a PSPICE Probe-style text export of
someone else's run (the scipy reproduction of Simaan 2009), checked against the published
numbers; role directives; input-kind detection; plots; clean errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hemo_synth import make_beats

from circsim.cli import main
from circsim.commands.hemo import is_netlist
from circsim.errors import NetlistError
from circsim.hemo import KEYS, roles_from_annotations
from circsim.results.csv_io import write_csv

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "cardio"))

FLAGS = [
    "--lv-pressure",
    "V(lv)",
    "--lv-volume",
    "V(vol)",
    "--aortic-pressure",
    "V(ao)",
    "--aortic-flow",
    "I(vao)",
    "--mitral-flow",
    "I(vmi)",
]


def run_cli(capsys, *argv):
    code = main(["hemo", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_from_circsim_csv(tmp_path, capsys):
    path = tmp_path / "run.csv"
    write_csv(make_beats([130.0] * 11, [70.0] * 10), path)
    code, out, _ = run_cli(capsys, str(path), "--json", *FLAGS)
    assert code == 0
    d = json.loads(out)
    assert list(d) == list(KEYS)
    assert d["heart_rate_bpm"] == pytest.approx(75.0)
    assert d["stroke_volume_ml"] == pytest.approx(70.0, rel=2e-4)
    assert d["pump_flow_l_min"] is None
    assert d["beats_analyzed"] == 4


def test_table_and_per_beat(tmp_path, capsys):
    path = tmp_path / "run.csv"
    write_csv(make_beats([130.0] * 11, [70.0] * 10), path)
    code, out, _ = run_cli(capsys, str(path), "--beats", "3", "--per-beat", *FLAGS)
    assert code == 0
    assert "cardiac output" in out and "5.250" in out
    assert "pump flow" in out
    assert len([ln for ln in out.splitlines() if ln.strip().startswith(("1 ", "2 ", "3 "))]) == 3


def _probe_export(res, path: Path) -> None:
    """A PSPICE Probe text export: tab-separated, upper-case names, 3-digit exponents."""
    names = ["V(LV)", "V(VOL)", "V(AO)", "I(V_AO)", "I(V_MI)", "V(LA)"]
    src = ["V(lv)", "V(vol)", "V(ao)", "I(vao)", "I(vmi)", "V(la)"]
    with open(path, "w", newline="") as fh:
        fh.write("Time\t" + "\t".join(names) + "\r\n")
        for i, t in enumerate(res.time):
            vals = [t] + [res[s][i] for s in src]
            fh.write(
                "\t".join(f"{v:.6E}".replace("E+0", "E+00").replace("E-0", "E-00") for v in vals)
                + "\r\n"
            )


def test_pspice_export_of_an_independent_run_gives_the_published_hemodynamics(tmp_path, capsys):
    from cardio_ref import Params, simulate

    res = simulate(Params(), 16.0, dt_out=5e-4)  # Simaan 2009 normal heart
    path = tmp_path / "simaan.txt"
    _probe_export(res, path)
    code, out, err = run_cli(
        capsys,
        str(path),
        "--json",
        "--lv-pressure",
        "V(LV)",
        "--lv-volume",
        "V(VOL)",
        "--aortic-pressure",
        "V(AO)",
        "--aortic-flow",
        "I(V_AO)",
        "--mitral-flow",
        "I(V_MI)",
        "--atrial-pressure",
        "V(LA)",
    )
    assert code == 0, err
    d = json.loads(out)
    # Simaan et al. 2009: CO 5.21 L/min, SV 69.5 mL, 117/77 mmHg (MAP 99) at 75 bpm
    assert d["heart_rate_bpm"] == pytest.approx(75.0, rel=1e-3)
    assert d["cardiac_output_l_min"] == pytest.approx(5.21, rel=0.01)
    assert d["stroke_volume_ml"] == pytest.approx(69.5, rel=0.01)
    assert d["aortic_systolic_mmhg"] == pytest.approx(117.0, rel=0.03)
    assert d["aortic_diastolic_mmhg"] == pytest.approx(77.0, rel=0.03)
    assert d["aortic_mean_mmhg"] == pytest.approx(99.0, rel=0.02)
    # and the same as the volume change the run itself integrated
    assert d["lv_edv_ml"] - d["lv_esv_ml"] == pytest.approx(d["stroke_volume_ml"], rel=2e-3)


def test_plot_writes_a_png(tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="matplotlib (the plot extra) is not installed")
    path = tmp_path / "run.csv"
    write_csv(make_beats([130.0] * 11, [70.0] * 10), path)
    png = tmp_path / "pv.png"
    code, _, err = run_cli(capsys, str(path), "--plot", str(png), *FLAGS)
    assert code == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {png.resolve()}" in err  # says where the file went


def test_plot_draws_both_pv_loops_of_the_full_circulation(tmp_path, capsys, monkeypatch):
    pytest.importorskip("matplotlib", reason="matplotlib (the plot extra) is not installed")
    from matplotlib.figure import Figure

    drawn = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: drawn.append(fig))
    netlist = Path(__file__).resolve().parents[2] / "netlists" / "circulation.cir"
    code, _, err = run_cli(capsys, str(netlist), "--plot", str(tmp_path / "pv.png"))
    assert code == 0, err
    ax_pv = drawn[0].axes[0]
    loops = dict(zip(*reversed(ax_pv.get_legend_handles_labels()), strict=True))
    assert set(loops) == {"LV", "RV"}
    # each loop is its own ventricle's: the RV's pressures stay below the LV's
    lv_p, rv_p = (np.max(loops[k].get_ydata()) for k in ("LV", "RV"))
    assert 90 < lv_p < 140 and 15 < rv_p < 30


def test_no_roles_and_bad_signal_are_usage_errors(tmp_path, capsys):
    path = tmp_path / "run.csv"
    write_csv(make_beats([130.0] * 5, [70.0] * 4), path)
    code, _, err = run_cli(capsys, str(path))
    assert code == 2 and "no hemodynamic roles" in err
    code, _, err = run_cli(capsys, str(path), "--lv-pressure", "V(nothere)")
    assert code == 2 and "no signal" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, str(tmp_path / "missing.csv"))
    assert code == 2 and "no such file" in err


def test_role_directives():
    ann = [("role", "lv_pressure V(lv)"), ("units", "mmHg"), ("role", "aortic_flow I(V_AO)")]
    assert roles_from_annotations(ann, "x.cir") == {
        "lv_pressure": "V(lv)",
        "aortic_flow": "I(V_AO)",
    }
    with pytest.raises(NetlistError, match="unknown role"):
        roles_from_annotations([("role", "lv_presure V(lv)")], "x.cir")
    with pytest.raises(NetlistError, match="expected"):
        roles_from_annotations([("role", "lv_pressure")], "x.cir")


def test_input_kind_detection(tmp_path):
    net = tmp_path / "model.txt"
    net.write_text("a title\nR1 1 0 1\n.tran 1m 1\n.end\n")
    wav = tmp_path / "wave.txt"
    wav.write_text("Time\tV(1)\n0\t1\n1\t2\n")
    assert is_netlist(net)
    assert not is_netlist(wav)
    assert is_netlist(Path("netlists/cardiovascular.cir"))
    assert not is_netlist(Path("x.csv"))


def test_shipped_netlists_declare_valid_roles():
    from circsim.elaborate import load

    root = Path(__file__).resolve().parents[2] / "netlists"
    for path in sorted(root.glob("*.cir")):
        roles = roles_from_annotations(load(str(path)).annotations, str(path))
        assert {"lv_pressure", "lv_volume", "aortic_pressure", "aortic_flow"} <= set(roles), path
        assert np.all([s.strip() for s in roles.values()])


def test_netlist_input_runs_it_and_stepped_runs_give_one_report_each(tmp_path, capsys):
    root = Path(__file__).resolve().parents[2] / "netlists"
    text = (root / "heart_failure.cir").read_text()
    text = text.replace('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{root / "lib" / "cardio.lib"}"')
    text = text.replace(".PARAM TSTOP=8", ".PARAM TSTOP=3.2\n.STEP PARAM RS LIST 0.8 1.2")
    path = tmp_path / "hf_step.cir"
    path.write_text(text)
    code, out, err = run_cli(capsys, str(path), "--json", "--beats", "1")
    assert code == 0, err
    runs = json.loads(out)
    assert [r["params"]["rs"] for r in runs] == [0.8, 1.2]
    assert all(set(KEYS) <= set(r) for r in runs)
    # more afterload: higher pressure, smaller stroke volume
    assert runs[1]["aortic_mean_mmhg"] > runs[0]["aortic_mean_mmhg"]
    assert runs[1]["stroke_volume_ml"] < runs[0]["stroke_volume_ml"]
    code, out, _ = run_cli(capsys, str(path), "--beats", "1")
    assert code == 0 and "run 1 (rs=0.8)" in out and "run 2 (rs=1.2)" in out


def test_param_overrides_reach_the_netlist_and_are_refused_for_waveforms(tmp_path, capsys):
    root = Path(__file__).resolve().parents[2] / "netlists"
    code, out, err = run_cli(
        capsys, str(root / "heart_failure.cir"), "--json", "--param", "TSTOP=2.5"
    )
    assert code == 0, err
    d = json.loads(out)
    assert d["beats_analyzed"] == 1  # 3 beats simulated: 2 complete, the first half dropped
    assert d["cardiac_output_l_min"] == pytest.approx(2.56, rel=0.02)
    code, _, err = run_cli(capsys, str(root / "heart_failure.cir"), "--param", "NOPE=1")
    assert code == 1 and "nope" in err.lower()
    path = tmp_path / "run.csv"
    write_csv(make_beats([130.0] * 5, [70.0] * 4), path)
    code, _, err = run_cli(capsys, str(path), "--param", "RS=1", *FLAGS)
    assert code == 2 and "netlist INPUT" in err


def test_netlist_flag_gives_a_run_outputs_roles(tmp_path, capsys):
    """`hemo run.csv --netlist model.cir` takes the roles from the netlist's role lines and
    gives what `hemo model.cir` gives for the same run."""
    root = Path(__file__).resolve().parents[2] / "netlists"
    model = root / "heart_failure.cir"
    csv = tmp_path / "hf.csv"
    assert main(["run", str(model), "-o", str(csv), "-q", "--param", "TSTOP=2.5"]) == 0
    capsys.readouterr()
    code, out, err = run_cli(capsys, str(csv), "--json", "--netlist", str(model))
    assert code == 0, err
    from_csv = json.loads(out)
    code, out, _ = run_cli(capsys, str(model), "--json", "--param", "TSTOP=2.5")
    from_netlist = json.loads(out)
    for key in ("cardiac_output_l_min", "stroke_volume_ml", "aortic_mean_mmhg"):
        assert from_csv[key] == pytest.approx(from_netlist[key], rel=1e-9), key
    code, _, err = run_cli(capsys, str(model), "--netlist", str(model))
    assert code == 2 and "waveform INPUT" in err
    code, _, err = run_cli(capsys, str(csv), "--netlist", str(tmp_path / "none.cir"))
    assert code == 2 and "no such file" in err


def test_window_flag_reads_a_span_and_refuses_a_bad_one(tmp_path, capsys):
    path = tmp_path / "run.csv"
    write_csv(make_beats([130.0] * 21, [60.0] * 10 + [80.0] * 10), path)
    code, out, _ = run_cli(capsys, str(path), "--json", "--window", "0:8", *FLAGS)
    assert code == 0
    assert json.loads(out)["stroke_volume_ml"] == pytest.approx(60.0, rel=1e-4)  # CSV digits
    with pytest.raises(SystemExit):
        run_cli(capsys, str(path), "--window", "8", *FLAGS)
    assert "expected T0:T1" in capsys.readouterr().err
