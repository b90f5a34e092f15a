"""The scenarios on the full circulation (netlists/lib/circulation.inc): the shared body
against circulation.cir, each scenario against the independent scipy reproduction
(scenario_ref.py) by waveform, and against the published values of the reference
(circulation-reference.md sections 4-6, Fresiello 2016 for exercise): the HeartMate 3 in
systolic failure, the HeartMate II ramp test step by step, right-heart failure as the
speed rises, haemorrhage with and without the baroreflex (direction, size, the volume
bled), exercise, and the single-ventricle pathologies' directions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pump_ref
import pytest
import scenario_ref as S

from circsim import api
from circsim.hemo import analyze, roles_from_annotations

ROOT = Path(__file__).resolve().parents[2]
NETLISTS = ROOT / "netlists"

_cache: dict = {}


def run(name: str, **params):
    key = (name, tuple(sorted(params.items())))
    if key not in _cache:
        _cache[key] = api.simulate(NETLISTS / f"{name}.cir", **params)
    return _cache[key]


def roles(name: str) -> dict[str, str]:
    path = NETLISTS / f"{name}.cir"
    return roles_from_annotations(api.load(path).annotations, str(path))


def hemo(name: str, res=None, beats=None, window=None, **params) -> dict:
    res = res if res is not None else run(name, **params)
    return analyze(res, roles(name), beats=beats, window=window).metrics


def compare(res, ref, signals, t_end, nrmse_max, err_max):
    grid = np.linspace(0.01, t_end, int(t_end * 1000))
    for sig in signals:
        a = np.interp(grid, res.time, res[sig])
        b = np.interp(grid, ref.time, ref[sig])
        span = np.ptp(b)
        nrmse = np.sqrt(np.mean((a - b) ** 2)) / span
        err = np.max(np.abs(a - b)) / span
        assert nrmse < nrmse_max and err < err_max, (sig, nrmse, err)


def blood_volume(res, q: dict) -> np.ndarray:
    """Every compartment's total volume (mL): chambers, stressed and unstressed volumes;
    a vein's stressed volume is C.(P - P_ref), its reference node rsv/rev with the reflex."""
    th = res["V(th)"]

    def ref(node):
        return res[f"V({node})"] if f"V({node})" in res else 0.0

    return (
        res["V(vlv)"] + res["V(vrv)"] + res["V(vla)"] + res["V(vra)"]
        + q["c_sa"] * q["k_csa"] * res["V(sa)"]
        + (q["c_sp"] + q["c_ep"]) * res["V(per)"]
        + q["c_sv"] * (res["V(sv)"] - ref("rsv"))
        + q["c_ev"] * (res["V(ev)"] - ref("rev"))
        + q["c_pa"] * (res["V(pa)"] - th)
        + q["c_pp"] * (res["V(pp)"] - th)
        + q["c_pv"] * (res["V(pv)"] - th)
        + sum(q[k] for k in ("vu_sa", "vu_sp", "vu_ep", "vu_sv", "vu_ev", "vu_pa", "vu_pp"))
        + q["vu_pv"] + q["v0_la"] + q["v0_ra"]
    )  # fmt: skip


# ---------------------------------------------------------------- the shared body


def test_the_body_runs_circulation_cir_exactly(tmp_path):
    path = tmp_path / "body.cir"
    path.write_text(
        f'Body\n.INCLUDE "{NETLISTS / "lib" / "circulation.inc"}"\n.TRAN 1m 0.75 UIC\n.END\n'
    )
    a = api.simulate(NETLISTS / "circulation.cir", TSTOP=0.75)
    b = api.simulate(path)
    assert a.stats["steps"] == b.stats["steps"]
    for name in ("V(lv)", "V(rv)", "V(sa)", "V(pa)", "V(vspt)", "I(V_AO)", "I(V_PU)"):
        assert np.array_equal(a[name], b[name]), name


# ---------------------------------------------------------------- HeartMate 3 in HF


def hm3_scenario(t_end: float) -> S.Scenario:
    sc = S.from_netlist(NETLISTS / "lvad_hm3.cir")
    sc.head = pump_ref.hm3_head
    rpm = S.scenario_params(NETLISTS / "lvad_hm3.cir")["rpm"]
    sc.speed = S.hm3_pulse(lambda t: rpm)
    sc.corners = S.pulse_corners(t_end)
    return sc


def test_lvad_hm3_matches_the_reproduction():
    t_end = 1.5
    res = run("lvad_hm3", TSTOP=t_end)
    if "ref_hm3" not in _cache:
        _cache["ref_hm3"] = S.simulate(hm3_scenario(t_end), t_end)
    ref = _cache["ref_hm3"]
    pressures = ["V(lv)", "V(rv)", "V(la)", "V(ra)", "V(sa)", "V(pa)"]
    volumes = ["V(vlv)", "V(vrv)", "V(vspt)"]
    compare(res, ref, pressures + volumes, t_end, 1e-3, 5e-3)
    compare(res, ref, ["I(v_qp)", "I(v_ao)", "I(v_mi)", "I(v_pu)"], t_end, 2e-3, 3e-2)
    # the artificial pulse is in it: 3400 rpm in the low phase, 7400 in the high one
    assert np.interp(0.1, res.time, res["V(w)"]) == pytest.approx(3400.0)
    assert np.interp(0.25, res.time, res["V(w)"]) == pytest.approx(7400.0)


def _first_step_scenario(name: str, t_end: float, **params) -> S.Scenario:
    """The reproduction of a scenario's first 1.5 s: its constant first speed (W0; the
    HM3 with its pulse) or no pump."""
    path = NETLISTS / f"{name}.cir"
    sc = S.from_netlist(path, **params)
    q = S.scenario_params(path, **params)
    if name == "rv_failure_lvad":
        sc.head = pump_ref.hm3_head
        sc.speed = S.hm3_pulse(lambda t: q["w0"])
        sc.corners = S.pulse_corners(t_end)
    elif name == "lvad_speed_ramp":
        sc.head = pump_ref.hm2_head
        sc.speed = lambda t: q["w0"]
    return sc


@pytest.mark.parametrize(
    "name, params",
    [
        ("rv_failure_lvad", {}),
        ("lvad_speed_ramp", {}),
        ("circulation_pathologies", {"PATHOLOGY": 1}),
        ("circulation_pathologies", {"PATHOLOGY": 2}),
        ("circulation_pathologies", {"PATHOLOGY": 3}),
        ("circulation_pathologies", {"PATHOLOGY": 4}),
        ("circulation_pathologies", {"PATHOLOGY": 5}),
    ],
    ids=[
        "rv_failure_lvad",
        "lvad_speed_ramp",
        "stenosis",
        "regurgitation",
        "systolic_failure",
        "hypertension",
        "diastolic",
    ],  # fmt: skip
)
def test_the_other_scenarios_match_the_reproduction(name, params):
    # the first 1.5 s (two beats) of each, from its shipped start
    t_end = 1.5
    res = run(name, TSTOP=t_end, **params)
    ref = S.simulate(_first_step_scenario(name, t_end, **params), t_end)
    pressures = ["V(lv)", "V(rv)", "V(la)", "V(ra)", "V(sa)", "V(pa)"]
    compare(res, ref, pressures + ["V(vlv)", "V(vrv)", "V(vspt)"], t_end, 1e-3, 5e-3)
    flows = ["I(v_ao)", "I(v_mi)", "I(v_pu)"]
    if name != "circulation_pathologies":
        flows.append("I(v_qp)")
    compare(res, ref, flows, t_end, 2e-3, 5e-2)


def test_lvad_hm3_unloads_the_failing_ventricle():
    lvad = hemo("lvad_hm3")  # the second half: 8 beats, one period of pulse and beat
    # the same heart without the pump, settled from the netlist's start
    hf = hemo("lvad_hm3", RPM=0, TSTOP=45.0, beats=8)
    assert lvad["beats_analyzed"] == 8
    # HM3 flow of a typical support (the low-flow alarm is at 2.5 L/min, ref. section 4)
    assert 4.0 < lvad["pump_flow_l_min"] < 5.5
    assert lvad["aortic_valve_opening_fraction"] == 1.0  # partial support at 5400 rpm
    # Kim 2018 [S] (LVAD against HF): CO up, LV and PA pressures down; here milder
    # (docs/cardio-models.md, "HeartMate 3 in heart failure")
    assert lvad["cardiac_output_l_min"] > 1.15 * hf["cardiac_output_l_min"]
    assert lvad["pcwp_mmhg"] < hf["pcwp_mmhg"] - 3.0
    assert lvad["pa_mean_mmhg"] < hf["pa_mean_mmhg"]
    assert lvad["lv_edv_ml"] < hf["lv_edv_ml"]
    assert lvad["aortic_mean_mmhg"] > hf["aortic_mean_mmhg"] + 10.0
    assert lvad["rv_ejection_fraction"] > hf["rv_ejection_fraction"]
    # inside the clinical ranges an LVAD aims at: MAP 70-90, CVP < 12, PCWP < 18 (Uriel)
    assert 70 < lvad["aortic_mean_mmhg"] < 90
    assert lvad["ra_mean_mmhg"] < 12 and lvad["pcwp_mmhg"] < 18
    # the artificial pulse shows in the pump flow
    assert lvad["pulsatility_index"] > 0.5


def test_lvad_hm3_is_periodic_and_conserves_blood():
    res = run("lvad_hm3")
    q = S.scenario_params(NETLISTS / "lvad_hm3.cir")
    vol = blood_volume(res, q)[1:]
    assert np.ptp(vol) < 1e-6 * vol[0]
    assert 5300 < vol[0] < 5600  # circulation.cir's 5154 mL + 300 mL of HF [D]
    # the start repeats after 6 s (8 beats, 3 pulses): the state at 0, 6 and 12 s
    for sig in ("V(vlv)", "V(vrv)", "V(sa)", "V(pa)", "I(V_QP)"):
        y = [np.interp(t, res.time, res[sig]) for t in (1e-5, 6.0, 12.0)]
        assert y[1] == pytest.approx(y[0], rel=2e-3, abs=0.05) and y[2] == pytest.approx(
            y[1], rel=2e-3, abs=0.05
        ), sig


@pytest.mark.slow
def test_lvad_hm3_conserves_blood_over_100_beats():
    res = api.simulate(NETLISTS / "lvad_hm3.cir", TSTOP=100 * 0.75)
    vol = blood_volume(res, S.scenario_params(NETLISTS / "lvad_hm3.cir"))[1:]
    assert np.ptp(vol) < 1e-6 * vol[0]


# ---------------------------------------------------------------- the ramp test

RAMP_STEPS = [8000 + 400 * k for k in range(11)]


def ramp_steps() -> list[dict]:
    res = run("lvad_speed_ramp")
    ts = S.scenario_params(NETLISTS / "lvad_speed_ramp.cir")["ts"]
    out = []
    for k in range(len(RAMP_STEPS)):
        m = hemo("lvad_speed_ramp", res=res, beats=8, window=(k * ts, (k + 1) * ts))
        sel = (res.time > (k + 1) * ts - 6.0) & (res.time < (k + 1) * ts)
        m["vspt"] = float(np.mean(res["V(vspt)"][sel]))
        m["lvp_min_tm"] = float(np.min(res["V(lv)"][sel] - res["V(th)"][sel]))
        m["rpm"] = float(np.mean(res["V(w)"][sel]))
        out.append(m)
    return out


def test_ramp_test_steps_read_the_aortic_valve_and_the_lv_size():
    steps = ramp_steps()
    assert [round(s["rpm"]) for s in steps] == RAMP_STEPS
    for s in steps:
        assert s["beats_analyzed"] == 8 and abs(s["cycle_to_cycle_change"]) < 1e-3
    avo = [s["aortic_valve_opening_fraction"] for s in steps]
    # the valve opens in every beat at the low speeds and stays shut at the high ones,
    # with one switch on the way: what the clinical ramp looks for
    assert avo[0] == 1.0 and avo[-1] == 0.0
    assert all(b <= a for a, b in zip(avo, avo[1:], strict=False))
    # LV end-diastolic size and PCWP fall with every step, the septum moves left
    for key in ("lv_edv_ml", "pcwp_mmhg", "vspt"):
        vals = [s[key] for s in steps]
        assert all(b < a for a, b in zip(vals, vals[1:], strict=False)), key
    assert min(s["lvp_min_tm"] for s in steps) > 1.0  # no suction up to 12 krpm
    # Uriel 2016 [S]: CO +0.16 L/min per 400-rpm step (here the mean step, 8 % above;
    # PCWP -1.23 per step there, about half here: docs/cardio-models.md, "The ramp test")
    dco = (steps[-1]["cardiac_output_l_min"] - steps[0]["cardiac_output_l_min"]) / 10
    assert dco == pytest.approx(0.16, rel=0.15)
    dpcwp = (steps[-1]["pcwp_mmhg"] - steps[0]["pcwp_mmhg"]) / 10
    assert -1.23 < dpcwp < -0.4
    # CVP nearly flat over the ramp (Uriel: flat): within 1.5 mmHg
    assert abs(steps[-1]["ra_mean_mmhg"] - steps[0]["ra_mean_mmhg"]) < 1.5
    # 165 s (~220 beats) of speed steps: the blood volume stays, to 1e-6 of itself
    res = run("lvad_speed_ramp")
    vol = blood_volume(res, S.scenario_params(NETLISTS / "lvad_speed_ramp.cir"))[1:]
    assert np.ptp(vol) < 1e-6 * vol[0]


# ---------------------------------------------------------------- right-heart failure


def rvf_steps(**params) -> list[dict]:
    res = run("rv_failure_lvad", **params)
    ts = S.scenario_params(NETLISTS / "rv_failure_lvad.cir")["ts"]
    out = []
    for k in range(6):
        m = hemo("rv_failure_lvad", res=res, beats=8, window=(k * ts, (k + 1) * ts))
        sel = (res.time > (k + 1) * ts - 6.0) & (res.time < (k + 1) * ts)
        m["vspt"] = float(np.mean(res["V(vspt)"][sel]))
        m["lv_min_ml"] = float(np.min(res["V(vlv)"][sel]))
        m["lvp_min_tm"] = float(np.min(res["V(lv)"][sel] - res["V(th)"][sel]))
        out.append(m)
    return out


def test_rv_failure_cvp_and_rv_size_as_speed_rises():
    rvf = rvf_steps()
    lvf = rvf_steps(K_ERV=1.0)  # the failing LV alone, from the same start
    # the failing RV: higher CVP and a larger RV at every speed
    for a, b in zip(rvf[1:], lvf[1:], strict=True):
        assert a["ra_mean_mmhg"] > b["ra_mean_mmhg"] + 1.5
        assert a["rv_edv_ml"] > b["rv_edv_ml"] + 20
    # with speed (the reference's reproduction [R], direction only): the RV dilates and
    # the septum shifts left, more so when the RV fails; CVP rises with the LV failure
    # alone and stays high (flat) with the RV failing here (docs: "Right-heart failure")
    for steps in (rvf, lvf):
        assert steps[-1]["rv_edv_ml"] > steps[1]["rv_edv_ml"]
        assert all(b["vspt"] < a["vspt"] for a, b in zip(steps, steps[1:], strict=False))
    assert lvf[-1]["ra_mean_mmhg"] > lvf[1]["ra_mean_mmhg"] + 0.5
    assert abs(rvf[-1]["ra_mean_mmhg"] - rvf[1]["ra_mean_mmhg"]) < 0.5
    assert rvf[-1]["vspt"] - rvf[1]["vspt"] < 2 * (lvf[-1]["vspt"] - lvf[1]["vspt"])
    # the LV collapses earlier when the RV fails: smaller, and near the suction threshold
    assert rvf[-1]["lv_min_ml"] < 0.5 * lvf[-1]["lv_min_ml"]
    assert rvf[-1]["lvp_min_tm"] < 1.5 < lvf[-1]["lvp_min_tm"]
    # the LVAD still raises the output (RVEF and CO up with speed in both)
    for steps in (rvf, lvf):
        assert steps[-1]["cardiac_output_l_min"] > steps[0]["cardiac_output_l_min"] + 1.0
        assert steps[-1]["rv_ejection_fraction"] > steps[0]["rv_ejection_fraction"]
    # 90 s (120 beats) each: the blood volume stays, to 1e-6 of itself
    for params in ({}, {"K_ERV": 1.0}):
        res = run("rv_failure_lvad", **params)
        q = S.scenario_params(NETLISTS / "rv_failure_lvad.cir", **params)
        vol = blood_volume(res, q)[1:]
        assert np.ptp(vol) < 1e-6 * vol[0]


# ---------------------------------------------------------------- haemorrhage

HEM_SHORT = {"T0": 0.75, "TB": 2.25, "TH": 0.75, "FRAC": 0.05}


def bleed_of(q: dict):
    t0, tb, th, qb = q["t0"], q["tb"], q["th"], q["qb"]
    tp = [0, t0, t0 + 1e-3, t0 + tb, t0 + tb + 1e-3, t0 + tb + th, t0 + tb + th + 1e-3,
          t0 + 2 * tb + th, t0 + 2 * tb + th + 1e-3]  # fmt: skip
    qp = [0, 0, qb, qb, 0, 0, qb, qb, 0]
    return (lambda t: float(np.interp(t, tp, qp))), tuple(tp[1:])


def test_haemorrhage_with_the_reflex_matches_the_reproduction():
    path = NETLISTS / "hemorrhage.cir"
    q = S.scenario_params(path, **HEM_SHORT)
    sc = S.from_netlist(path, **HEM_SHORT)
    sc.bleed, sc.corners = bleed_of(q)
    ref = S.simulate(sc, q["tstop"], dt_out=2e-3, rtol=1e-7)
    res = run("hemorrhage", **HEM_SHORT)
    signals = ["V(lv)", "V(sa)", "V(ra)", "V(vlv)", "V(vrv)", "V(sv)", "V(ev)", "V(pa)"]
    effectors = ["V(rsp)", "V(rep)", "V(vusv)", "V(vuev)", "V(hr)", "V(emlv)", "V(phi)"]
    compare(res, ref, signals + effectors, q["tstop"], 5e-4, 5e-3)
    compare(res, ref, ["I(v_ao)", "I(v_mi)"], q["tstop"], 2e-3, 5e-2)


def hem_phases(**params) -> dict[str, dict]:
    res = run("hemorrhage", **params)
    q = S.scenario_params(NETLISTS / "hemorrhage.cir", **params)
    t0, tb, th = q["t0"], q["tb"], q["th"]
    ends = {"base": t0, "10%": t0 + tb + th, "20%": t0 + 2 * (tb + th)}
    out = {}
    for name, t1 in ends.items():
        # the last 12 beats (9 s) of the baseline and of each hold
        m = hemo("hemorrhage", res=res, beats=12, window=(t1 - 9.01, t1 + 0.01))
        sel = (res.time >= t1 - 9.0) & (res.time <= t1)
        for k in ("rsp", "rep", "vusv", "vuev", "hr", "emlv"):
            if f"V({k})" in res:
                m[k] = float(np.mean(res[f"V({k})"][sel]))
        out[name] = m
    return out


def change(ph, key, phase):
    return ph[phase][key] / ph["base"][key] - 1.0


def test_haemorrhage_response_has_the_published_direction_and_size():
    rfx, none = hem_phases(), hem_phases(REFLEX=0)
    vascular = hem_phases(RFX_HEART=0)  # the reflex on the vessels only, HR 80
    for phase in ("10%", "20%"):
        # MAP falls, and the reflex restores part of it (Ursino's loop [R]: -10 % against
        # -24 % without the reflex at 10 %; here -6 % against -15 %)
        d_rfx = change(rfx, "aortic_mean_mmhg", phase)
        d_none = change(none, "aortic_mean_mmhg", phase)
        assert d_none < d_rfx < 0.0
        assert d_rfx - d_none > 0.3 * abs(d_none)
        # the heart rate follows the reflex: hemo's per-beat HR is the reflex's, and it
        # rises; with it (and Emax) MAP and CO fall less than with the vascular arm alone
        assert rfx[phase]["heart_rate_bpm"] == pytest.approx(rfx[phase]["hr"], rel=5e-3)
        assert rfx[phase]["heart_rate_bpm"] > rfx["base"]["heart_rate_bpm"] + 2.0
        assert rfx[phase]["emlv"] > rfx["base"]["emlv"]
        assert d_rfx > change(vascular, "aortic_mean_mmhg", phase)
        assert change(rfx, "cardiac_output_l_min", phase) > change(
            vascular, "cardiac_output_l_min", phase
        )
        # the reflex's effectors: resistances up (SVR +4 % at 10 %, +12 % at 20 %: less than
        # with the vascular arm alone, as the heart's arm restores part of MAP), unstressed
        # volumes down, its heart rate up
        # (without the reflex the resistances are constant; the SVR the hemo formula reads,
        # (MAP - RA)/CO, still moves by ~2 % as the two beds' venous pressures part)
        assert (
            change(rfx, "svr_mmhg_s_per_ml", phase)
            > change(none, "svr_mmhg_s_per_ml", phase) + 0.03
        )
        assert abs(change(none, "svr_mmhg_s_per_ml", phase)) < 0.03
        assert rfx[phase]["vusv"] < rfx["base"]["vusv"] - 40
        assert rfx[phase]["vuev"] < rfx["base"]["vuev"] - 20
        assert rfx[phase]["hr"] > rfx["base"]["hr"]
        # CO and SV fall; the pulse pressure narrows (ATLS class I-II [S])
        assert change(rfx, "cardiac_output_l_min", phase) < -0.05
        pp = {k: v["aortic_systolic_mmhg"] - v["aortic_diastolic_mmhg"] for k, v in rfx.items()}
        assert pp[phase] < pp["base"]
    # the measured small loss (7 %) [S]: SV -14 %, pulse pressure -11 %, HR +4 %; at 10 %
    assert -0.20 < change(rfx, "stroke_volume_ml", "10%") < -0.07
    assert 0.02 < change(rfx, "heart_rate_bpm", "10%") < 0.10
    # ATLS class II (15-30 %) [S]: systolic pressure still normal at 20 % (its HR of
    # 100-120 is not reached: docs/cardio-models.md, "Haemorrhage")
    assert rfx["20%"]["aortic_systolic_mmhg"] > 90
    assert rfx["base"]["aortic_mean_mmhg"] == pytest.approx(98.3, abs=0.5)  # at rest
    assert rfx["base"]["heart_rate_bpm"] == pytest.approx(72.8, abs=0.5)
    # the blood volume falls by exactly the volume bled (the reflex moves blood between
    # stressed and unstressed, never creates it)
    for params in ({}, {"REFLEX": 0}):
        res = run("hemorrhage", **params)
        q = S.scenario_params(NETLISTS / "hemorrhage.cir", **params)
        vol = blood_volume(res, q)
        qb = np.array([bleed_of(q)[0](t) for t in res.time])  # the source's PWL
        bled = np.concatenate([[0.0], np.cumsum(np.diff(res.time) * 0.5 * (qb[1:] + qb[:-1]))])
        assert vol[1] == pytest.approx(q["bv"], abs=1.0)  # BV is the start's volume
        assert bled[-1] == pytest.approx(2 * q["frac"] * q["bv"], rel=1e-3)
        assert np.max(np.abs((vol + bled)[1:] - vol[1])) < 1e-6 * vol[1]


def test_haemorrhage_on_ursinos_protocol_restores_as_his_loop():
    # Ursino's Fig. 9 protocol as the reference reproduces it [R]: 530 mL (10 %) in 5 s,
    # read 80 s later: MAP -10 % (-24 % without the reflex), HR +8.7 %, R_sys +8.7 %, CO
    # -21 % (-23 %). This plant loses less pressure for the same blood (without the reflex
    # MAP -16 %, CO -14 %: Smith's ventricles), so the baroreceptors see less and every
    # reflex response is smaller; relative to the open-loop fall of MAP, the sizes are his
    protocol = {"FRAC": 530 / 5154, "TB": 5.0, "TH": 75.0, "TSTOP": 111.0}

    def response(**params) -> dict[str, float]:
        res = run("hemorrhage", **protocol, **params)
        base = hemo("hemorrhage", res=res, beats=6, window=(25.0, 30.01))
        after = hemo("hemorrhage", res=res, beats=6, window=(105.0, 110.01))
        return {k: after[k] / base[k] - 1.0 for k in base if isinstance(base[k], float) and base[k]}

    rfx, none = response(), response(REFLEX=0)
    fall = -none["aortic_mean_mmhg"]
    assert 0.10 < fall < 0.24  # less than Ursino's 24 %: this plant
    # the share of the fall the reflex restores: Ursino (24 - 10)/24 = 58 %
    assert (rfx["aortic_mean_mmhg"] + fall) / fall == pytest.approx(0.58, abs=0.1)
    # HR and resistance per unit of open-loop MAP fall: Ursino 8.7/24 = 0.36 each
    assert rfx["heart_rate_bpm"] / fall == pytest.approx(0.36, rel=0.2)
    assert rfx["svr_mmhg_s_per_ml"] / fall == pytest.approx(0.36, rel=0.3)
    # CO falls less with the reflex than without, as in his loop (-21 % against -23 %)
    assert none["cardiac_output_l_min"] < rfx["cardiac_output_l_min"] < 0.0


# ---------------------------------------------------------------- exercise


def test_exercise_matches_the_reproduction():
    t_end = 0.9  # two beats at 134 bpm
    res = run("exercise", TSTOP=t_end)
    if "ref_ex" not in _cache:
        _cache["ref_ex"] = S.simulate(S.from_netlist(NETLISTS / "exercise.cir"), t_end)
    ref = _cache["ref_ex"]
    signals = ["V(lv)", "V(sa)", "V(rv)", "V(pa)", "V(vlv)", "V(vrv)"]
    compare(res, ref, signals, t_end, 1e-3, 5e-3)


def test_exercise_against_fresiello():
    ex = hemo("exercise", beats=8)
    rest = hemo("circulation_pathologies", beats=8)
    assert ex["heart_rate_bpm"] == pytest.approx(134.0, rel=1e-3)
    # the prescribed peripheral resistances: Fresiello's 0.9 -> 0.5 (x 0.56); the whole
    # SVR falls a little less (the arterial and venous resistances stay)
    assert 0.55 < ex["svr_mmhg_s_per_ml"] / rest["svr_mmhg_s_per_ml"] < 0.62
    # the output: CO x 1.34 here against Fresiello's x 1.92 (5.3 -> 10.2 L/min): without
    # venoconstriction and the muscle pump the venous return stays (docs: "Exercise")
    ratio = ex["cardiac_output_l_min"] / rest["cardiac_output_l_min"]
    assert 1.25 < ratio < 1.92
    assert ex["stroke_volume_ml"] < rest["stroke_volume_ml"]
    assert ex["ejection_fraction"] > 0.55 and abs(ex["cycle_to_cycle_change"]) < 1e-4


def test_exercise_with_the_reflex_setting_the_heart_rate():
    # the baroreflex meets the vasodilation: it raises HR and Emax (the phase-driven
    # heart), but only as far as MAP falls; Fresiello's 134 bpm needs central command and
    # the reflex's resetting, not modelled (docs: "Exercise")
    ex = hemo("exercise", beats=10, REFLEX=1, TSTOP=90.0)
    rest = hemo("exercise", beats=10, REFLEX=1, K_RS=1.0, TSTOP=90.0)
    assert abs(ex["cycle_to_cycle_change"]) < 1e-3 and abs(rest["cycle_to_cycle_change"]) < 1e-3
    assert rest["heart_rate_bpm"] == pytest.approx(72.8, abs=1.0)  # the reflex's rest
    assert ex["heart_rate_bpm"] > rest["heart_rate_bpm"] + 5.0
    assert ex["heart_rate_bpm"] < 0.75 * 134.0
    assert ex["cardiac_output_l_min"] > rest["cardiac_output_l_min"]
    assert ex["aortic_mean_mmhg"] < rest["aortic_mean_mmhg"]
    # 90 s (~125 beats) of the paced heart, the reflex moving the unstressed volumes
    res = run("exercise", REFLEX=1, TSTOP=90.0)
    vol = blood_volume(res, S.scenario_params(NETLISTS / "exercise.cir", REFLEX=1))[1:]
    assert np.ptp(vol) < 1e-6 * vol[0]


@pytest.mark.slow
def test_exercise_conserves_blood_over_100_beats():
    # the netlist's default: the prescribed 134 bpm and vasodilation, open loop
    q = S.scenario_params(NETLISTS / "exercise.cir")
    res = api.simulate(NETLISTS / "exercise.cir", TSTOP=100 * 60.0 / q["hr"])
    vol = blood_volume(res, q)[1:]
    assert vol[0] == pytest.approx(5154.0, abs=1.0)  # circulation.cir's blood
    assert np.ptp(vol) < 1e-6 * vol[0]


# ---------------------------------------------------------------- pathologies


def test_pathologies_move_the_full_circulation_as_on_the_single_ventricle():
    m = {k: hemo("circulation_pathologies", beats=8, PATHOLOGY=k) for k in range(6)}
    n = m[0]
    # aortic stenosis: LV peak pressure, EDV and stroke work up, SV down
    assert m[1]["lv_peak_pressure_mmhg"] > n["lv_peak_pressure_mmhg"] + 40
    assert m[1]["lv_edv_ml"] > n["lv_edv_ml"]
    assert m[1]["stroke_work_mmhg_ml"] > n["stroke_work_mmhg_ml"]
    assert m[1]["stroke_volume_ml"] < n["stroke_volume_ml"]
    # mitral regurgitation: EDV, total EF and LAP up, forward SV down
    assert m[2]["lv_edv_ml"] > n["lv_edv_ml"] and m[2]["ejection_fraction"] > n["ejection_fraction"]
    assert m[2]["pcwp_mmhg"] > n["pcwp_mmhg"] and m[2]["stroke_volume_ml"] < n["stroke_volume_ml"]
    assert 0.2 < m[2]["regurgitant_fraction"] < 0.6
    # systolic failure: EF below 40 %, EDV and LVEDP up
    assert m[3]["ejection_fraction"] < 0.40
    assert m[3]["lv_edv_ml"] > n["lv_edv_ml"] and m[3]["lv_edp_mmhg"] > n["lv_edp_mmhg"]
    # hypertension: MAP, pulse pressure and ESV up, SV and EF down
    pp = {k: v["aortic_systolic_mmhg"] - v["aortic_diastolic_mmhg"] for k, v in m.items()}
    assert m[4]["aortic_mean_mmhg"] > n["aortic_mean_mmhg"] + 20 and pp[4] > pp[0]
    assert m[4]["lv_esv_ml"] > n["lv_esv_ml"] and m[4]["stroke_volume_ml"] < n["stroke_volume_ml"]
    assert m[4]["ejection_fraction"] < n["ejection_fraction"]
    # diastolic dysfunction: LVEDP and LAP up, EDV and SV down, EF nearly preserved
    assert m[5]["lv_edp_mmhg"] > n["lv_edp_mmhg"] + 2 and m[5]["pcwp_mmhg"] > n["pcwp_mmhg"]
    assert m[5]["lv_edv_ml"] < n["lv_edv_ml"] and m[5]["stroke_volume_ml"] < n["stroke_volume_ml"]
    assert m[5]["ejection_fraction"] == pytest.approx(n["ejection_fraction"], abs=0.03)
    for k, v in m.items():
        assert abs(v["cycle_to_cycle_change"]) < 1e-3, k  # settled in 40 beats


@pytest.mark.slow
@pytest.mark.parametrize("pathology", [1, 2, 3, 4, 5])
def test_pathologies_conserve_blood_over_100_beats(pathology):
    # a stenotic or leaking valve, a weak LV, stiff arteries, a stiff LV: none creates or
    # loses blood (0 is circulation.cir's test)
    path = NETLISTS / "circulation_pathologies.cir"
    q = S.scenario_params(path, PATHOLOGY=pathology)
    res = api.simulate(path, PATHOLOGY=pathology, TSTOP=100 * 60.0 / q["hr"])
    vol = blood_volume(res, q)[1:]
    # circulation.cir's start, so its 5154 mL, but for the stiffer arteries of
    # hypertension: C_SA x K_CSA at the same PSA0 holds (1 - K_CSA).C_SA.PSA0 less
    expected = 5154.0 - (1.0 - q["k_csa"]) * q["c_sa"] * q["psa0"]
    assert vol[0] == pytest.approx(expected, abs=1.0)
    assert np.ptp(vol) < 1e-6 * vol[0]
