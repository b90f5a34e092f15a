"""`circsim sensitivity` against closed forms: local normalised sensitivities of a divider
(d log vout / d log R1 = −R1/(R1 + R2), …), and Sobol indices of circuits whose output is a
known function of uniform parameters: three sources in series (additive: S_i = w_i²/Σw²,
total = first) and X1 + X2·X3 (an interaction: first 3/4, 0, 0; total 3/4, 1/4, 1/4).

The Sobol tolerances are the estimator's own spread: over ten seeds of scipy's
sobol_indices on the same functions the largest error was 0.056 at these n (n = 128 for the
additive circuit, 256 for the product), so 0.06 holds for any seed, not just the one here."""

from __future__ import annotations

import json

import numpy as np
import pytest

import circsim
from circsim.cli import main

DIVIDER = """divider
.PARAM R1=1k R2=3k VIN=10
V1 in 0 {VIN}
R1 in out {R1}
R2 out 0 {R2}
.TRAN 1u 2u
.MEAS TRAN vout AVG V(out)
.MEAS TRAN iin AVG I(V1)
.END
"""
SERIES = """three sources in series: V(out) = X1 + X2 + X3
.PARAM X1=0.5 X2=1 X3=1.5
V1 a 0 {X1}
V2 b a {X2}
V3 out b {X3}
R1 out 0 1k
.TRAN 1u 2u
.MEAS TRAN f AVG V(out)
.END
"""
PRODUCT = """a behavioural source: V(out) = X1 + X2*X3
.PARAM X1=0.5 X2=0.5 X3=0.5
B1 out 0 V={X1 + X2*X3}
R1 out 0 1k
.TRAN 1u 2u
.MEAS TRAN f AVG V(out)
.END
"""


def _netlist(tmp_path, text, name):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_local_sensitivities_of_a_divider(tmp_path):
    net = _netlist(tmp_path, DIVIDER, "divider.cir")
    bounds = {"R1": (500, 2e3), "R2": (1e3, 5e3), "VIN": (5, 15)}
    s = circsim.sensitivity(net, bounds, ["vout", "iin"], sobol=False)
    r1, r2 = 1e3, 3e3
    want = np.array(
        [[-r1 / (r1 + r2), r1 / (r1 + r2), 1.0],  # vout = VIN·R2/(R1 + R2)
         [-r1 / (r1 + r2), -r2 / (r1 + r2), 1.0]]  # iin = −VIN/(R1 + R2)
    )  # fmt: skip
    assert np.allclose(s.local, want, rtol=1e-4, atol=1e-6)
    assert s.at_point["vout"] == pytest.approx(7.5)
    assert s.first_order is None and s.runs == 7  # the point and ±h for each parameter
    # at another point
    at = circsim.sensitivity(net, bounds, ["vout"], sobol=False, point={"R1": 3e3})
    assert at.local[0, 0] == pytest.approx(-0.5, rel=1e-4)


def test_sobol_of_an_additive_circuit(tmp_path):
    net = _netlist(tmp_path, SERIES, "series.cir")
    w = np.array([1.0, 2.0, 3.0])
    s = circsim.sensitivity(net, {"X1": (0, 1), "X2": (0, 2), "X3": (0, 3)}, ["f"],
                            local=False, n=128)  # fmt: skip
    exact = w**2 / np.sum(w**2)
    assert s.runs == 128 * 5
    assert np.max(np.abs(s.first_order[0] - exact)) < 0.06
    assert np.max(np.abs(s.total_order[0] - exact)) < 0.06
    low, high = s.first_order_ci[:, 0]
    assert np.all(low <= s.first_order[0]) and np.all(s.first_order[0] <= high)


@pytest.mark.slow
def test_sobol_sees_an_interaction(tmp_path):
    net = _netlist(tmp_path, PRODUCT, "product.cir")
    bounds = {"X1": (-1, 1), "X2": (-1, 1), "X3": (-1, 1)}
    s = circsim.sensitivity(net, bounds, ["f"], local=False, n=256)
    # Var X1 = 1/3, Var X2·X3 = 1/9: X1 explains 3/4 alone; X2, X3 nothing alone, 1/4 jointly
    assert np.max(np.abs(s.first_order[0] - [0.75, 0.0, 0.0])) < 0.06
    assert np.max(np.abs(s.total_order[0] - [0.75, 0.25, 0.25])) < 0.06


def test_cli_json_table_and_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    net = _netlist(tmp_path, SERIES, "series.cir")
    png = tmp_path / "s.png"
    argv = ["sensitivity", str(net), "--param", "X1=0:1", "--param", "X2=0:2",
            "--param", "X3=1.5", "--metric", "f", "--n", "16", "--plot", str(png)]  # fmt: skip
    assert main([*argv, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["local"]["f"]["x1"] == pytest.approx(0.5 / 3.0, rel=1e-4)
    assert d["sobol"]["n"] == 16 and set(d["sobol"]["first_order"]["f"]) == {"x1", "x2"}
    assert d["runs"] == 5 + 16 * 4
    assert png.stat().st_size > 1000
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "d log(metric) / d log(parameter)" in out and "Sobol indices" in out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--param", "X1=0:1", "--metric", "f", "--n", "12"], "power of 2"),
        (["--param", "X1=1:0", "--metric", "f"], "LO must be below HI"),
        (["--param", "X1=0:1", "--metric", "nope"], "unknown target 'nope'"),
        (["--param", "X9=0:1", "--metric", "f"], "no .PARAM X9"),
        (["--param", "X1=0:1"], "no metrics"),
        (["--param", "X1=0:1", "--metric", "f", "--at", "X2=1"], "not a studied --param"),
    ],
)
def test_refusals(tmp_path, capsys, extra, message):
    net = _netlist(tmp_path, SERIES, "series.cir")
    assert main(["sensitivity", str(net), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
