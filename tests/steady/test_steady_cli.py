"""`circsim steady`: the JSON keys, the written beat and `.IC` file, and the exits of a
failure, of an autonomous period on a netlist without a cardiac phase and of bad usage
(no traceback)."""

import json
from pathlib import Path

import numpy as np

from circsim import read
from circsim.cli import main

NETLISTS = Path(__file__).resolve().parents[2] / "netlists"
LVAD = str(NETLISTS / "lvad.cir")


def test_json_beat_and_ic(tmp_path, capsys):
    beat, ic = tmp_path / "beat.csv", tmp_path / "lvad.ic"
    assert main(["steady", LVAD, "--json", "-o", str(beat), "--ic", str(ic), "-q"]) == 0
    out = json.loads(capsys.readouterr().out)
    from circsim.hemo import KEYS

    for key in (*KEYS, "period_s", "shooting_iterations", "beats_of_work", "residual"):
        assert key in out
    assert out["period_s"] == 0.8 and out["residual"] < 1e-6
    assert out["cardiac_output_l_min"] > 1 and out["pump_flow_l_min"] > 1
    r = read(beat)
    assert r.time[0] == 0 and abs(r.time[-1] - 0.8) < 1e-12
    v = np.asarray(r["V(vol)"])
    assert abs(v[-1] - v[0]) / np.max(np.abs(v)) < 1e-6  # the written beat is periodic
    text = ic.read_text()
    assert ".IC V(vol)=" in text
    assert "own IC= wins" in text  # the library's elements carry IC= of their own


def test_failure_exit_and_message(capsys):
    rc = main(["steady", LVAD, "--max-beats", "1", "--fallback-beats", "0", "--tol", "1e-15"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "steady state not converged" in err and "residual per state" in err
    assert "Traceback" not in err


def test_autonomous_period_needs_a_cardiac_phase(capsys):
    assert main(["steady", LVAD, "--period", "auto"]) == 2  # usage
    err = capsys.readouterr().err
    assert "--period auto needs a cardiac phase" in err and "Traceback" not in err


def test_bad_usage(capsys):
    assert main(["steady", LVAD, "--period", "abc"]) == 2  # usage
    assert "--period" in capsys.readouterr().err
    assert main(["steady", LVAD, "--tol", "0"]) == 2
