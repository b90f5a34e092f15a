"""The shipped netlists run by circsim's engine: invariants (blood volume, periodic steady
state, valve back-flow), published numbers (Simaan 2009 normal, HF, HF + LVAD table, suction
ramp, ESPVR), pathology directions, and agreement with the independent scipy reproduction
(cardio_ref.py) run inside the tests. Runs are shared per module to keep the set < 2 min."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cardio_ref import ROLES as REF_ROLES
from cardio_ref import Params, simulate
from test_reproduction import CARDIO_X0, cardiovascular_params

from circsim import api
from circsim.hemo import analyze, roles_from_annotations

NETLISTS = Path(__file__).resolve().parents[2] / "netlists"
SIMAAN_VOLUME = 140 + 4.4 * 10 + 1.33 * 75 + 0.08 * 80  # the reference's x0: 290.15 mL
# the same ICs as simaan2009.cir after 40 beats (periodic steady state), for short sweeps
SIMAAN_SS = (136.8442, 7.9157, 84.0163, 84.1869, 4.3275, 0.0, 95.0, 0.5, 0.5)

_cache: dict = {}


def run(name: str, **params):
    key = (name, tuple(sorted(params.items())))
    if key not in _cache:
        path = NETLISTS / f"{name}.cir"
        res = api.simulate(path, **params)
        roles = roles_from_annotations(api.load(path).annotations, str(path))
        _cache[key] = (res, roles)
    return _cache[key]


def hemo(name: str, beats=None, **params) -> dict:
    res, roles = run(name, **params)
    return analyze(res, roles, beats=beats).metrics


def blood_volume(res, ca=0.08, cs=1.33, cr=4.4) -> np.ndarray:
    return res["V(vol)"] + cr * res["V(la)"] + cs * res["V(art)"] + ca * res["V(ao)"]


# Under UIC the t = 0 row holds the capacitor ICs and 0 for every other node (as SPICE
# prints the initial guess), so signals such as V(lv) or V(emx) are judged from step 1 on.
FIRST = 1


def close(a: dict, b: dict, keys, rel=5e-3):
    for k in keys:
        assert a[k] == pytest.approx(b[k], rel=rel), k


KEYS = [
    "cardiac_output_l_min",
    "stroke_volume_ml",
    "lv_edv_ml",
    "lv_esv_ml",
    "aortic_systolic_mmhg",
    "aortic_diastolic_mmhg",
    "aortic_mean_mmhg",
    "stroke_work_mmhg_ml",
]


# --- cardiovascular.cir: the README's main job ----------------------------------------------


def test_cardiovascular_is_a_normal_adult_and_matches_the_reproduction():
    m = hemo("cardiovascular")
    assert 4.5 <= m["cardiac_output_l_min"] <= 5.5
    assert m["aortic_systolic_mmhg"] == pytest.approx(120, abs=8)
    assert m["aortic_diastolic_mmhg"] == pytest.approx(80, abs=6)
    assert 0.50 <= m["ejection_fraction"] <= 0.65
    assert 110 <= m["lv_edv_ml"] <= 150
    assert abs(m["cycle_to_cycle_change"]) < 1e-3
    ref = simulate(cardiovascular_params(), 8.0, x0=CARDIO_X0)
    close(m, analyze(ref, REF_ROLES).metrics, KEYS)


def test_cardiovascular_conserves_volume_and_valves_do_not_leak():
    res, _ = run("cardiovascular")
    vol = blood_volume(res)
    assert vol[0] == pytest.approx(266.3466, abs=1e-3)  # the netlist's ICs
    # the bound is 0.01 mL over 100 beats; this run has 10
    assert np.ptp(vol) < 1e-3
    for flow in ("I(v_mi)", "I(v_ao)"):
        q = res[flow]
        assert q.min() >= -1e-5 * q.max(), flow


def test_baroreflex_lowers_emax_after_an_afterload_rise():
    # R x 1.5 from t = 0: MAP rises, S and Emax fall (Zenker sanity case), as in cardio_ref
    res, _ = run("cardiovascular", R=1.5, TSTOP=16.0)
    p = cardiovascular_params()
    p.rs = 1.5
    ref = simulate(p, 16.0, x0=CARDIO_X0)
    assert res["V(s)"][-1] < 0.534 - 0.05
    assert res["V(emx)"][-1] == pytest.approx(ref["V(emax)"][-1], rel=2e-3)
    emx, t = res["V(emx)"][FIRST:], res.time[FIRST:]
    # held per beat: Emax moves only in the last 20 ms of each 0.8 s beat
    steps = np.flatnonzero(np.abs(np.diff(emx)) > 1e-9)
    t_end = t[steps + 1]
    phase = t_end - 0.8 * np.floor(t_end / 0.8 - 1e-9)
    assert steps.size > 0 and np.all(phase > 0.8 - 0.021)


# --- Simaan 2009 -----------------------------------------------------------------------------


def test_simaan_normal_published_case_and_steady_state():
    m = hemo("simaan2009")
    # Simaan 2009: 117/77 mmHg, MAP 99, CO 5.21 L/min, SV 69.5 mL
    assert m["aortic_systolic_mmhg"] == pytest.approx(117.0, rel=0.03)
    assert m["aortic_diastolic_mmhg"] == pytest.approx(77.0, rel=0.03)
    assert m["aortic_mean_mmhg"] == pytest.approx(99.0, rel=0.02)
    assert m["cardiac_output_l_min"] == pytest.approx(5.21, rel=0.01)
    assert m["stroke_volume_ml"] == pytest.approx(69.5, rel=0.01)
    # from x0 = [140, 10, 75, 80, 0] the loop settles: < 0.1 % EDV change per beat
    assert abs(m["cycle_to_cycle_change"]) < 1e-3
    res, _ = run("simaan2009")
    vol = blood_volume(res)
    assert vol[0] == pytest.approx(SIMAAN_VOLUME, abs=1e-9)
    assert np.ptp(vol) < 3e-3  # 30 beats; the bound is 0.01 mL per 100


def test_heart_failure_matches_the_reference():
    m = hemo("heart_failure")
    assert m["cardiac_output_l_min"] == pytest.approx(2.56, rel=0.03)
    assert m["ejection_fraction"] == pytest.approx(0.19, abs=0.015)
    assert m["lv_edv_ml"] == pytest.approx(177.0, rel=0.03)
    assert m["aortic_mean_mmhg"] == pytest.approx(56.0, rel=0.03)
    res, _ = run("heart_failure")
    assert blood_volume(res)[0] == pytest.approx(SIMAAN_VOLUME, abs=0.01)


def test_lvad_restores_flow_as_in_the_reference_table():
    m = hemo("lvad")
    assert m["cardiac_output_l_min"] == pytest.approx(4.85, rel=0.02)
    assert m["aortic_mean_mmhg"] == pytest.approx(94.0, rel=0.02)
    assert m["pump_flow_l_min"] == pytest.approx(m["cardiac_output_l_min"], rel=1e-3)
    res, _ = run("lvad")
    assert res["I(v_ao)"].max() < 1e-6  # full support: the aortic valve stays shut
    assert res["V(lv)"][FIRST:].min() > 1.0  # no suction
    ref = simulate(
        Params(emax=0.5, rpm=10000),
        8.0,
        x0=(131.569, 7.6654, 88.435, 90.4334, 49.9523, 48.1774, 95, 0.5, 0.5),
    )
    close(
        m,
        analyze(ref, REF_ROLES).metrics,
        ["cardiac_output_l_min", "lv_edv_ml", "aortic_mean_mmhg"],
    )


def test_lvad_at_12_krpm_matches_the_table():
    m = hemo("lvad", beats=2, RPM=12000, TSTOP=12.0)
    assert m["cardiac_output_l_min"] == pytest.approx(6.55, rel=0.03)
    assert m["aortic_mean_mmhg"] == pytest.approx(122.0, rel=0.03)


def test_suction_onset_in_the_speed_ramp():
    # the shipped 12 -> 18 krpm / 60 s ramp's middle part at the same 100 rpm/s, to save time
    res, _ = run("lvad_ramp", RPM0=14000, RPM1=17000, TRAMP=30.0, TSTOP=30.0)
    t, qp, w = res.time, res["I(v_qp)"], res["V(w)"]
    tc = 0.8
    beats = [(t >= k * tc) & (t < (k + 1) * tc) for k in range(int(t[-1] / tc))]
    min_qp = np.array([qp[s].min() for s in beats])
    speed = np.array([w[s].mean() for s in beats])
    # Simaan 2009: suction starts at 15,500 rpm (Rs = 1.0)
    assert speed[np.argmax(min_qp)] == pytest.approx(15500, abs=200)


def test_espvr_from_an_afterload_sweep():
    # end-systolic points = max of P/(V - V0), V0 iterated (Sagawa); slope ~ Emax, V0 ~ 10
    runs = [run("simaan2009", RS=rs, TSTOP=9.6)[0] for rs in (0.6, 1.0, 1.6)]
    v0 = 0.0
    for _ in range(20):
        pts = []
        for r in runs:
            last = r.time >= r.time[-1] - 0.8
            v, p = r["V(vol)"][last], r["V(lv)"][last]
            j = np.argmax(p / (v - v0))
            pts.append((v[j], p[j]))
        slope, b = np.polyfit(*np.array(pts).T, 1)
        v0_new = -b / slope
        if abs(v0_new - v0) < 1e-6:
            break
        v0 = v0_new
    assert 1.9 <= slope <= 2.05
    assert 9.0 <= v0 <= 11.0


# --- pathologies: direction against simaan2009 and the documented numbers -----------------


def test_pathologies_move_the_metrics_in_the_documented_direction():
    n = hemo("simaan2009")
    h = hemo("hypertension")
    assert h["aortic_mean_mmhg"] > n["aortic_mean_mmhg"] + 10
    assert (h["aortic_systolic_mmhg"] - h["aortic_diastolic_mmhg"]) > (
        n["aortic_systolic_mmhg"] - n["aortic_diastolic_mmhg"]
    )
    assert h["lv_esv_ml"] > n["lv_esv_ml"] and h["stroke_volume_ml"] < n["stroke_volume_ml"]
    assert h["ejection_fraction"] < n["ejection_fraction"]

    a = hemo("aortic_stenosis")
    assert a["lv_peak_pressure_mmhg"] - a["aortic_systolic_mmhg"] > 40  # severe gradient
    assert a["lv_peak_pressure_mmhg"] > n["lv_peak_pressure_mmhg"]
    assert a["stroke_volume_ml"] < n["stroke_volume_ml"]
    assert a["stroke_work_mmhg_ml"] > n["stroke_work_mmhg_ml"]
    assert a["lv_edv_ml"] > n["lv_edv_ml"]

    r = hemo("mitral_regurgitation")
    assert r["regurgitant_fraction"] == pytest.approx(0.46, abs=0.02)
    assert r["lv_edv_ml"] > n["lv_edv_ml"] and r["ejection_fraction"] > n["ejection_fraction"]
    assert r["stroke_volume_ml"] < n["stroke_volume_ml"]
    res, _ = run("mitral_regurgitation")
    assert res["V(la)"].mean() > run("simaan2009")[0]["V(la)"].mean()

    d = hemo("diastolic_dysfunction")
    assert d["lv_edp_mmhg"] > n["lv_edp_mmhg"] + 5
    assert d["lv_edv_ml"] < n["lv_edv_ml"] and d["stroke_volume_ml"] < n["stroke_volume_ml"]
    assert d["ejection_fraction"] > 0.45  # preserved-ish

    f = hemo("heart_failure")
    assert f["ejection_fraction"] < 0.4 < n["ejection_fraction"]
    assert f["lv_edv_ml"] > n["lv_edv_ml"] and f["lv_edp_mmhg"] > n["lv_edp_mmhg"]


def test_mitral_back_flow_is_the_declared_leak_and_nothing_more():
    res, _ = run("mitral_regurgitation")
    back = np.minimum(res["I(v_mi)"], 0.0)
    leak = np.minimum(res["V(la)"] - res["V(lv)"], 0.0) / 0.5  # RMR
    assert np.max(np.abs(back - leak)) < 1e-3 * np.max(np.abs(leak))


CLOSED_LOOPS = (
    "heart_failure",
    "hypertension",
    "aortic_stenosis",
    "mitral_regurgitation",
    "diastolic_dysfunction",
    "lvad",
)


def test_every_closed_loop_conserves_volume_is_periodic_and_has_no_stray_back_flow():
    for name in CLOSED_LOOPS:
        r, _ = run(name)
        flows = ["I(v_ao)"] if name == "mitral_regurgitation" else ["I(v_mi)", "I(v_ao)"]
        for flow in flows:  # event location leaves < 1e-5 of the peak
            assert r[flow].min() >= -1e-5 * max(r[flow].max(), 1.0), (name, flow)
        if name == "hypertension":  # same initial pressures on stiffer arteries
            vol, expect = blood_volume(r, ca=0.048, cs=0.8), 140 + 44 + 0.8 * 75 + 0.048 * 80
        else:
            vol, expect = blood_volume(r), SIMAAN_VOLUME
        assert vol[0] == pytest.approx(expect, abs=0.01), name
        # 10 beats; the bound is 0.01 mL over 100
        assert np.ptp(vol) < 1e-3, name
        assert abs(hemo(name)["cycle_to_cycle_change"]) < 1e-3, name


def test_pathology_numbers_match_their_headers():
    expected = {  # from the netlists' EXPECTED lines (independent reproduction)
        "hypertension": {"aortic_mean_mmhg": 116.8, "cardiac_output_l_min": 3.94},
        "aortic_stenosis": {"lv_peak_pressure_mmhg": 169.2, "cardiac_output_l_min": 4.66},
        "mitral_regurgitation": {"stroke_volume_ml": 55.3, "lv_edv_ml": 152.1},
        "diastolic_dysfunction": {"lv_edp_mmhg": 15.8, "lv_edv_ml": 114.5},
    }
    for name, vals in expected.items():
        m = hemo(name)
        for k, v in vals.items():
            assert m[k] == pytest.approx(v, rel=0.01), (name, k)


# --- the open-loop bench against an independent integration of its two equations ----------


def test_ventricle_bench_waveforms_match_an_independent_integration():
    from cardio_ref import double_hill
    from scipy.integrate import solve_ivp

    res, roles = run("ventricle_bench")
    hr, emax, emin, po, pv, rv, ra, c1, r = 75, 2.0, 0.06, -0.6, 8.0, 0.005, 0.001, 1.41, 1.04
    tc = 60 / hr

    def elast(t):
        a = double_hill(t % tc, tc)
        return a * emax + (1 - a) * emin

    def f(t, x):
        q, pa = x
        lvp = elast(t) * q + po
        qm = max(pv - lvp, 0) / rv
        qa = max(lvp - pa, 0) / ra
        return [qm - qa, (qa - (pa - pv) / r) / c1]

    x, ts, xs = [141.86, 93.77], [], []
    for k in range(10):
        s = solve_ivp(
            f,
            (k * tc, (k + 1) * tc),
            x,
            method="LSODA",
            rtol=1e-9,
            atol=1e-9,
            max_step=1e-3,
            dense_output=True,
        )
        grid = np.linspace(k * tc, (k + 1) * tc, 801)
        ts.append(grid)
        xs.append(s.sol(grid).T)
        x = s.y[:, -1]
    t = np.concatenate(ts)
    ref = np.vstack(xs)
    after = t >= res.time[FIRST]
    t, ref = t[after], ref[after]
    for sig, col in (("V(vol)", 0), ("V(ao)", 1)):
        got = np.interp(t, res.time, res[sig])
        err = got - ref[:, col]
        nrms = np.sqrt(np.mean(err**2)) / np.ptp(ref[:, col])
        assert nrms < 2e-3, sig
        assert np.max(np.abs(err)) < 1e-2 * np.ptp(ref[:, col]), sig
    m = analyze(res, roles).metrics
    # filling nearly completes: EDV approaches (Pv1 - Po)/Emin
    assert m["lv_edv_ml"] == pytest.approx((pv - po) / emin, rel=0.015)
