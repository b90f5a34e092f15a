"""circsim.hemo on synthetic cycles whose metrics are known in closed form (hemo_synth)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hemo_synth import ROLES, Phases, make_beats

from circsim.errors import UsageError
from circsim.hemo import KEYS, analyze
from circsim.results.waveforms import Result

REL = 2e-4  # trapezoid error of half-sines on ~1500 random points per beat


def steady(nb=10, edv=130.0, sv=70.0, **kw):
    return make_beats([edv] * (nb + 1), [sv] * nb, **kw)


def test_steady_rectangle_loop_all_metrics():
    ph = Phases()
    rep = analyze(steady(ph=ph), ROLES)
    m = rep.metrics
    assert set(m) == set(KEYS)
    assert rep.beat_source == "lv_pressure"
    assert m["beats_analyzed"] == 4  # 9 complete beats, the first half dropped
    assert m["heart_rate_bpm"] == pytest.approx(75.0, rel=1e-9)
    assert m["stroke_volume_ml"] == pytest.approx(70.0, rel=REL)
    assert m["cardiac_output_l_min"] == pytest.approx(70.0 * 75 / 1000, rel=REL)
    assert m["lv_edv_ml"] == pytest.approx(130.0, rel=1e-9)
    assert m["lv_esv_ml"] == pytest.approx(60.0, rel=1e-9)
    assert m["ejection_fraction"] == pytest.approx(70.0 / 130.0, rel=1e-6)
    assert m["lv_edp_mmhg"] == pytest.approx(ph.p_fill, abs=1e-6)
    assert m["lv_peak_pressure_mmhg"] == pytest.approx(ph.p_eject)
    assert m["aortic_systolic_mmhg"] == pytest.approx(120.0, abs=1e-3)
    assert m["aortic_diastolic_mmhg"] == pytest.approx(80.0, abs=1e-3)
    assert m["aortic_mean_mmhg"] == pytest.approx(100.0, abs=1e-3)
    assert m["stroke_work_mmhg_ml"] == pytest.approx((ph.p_eject - ph.p_fill) * 70.0, rel=1e-6)
    assert m["regurgitant_fraction"] == pytest.approx(0.0, abs=1e-12)
    assert m["pump_flow_l_min"] is None
    assert m["cycle_to_cycle_change"] == pytest.approx(0.0, abs=1e-9)
    assert len(rep.beats) == 4
    assert rep.beats[-1].end - rep.beats[-1].start == pytest.approx(0.8)


def test_other_heart_rate_and_beats_option():
    ph = Phases(period=0.6, t_ivc=0.04, t_ej=0.22, t_ivr=0.04)
    rep = analyze(steady(nb=12, ph=ph, sv=55.0), ROLES, beats=7)
    assert rep["beats_analyzed"] == 7
    assert rep["heart_rate_bpm"] == pytest.approx(100.0)
    assert rep["cardiac_output_l_min"] == pytest.approx(55.0 * 100 / 1000, rel=REL)


def test_beats_more_than_available_uses_all_and_warns():
    rep = analyze(steady(nb=4), ROLES, beats=10)
    assert rep["beats_analyzed"] == 3
    assert any("3 complete beats" in w for w in rep.warnings)


def test_transient_is_excluded_and_cycle_change_reported():
    nb = 12
    edv = [130.0 + 30.0 * math.exp(-k / 4.0) for k in range(nb + 1)]
    rep = analyze(make_beats(edv, [70.0] * nb), ROLES)
    # complete beats start at beats 0..10 (the 12th has no following onset)
    analysed = [b.metrics["lv_edv_ml"] for b in rep.beats]
    assert analysed == pytest.approx(edv[6:11], rel=1e-9)
    assert rep["lv_edv_ml"] == pytest.approx(np.mean(edv[6:11]), rel=1e-9)
    assert rep["cycle_to_cycle_change"] == pytest.approx((edv[10] - edv[9]) / edv[9], rel=1e-6)
    assert any("steady state" in w for w in rep.warnings)


def test_mitral_regurgitation_fraction_and_loop():
    ph = Phases()
    nb, sv, rv = 8, 50.0, 30.0
    rep = analyze(make_beats([140.0] * (nb + 1), [sv] * nb, rvol=[rv] * nb, ph=ph), ROLES)
    m = rep.metrics
    assert m["stroke_volume_ml"] == pytest.approx(sv, rel=REL)  # forward only
    assert m["lv_esv_ml"] == pytest.approx(140.0 - sv - rv, rel=1e-9)
    assert m["ejection_fraction"] == pytest.approx((sv + rv) / 140.0, rel=1e-6)
    assert m["regurgitant_fraction"] == pytest.approx(rv / (sv + rv), rel=REL)
    assert m["stroke_work_mmhg_ml"] == pytest.approx((ph.p_eject - ph.p_fill) * (sv + rv), rel=1e-6)


def test_pump_flow_adds_to_cardiac_output():
    nb, sv = 10, 30.0
    rep = analyze(
        make_beats([150.0] * (nb + 1), [sv] * nb, pump=(40.0, 10.0)),
        {
            **ROLES,
            "pump_flow": "I(vpump)",
        },
    )
    assert rep["pump_flow_l_min"] == pytest.approx(40.0 * 0.06, rel=REL)
    assert rep["stroke_volume_ml"] == pytest.approx(sv + 40.0 * 0.8, rel=REL)
    assert rep["cardiac_output_l_min"] == pytest.approx((sv / 0.8 + 40.0) * 0.06, rel=REL)


def test_closed_aortic_valve_full_support_beats_from_lv_pressure():
    nb = 10
    res = make_beats([150.0] * (nb + 1), [0.0] * nb, pump=(60.0, 20.0))
    rep = analyze(res, {**ROLES, "pump_flow": "I(vpump)"})
    assert rep.beat_source == "lv_pressure"
    assert rep["heart_rate_bpm"] == pytest.approx(75.0)
    assert rep["cardiac_output_l_min"] == pytest.approx(60.0 * 0.06, rel=REL)
    assert rep["regurgitant_fraction"] == pytest.approx(0.0, abs=1e-12)


def test_beats_from_aortic_flow_when_no_lv_pressure():
    roles = {"aortic_flow": "I(vao)", "aortic_pressure": "V(ao)", "lv_volume": "V(vol)"}
    rep = analyze(steady(), roles)
    assert rep.beat_source == "aortic_flow"
    m = rep.metrics
    assert m["heart_rate_bpm"] == pytest.approx(75.0)
    assert m["stroke_volume_ml"] == pytest.approx(70.0, rel=REL)
    assert m["lv_edv_ml"] == pytest.approx(130.0)
    for k in ("lv_edp_mmhg", "lv_peak_pressure_mmhg", "stroke_work_mmhg_ml", "pump_flow_l_min"):
        assert m[k] is None, k


def test_only_pressure_and_volume_uses_volume_change_for_sv():
    rep = analyze(steady(), {"lv_pressure": "V(lv)", "lv_volume": "V(vol)"})
    assert rep["stroke_volume_ml"] == pytest.approx(70.0, rel=1e-9)
    assert rep["cardiac_output_l_min"] == pytest.approx(70.0 * 0.075, rel=1e-9)
    assert rep["aortic_mean_mmhg"] is None
    assert rep["regurgitant_fraction"] is None


def test_edp_from_mitral_flow_without_volume():
    ph = Phases()
    rep = analyze(steady(ph=ph), {"lv_pressure": "V(lv)", "mitral_flow": "I(vmi)"})
    assert rep["lv_edp_mmhg"] == pytest.approx(ph.p_fill, abs=1e-6)
    assert rep["lv_edv_ml"] is None and rep["ejection_fraction"] is None


def test_negated_signal_name():
    res = steady()
    res.signals["I(vrev)"] = -res.signals["I(vao)"]
    rep = analyze(res, {"aortic_flow": "-I(vrev)", "lv_pressure": "V(lv)"})
    assert rep["stroke_volume_ml"] == pytest.approx(70.0, rel=REL)


def test_case_insensitive_signal_lookup():
    rep = analyze(steady(), {"lv_pressure": "v(LV)", "aortic_flow": "vao#branch"})
    assert rep["stroke_volume_ml"] == pytest.approx(70.0, rel=REL)


def test_stepped_result_gives_one_report_per_run():
    r1 = steady(sv=60.0)
    r2 = steady(sv=80.0)
    r1.params, r2.params = {"rs": 1.0}, {"rs": 2.0}
    top = Result(time=np.zeros(0), runs=[r1, r2])
    rep = analyze(top, ROLES)
    assert [r.params for r in rep.runs] == [{"rs": 1.0}, {"rs": 2.0}]
    assert [r["stroke_volume_ml"] for r in rep.runs] == pytest.approx([60.0, 80.0], rel=REL)


def test_no_beats_in_flat_signals():
    t = np.linspace(0, 5, 500)
    res = Result(time=t, signals={"V(lv)": np.full_like(t, 10.0), "V(ao)": np.full_like(t, 90)})
    rep = analyze(res, {"lv_pressure": "V(lv)", "aortic_pressure": "V(ao)"})
    assert rep["beats_analyzed"] == 0
    assert rep["heart_rate_bpm"] is None
    assert rep.warnings


def test_unknown_role_and_missing_signal_are_usage_errors():
    res = steady(nb=3)
    with pytest.raises(UsageError, match="unknown hemodynamic role"):
        analyze(res, {"lv_presure": "V(lv)"})
    with pytest.raises(UsageError, match="no signal"):
        analyze(res, {"lv_pressure": "V(nowhere)"})
    with pytest.raises(UsageError, match="at least 1"):
        analyze(res, ROLES, beats=0)


def test_to_dict_has_exactly_the_keys_and_json_values():
    d = analyze(steady(), ROLES).to_dict()
    assert list(d) == list(KEYS)
    assert isinstance(d["beats_analyzed"], int)
    assert d["pump_flow_l_min"] is None
    d2 = analyze(steady(), ROLES).to_dict(per_beat=True)
    assert len(d2["per_beat"]) == 4 and "start_s" in d2["per_beat"][0]


def test_ripple_within_the_hysteresis_band_does_not_split_beats():
    res = steady()
    t = res.time
    # ±5 mmHg at 500 Hz: many crossings of the upstroke level in every beat
    res.signals["V(lv)"] = res.signals["V(lv)"] + 5.0 * np.sin(2 * np.pi * 500 * t)
    rep = analyze(res, {"lv_pressure": "V(lv)", "lv_volume": "V(vol)"})
    assert len(rep.beats) == 4
    assert rep["heart_rate_bpm"] == pytest.approx(75.0, rel=1e-3)


def right_heart(nb=10, edv=130.0, sv=70.0, ph=None):
    """The synthetic LV beats plus an RV with the same volumes at RV pressures (same time
    grid: same seed and phases), PA 25/9 (mean 17), RA 4 + 1·sin (mean 4), LA 9."""
    ph = ph or Phases()
    left = steady(nb=nb, edv=edv, sv=sv, ph=ph)
    rv = steady(nb=nb, edv=edv, sv=sv, ph=Phases(**{**ph.__dict__, "p_fill": 4.0, "p_eject": 25.0}))
    assert np.array_equal(left.time, rv.time)
    t = left.time
    w = 2 * np.pi * t / ph.period
    sig = dict(left.signals)
    sig.update(
        {
            "V(rv)": rv["V(lv)"],
            "V(vrv)": rv["V(vol)"],
            "I(vpu)": rv["I(vao)"],
            "V(pa)": 17.0 + 8.0 * np.sin(w),
            "V(ra)": 4.0 + np.sin(w),
        }
    )
    roles = {
        **ROLES,
        "atrial_pressure": "V(la)",
        "rv_pressure": "V(rv)",
        "rv_volume": "V(vrv)",
        "pulmonary_flow": "I(vpu)",
        "pa_pressure": "V(pa)",
        "ra_pressure": "V(ra)",
    }
    return Result(time=t, signals=sig), roles


def test_right_heart_metrics_in_closed_form():
    ph = Phases()
    res, roles = right_heart(ph=ph)
    m = analyze(res, roles).metrics
    q = 70.0 / ph.period  # mean output, mL/s
    assert m["rv_edv_ml"] == pytest.approx(130.0, rel=1e-9)
    assert m["rv_esv_ml"] == pytest.approx(60.0, rel=1e-9)
    assert m["rv_ejection_fraction"] == pytest.approx(70.0 / 130.0, rel=1e-6)
    assert m["rv_stroke_volume_ml"] == pytest.approx(70.0, rel=REL)
    assert m["rv_edp_mmhg"] == pytest.approx(4.0, abs=1e-6)
    assert m["rv_peak_pressure_mmhg"] == pytest.approx(25.0)
    assert m["pa_systolic_mmhg"] == pytest.approx(25.0, abs=1e-3)
    assert m["pa_diastolic_mmhg"] == pytest.approx(9.0, abs=1e-3)
    assert m["pa_mean_mmhg"] == pytest.approx(17.0, abs=1e-3)
    assert m["ra_mean_mmhg"] == pytest.approx(4.0, abs=1e-3)
    assert m["pcwp_mmhg"] == pytest.approx(9.0, abs=1e-9)
    assert m["svr_mmhg_s_per_ml"] == pytest.approx((100.0 - 4.0) / q, rel=REL)
    assert m["pvr_mmhg_s_per_ml"] == pytest.approx((17.0 - 9.0) / q, rel=REL)
    assert m["aortic_valve_opening_fraction"] == 1.0
    assert m["pulsatility_index"] is None
    # without the pulmonary flow, the RV stroke volume is EDV - ESV
    roles.pop("pulmonary_flow")
    assert analyze(res, roles)["rv_stroke_volume_ml"] == pytest.approx(70.0, rel=1e-9)
    # without the RA pressure there is no SVR (no CVP to subtract); the rest stays
    roles.pop("ra_pressure")
    m2 = analyze(res, roles).metrics
    assert m2["svr_mmhg_s_per_ml"] is None and m2["ra_mean_mmhg"] is None
    assert m2["pvr_mmhg_s_per_ml"] == pytest.approx(m["pvr_mmhg_s_per_ml"], rel=REL)


def test_pump_pulsatility_and_a_shut_aortic_valve():
    ph = Phases()
    nb = 10
    # full support: no aortic ejection, the pump takes 60 mL/s +- 10 (PI = 20/60)
    res = make_beats([130.0] * (nb + 1), [0.0] * nb, ph=ph, pump=(60.0, 10.0))
    m = analyze(res, {**ROLES, "pump_flow": "I(vpump)"}).metrics
    assert m["aortic_valve_opening_fraction"] == 0.0
    assert m["pulsatility_index"] == pytest.approx(20.0 / 60.0, rel=1e-3)
    # partial support: the valve opens every beat
    res = make_beats([130.0] * (nb + 1), [40.0] * nb, ph=ph, pump=(30.0, 5.0))
    m = analyze(res, {**ROLES, "pump_flow": "I(vpump)"}).metrics
    assert m["aortic_valve_opening_fraction"] == 1.0
    assert m["pulsatility_index"] == pytest.approx(10.0 / 30.0, rel=1e-3)


def test_window_analyses_one_phase_of_the_record():
    # ten beats of SV 60 then ten of SV 80: a window over each phase reads that phase,
    # exactly as a record of that phase alone (closed form: the synthetic SV)
    res = make_beats([130.0] * 21, [60.0] * 10 + [80.0] * 10)
    T = Phases().period
    first = analyze(res, ROLES, window=(0.0, 10 * T)).metrics
    second = analyze(res, ROLES, beats=4, window=(10 * T, 20 * T)).metrics
    assert first["stroke_volume_ml"] == pytest.approx(60.0, rel=1e-4)
    assert second["stroke_volume_ml"] == pytest.approx(80.0, rel=1e-4)
    assert second["beats_analyzed"] == 4
    whole = analyze(res, ROLES).metrics  # the second half of the record: phase two
    assert whole["stroke_volume_ml"] == pytest.approx(80.0, rel=1e-4)
    with pytest.raises(UsageError, match="fewer than 3 points"):
        analyze(res, ROLES, window=(100.0, 101.0))
    with pytest.raises(UsageError, match="start must be before"):
        analyze(res, ROLES, window=(2.0, 1.0))
