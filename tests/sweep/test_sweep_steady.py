"""`circsim sweep --steady`: each run reported at its periodic steady state. On a square-wave
driven RC the steady waveform's extremes are known in closed form for every R of the grid;
on a closed-loop netlist the steady beat's metrics equal the last beats of a long plain run
(the target of issue 15, to 1e-4); and the refusals made before any run."""

from __future__ import annotations

import math

import pytest
from sweep_helpers import REPO, read_table

from circsim import hemo, load, simulate
from circsim.cli import main
from circsim.steady import COST_KEYS

HR, TON, TR, C = 60000.0, 0.4e-3, 1e-9, 5e-6  # a 1 ms period
RC = f"""RC driven by a square wave of period 60/HR
.PARAM HR={HR:g} R=1k
V1 in 0 PULSE(0 1 0 {TR} {TR} {TON} {{60/HR}})
R1 in out {{R}}
C1 out 0 {C}
.OPTIONS RELTOL=1e-7
.TRAN 5u 1m UIC
.END
"""


def extremes(R: float) -> tuple[float, float]:
    """min and max of the periodic solution: low at the period's start, high after TON."""
    tau, T = R * C, 60 / HR
    a = math.exp(-(TON + TR) / tau)
    b = math.exp(-(T - TON - TR) / tau)
    low = (1 - a) * b / (1 - a * b)
    return low, 1 - (1 - low) * a


def test_steady_rows_follow_the_closed_form(tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    out = tmp_path / "t.csv"
    argv = ["sweep", str(net), "--grid", "R=500:2k:3", "--steady", "--signal", "V(out)"]
    assert main([*argv, "-o", str(out)]) == 0, capsys.readouterr().err
    rows = read_table(out)
    assert list(rows[0])[-len(COST_KEYS) :] == list(COST_KEYS)
    for r in rows:
        assert r["status"] == "ok", r["error"]
        low, high = extremes(float(r["R"]))
        assert float(r["V(out):min"]) == pytest.approx(low, rel=1e-4)
        assert float(r["V(out):max"]) == pytest.approx(high, rel=1e-4)
        assert float(r["period_s"]) == pytest.approx(60 / HR)
        assert float(r["residual"]) < 1e-6
        # plain beats from 0 V would need ~70 beats (decay exp(-T/tau) a beat) for 1e-6
        assert int(r["beats_of_work"]) <= 6


def test_steady_hemo_equals_a_long_plain_run(tmp_path, capsys):
    net = str(REPO / "netlists" / "hypertension.cir")
    out = tmp_path / "h.csv"
    argv = ["sweep", net, "--grid", "RS=1.2:1.2:1", "--hemo", "--steady", "-o", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    (row,) = read_table(out)
    assert row["status"] == "ok", row["error"]
    # the same netlist off its start (RS 1.2 instead of 1.6), 40 plain beats
    long = simulate(net, RS=1.2, TSTOP=32)
    roles = hemo.roles_from_annotations(load(net).annotations, net)
    plain = hemo.analyze(long, roles, beats=3)
    for key in ("aortic_mean_mmhg", "cardiac_output_l_min", "stroke_volume_ml", "lv_esv_ml"):
        assert float(row[key]) == pytest.approx(plain[key], rel=1e-4), key
    assert int(row["beats_of_work"]) <= 10


def test_steady_refusals(tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC.replace(f".PARAM HR={HR:g} R=1k", ".PARAM R=1k").replace("{60/HR}", "1m"))
    out = tmp_path / "t.csv"
    assert main(["sweep", str(net), "--grid", "R=1k:2k:2", "--steady", "-o", str(out)]) == 2
    assert "give --period T (seconds) or a .PARAM HR" in capsys.readouterr().err
    hyp = str(REPO / "netlists" / "hypertension.cir")
    argv = ["sweep", hyp, "--grid", "RS=1:2:2", "--hemo", "--steady"]
    assert main([*argv, "--beats", "2", "-o", str(out)]) == 2
    assert "--beats does not apply with --steady" in capsys.readouterr().err
    assert not out.exists()
