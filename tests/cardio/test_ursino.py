"""The URSINO_REFLEX block (netlists/lib/cardio.lib) open loop, driven by a pressure source:
against its independent scipy reproduction (ursino_ref.py) by waveform, against the static
map in closed form, against pure delays (what the gamma-chain delays cost), and against
the published basal effector values of Ursino 1998 (circulation-reference.md section 2)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from ursino_ref import Params, simulate_chain, simulate_exact, steady

from circsim import api

LIB = Path(__file__).resolve().parents[2] / "netlists" / "lib" / "cardio.lib"
OUTPUTS = ("emlv", "emrv", "rsp", "rep", "vusv", "vuev", "hp", "hr")


def netlist(tmp_path: Path, p0: float, p1: float, t1: float, tstop: float) -> Path:
    path = tmp_path / "ursino.cir"
    path.write_text(
        f"""Ursino 1998 baroreflex, open loop: a pressure step {p0} -> {p1} mmHg at {t1} s
.INCLUDE "{LIB}"
V_P psa 0 PWL(0 {p0} {t1} {p0} {t1 + 1e-3} {p1})
X_R psa hp hr emlv emrv rsp rep vusv vuev fcs fes fev URSINO_REFLEX PARAMS: P0={p0}
.TRAN 10m {tstop} UIC
.END
"""
    )
    return path


_cache: dict = {}


def step_run(tmp_path):
    if "run" not in _cache:
        _cache["run"] = api.simulate(netlist(tmp_path, 92.0, 120.0, 1.0, 150.0))
    return _cache["run"]


def reference(kind: str):
    if kind not in _cache:
        fn = simulate_chain if kind == "chain" else simulate_exact
        _cache[kind] = fn(Params(), 92.0, 120.0, 1.0, 150.0)
    return _cache[kind]


def test_step_matches_the_reproduction_and_settles_on_the_static_map(tmp_path):
    res = step_run(tmp_path)
    t, ref = reference("chain")
    end = steady(Params(), 120.0)
    start = steady(Params(), 92.0)
    for k in OUTPUTS:
        a = np.interp(t, res.time, res[f"V({k})"])
        span = abs(end[k] - start[k])
        nrmse = np.sqrt(np.mean((a - ref[k]) ** 2)) / span
        assert nrmse < 1e-4 and np.max(np.abs(a - ref[k])) / span < 1e-3, (k, nrmse)
        assert a[0] == pytest.approx(start[k], rel=1e-9), k  # starts on its steady state
        # tau 20 s + 5 s delay for the volumes: 150 s leaves e^-7 of the change
        assert a[-1] == pytest.approx(end[k], abs=2e-3 * span), k
    # a pressure rise: slower heart, weaker ventricles, dilated arterioles, more
    # unstressed venous volume (the reflex opposes the rise)
    assert end["hr"] < start["hr"] and end["emlv"] < start["emlv"]
    assert end["rsp"] < start["rsp"] and end["vusv"] > start["vusv"]


def test_gamma_chain_delays_against_pure_delays(tmp_path):
    # the block's only departure from Ursino's equations; measured NRMSE 0.5-0.7 % of the
    # step's range, max 2-5 % (heart period, at the 0.2 s vagal delay's corner)
    res = step_run(tmp_path)
    t, ex = reference("exact")
    start, end = steady(Params(), 92.0), steady(Params(), 120.0)
    for k in OUTPUTS:
        a = np.interp(t, res.time, res[f"V({k})"])
        span = abs(end[k] - start[k])
        assert np.sqrt(np.mean((a - ex[k]) ** 2)) / span < 1e-2, k
        assert np.max(np.abs(a - ex[k])) / span < 6e-2, k


def test_basal_effectors_are_ursinos_published_values(tmp_path):
    # Ursino's basal Emax,lv 2.95 fixes sigma, hence f_es and the sensed pressure (inverted
    # in closed form here); the other basal values of his table must follow from the gains
    # and theta0 of the same table
    p = Params()
    s = (2.95 - p.elv0) / p.g_elv
    f_es = math.exp(s) + 2.66 - 1.0
    f_cs = -math.log((f_es - 2.10) / (16.11 - 2.10)) / 0.0675
    pressure = p.pn + p.ka * math.log((f_cs - p.fmin) / (p.fmax - f_cs))
    res = api.simulate(netlist(tmp_path, pressure, pressure, 1.0, 5.0))
    basal = {"emlv": 2.95, "emrv": 1.75, "rsp": 3.307, "rep": 1.407, "vusv": 1121, "vuev": 1375}
    for k, v in basal.items():
        assert res[f"V({k})"][-1] == pytest.approx(v, rel=5e-3), k
    # the reference's reproduction of Ursino's closed loop: basal HR 70.9 bpm [R]
    assert res["V(hr)"][-1] == pytest.approx(70.9, rel=0.01)
