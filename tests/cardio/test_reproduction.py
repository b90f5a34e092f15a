"""The shipped parameter sets give the documented hemodynamics, checked with the independent
scipy re-implementation in cardio_ref.py (no circsim engine involved). The .PARAM numbers are
read from the netlists themselves, so a changed netlist is re-validated here."""

from __future__ import annotations

from pathlib import Path

import pytest
from cardio_ref import ROLES, Params, netlist_params, simulate

from circsim.hemo import analyze

NETLISTS = Path(__file__).resolve().parents[2] / "netlists"


def metrics(p: Params, t_end: float, x0=None, beats=5):
    kw = {} if x0 is None else {"x0": x0}
    res = simulate(p, t_end, **kw)
    return analyze(res, ROLES, beats=beats).metrics, res


def test_simaan_normal_matches_the_published_case():
    # Simaan 2009: 117/77 mmHg, MAP 99, CO 5.21 L/min, SV 69.5 mL (HR 75)
    m, res = metrics(Params(), 24.0)
    assert m["aortic_systolic_mmhg"] == pytest.approx(117.0, rel=0.03)
    assert m["aortic_diastolic_mmhg"] == pytest.approx(77.0, rel=0.03)
    assert m["aortic_mean_mmhg"] == pytest.approx(99.0, rel=0.02)
    assert m["cardiac_output_l_min"] == pytest.approx(5.21, rel=0.01)
    assert m["stroke_volume_ml"] == pytest.approx(69.5, rel=0.01)
    assert m["lv_edv_ml"] == pytest.approx(137.0, rel=0.02)
    assert abs(m["cycle_to_cycle_change"]) < 1e-3
    vol = res.meta["blood_volume"]
    assert vol.max() - vol.min() < 1e-6


def test_heart_failure_and_lvad_match_the_reference_table():
    m, _ = metrics(Params(emax=0.5), 24.0)
    assert m["cardiac_output_l_min"] == pytest.approx(2.56, rel=0.03)
    assert m["ejection_fraction"] == pytest.approx(0.19, abs=0.015)
    assert m["lv_edv_ml"] == pytest.approx(177.0, rel=0.03)
    assert m["aortic_mean_mmhg"] == pytest.approx(56.0, rel=0.03)
    m, _ = metrics(Params(emax=0.5, rpm=10000), 24.0)
    assert m["cardiac_output_l_min"] == pytest.approx(4.85, rel=0.03)
    assert m["pump_flow_l_min"] == pytest.approx(4.85, rel=0.03)
    assert m["aortic_mean_mmhg"] == pytest.approx(94.0, rel=0.03)


def cardiovascular_params() -> Params:
    q = netlist_params(NETLISTS / "cardiovascular.cir")
    return Params(
        hr=q["hr"],
        emin=0.0,
        v0=q["v0"],
        ped_a=q["p0ed"],
        ped_k=q["ked"],
        rm=q["rv"],
        ra=q["ra"],
        cr=q["cv"],
        ca=q["c1"],
        rc=q["rc"],
        ls=q["l"],
        cs=q["c2"],
        rs=q["r"],
        baro=True,
        pset=q["pset"],
        emax_lo=q["emax_lo"],
        emax_hi=q["emax_hi"],
    )


CARDIO_X0 = (123.6, 6.13, 82.1, 82.27, 4.32, 0.0, 98.8, 0.534, 0.534)  # the netlist's ICs


def test_cardiovascular_parameters_give_a_normal_adult_at_steady_state():
    m, res = metrics(cardiovascular_params(), 8.0, x0=CARDIO_X0, beats=None)
    assert 4.5 <= m["cardiac_output_l_min"] <= 5.5
    assert m["aortic_systolic_mmhg"] == pytest.approx(120, abs=8)
    assert m["aortic_diastolic_mmhg"] == pytest.approx(80, abs=6)
    assert 0.50 <= m["ejection_fraction"] <= 0.65
    assert 110 <= m["lv_edv_ml"] <= 150
    assert 4 <= m["lv_edp_mmhg"] <= 12
    # the netlist starts on its periodic steady state
    assert abs(m["cycle_to_cycle_change"]) < 1e-3
    assert res["V(emax)"][-1] == pytest.approx(2.585, abs=0.01)


def test_baroreflex_opposes_an_afterload_step():
    # Rs x 1.5: MAP rises, the reflex lowers S and with it Emax (Zenker sanity case)
    p = cardiovascular_params()
    p.rs *= 1.5
    res = simulate(p, 30.0, x0=CARDIO_X0)
    s = res["V(s)"]
    assert s[-1] < 0.534 - 0.1
    assert res["V(emax)"][-1] < 2.585 - 0.2
