"""netlists/circulation.cir, the four-chamber normal adult: circsim's run against the
independent scipy reproduction (circulation_ref.py) by waveform and by metric, the clinical
normal ranges of the reference, blood-volume conservation, the septum's implicit equation,
and the README's command line. The netlist's .PARAM numbers feed the reproduction, so a
changed netlist is re-validated here."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from circulation_ref import ROLES as REF_ROLES
from circulation_ref import from_netlist, septum_volume, simulate, unstressed_volume

from circsim import api
from circsim.hemo import analyze, roles_from_annotations

ROOT = Path(__file__).resolve().parents[2]
NETLIST = ROOT / "netlists" / "circulation.cir"

# The netlist's initial state (its ICs, in the reproduction's state order; transmural
# pressures of the intrathoracic vessels are given back as pressures here).
X0 = (
    111.61156, 102.83514, 56.41944, 52.40648, 90.03955, 32.16754, 88.11317,
    5.78114, 5.7261, 13.07755, 34.48502, 12.28876, 5.25399,
)  # fmt: skip

# Clinical normal adult at rest: circulation-reference.md section 5 (the [S] sources there).
NORMAL = {
    "ra_mean_mmhg": (2, 6),
    "rv_peak_pressure_mmhg": (15, 30),
    "rv_edp_mmhg": (0, 8),
    "pa_systolic_mmhg": (15, 30),
    "pa_diastolic_mmhg": (4, 12),
    "pcwp_mmhg": (4, 12),
    "lv_peak_pressure_mmhg": (90, 140),
    "lv_edp_mmhg": (4, 12),
    "aortic_systolic_mmhg": (90, 140),
    "aortic_diastolic_mmhg": (60, 90),
    "aortic_mean_mmhg": (70, 100),
    "cardiac_output_l_min": (4, 8),
    "stroke_volume_ml": (50, 100),
    "heart_rate_bpm": (60, 100),
    "svr_mmhg_s_per_ml": (0.6, 0.9),
    "pvr_mmhg_s_per_ml": (0.03, 0.19),
    "ejection_fraction": (0.52, 0.74),
    "rv_ejection_fraction": (0.50, 1.0),
}


@functools.cache
def run(**params):
    return api.simulate(NETLIST, **params)


def roles() -> dict[str, str]:
    return roles_from_annotations(api.load(NETLIST).annotations, str(NETLIST))


@functools.cache
def reference(t_end: float = 7.5):
    return simulate(from_netlist(NETLIST), t_end, X0)


def blood_volume(res, p) -> np.ndarray:
    """Chambers + every compliance's stressed volume + the unstressed volumes (mL)."""
    th = res["V(th)"]
    return (
        res["V(vlv)"]
        + res["V(vrv)"]
        + res["V(vla)"]
        + res["V(vra)"]
        + p.c_sa * res["V(sa)"]
        + (p.c_sp + p.c_ep) * res["V(per)"]
        + p.c_sv * res["V(sv)"]
        + p.c_ev * res["V(ev)"]
        + p.c_pa * (res["V(pa)"] - th)
        + p.c_pp * (res["V(pp)"] - th)
        + p.c_pv * (res["V(pv)"] - th)
        + unstressed_volume(p)
    )


def in_range(m: dict) -> dict:
    return {k: m[k] for k, (lo, hi) in NORMAL.items() if not lo <= m[k] <= hi}


def test_reproduction_sits_in_the_clinical_normal_ranges():
    # scipy only: the parameter set itself, before circsim's engine is involved
    m = analyze(reference(), REF_ROLES).metrics
    assert in_range(m) == {}
    assert abs(m["cycle_to_cycle_change"]) < 1e-5  # the ICs are the periodic steady state
    assert m["rv_stroke_volume_ml"] == pytest.approx(m["stroke_volume_ml"], rel=1e-4)


def test_hemo_of_the_netlist_sits_in_the_clinical_normal_ranges():
    res = run()
    m = analyze(res, roles()).metrics
    assert in_range(m) == {}
    assert m["aortic_valve_opening_fraction"] == 1.0
    assert m["pulsatility_index"] is None  # no pump
    # both ventricles eject the same volume at the periodic steady state
    assert m["rv_stroke_volume_ml"] == pytest.approx(m["stroke_volume_ml"], rel=1e-3)
    assert abs(m["cycle_to_cycle_change"]) < 1e-4


def test_reproduction_starts_from_the_netlists_initial_state():
    # X0 above is copied from the netlist's ICs; hold the two equal
    res = run()
    names = ["V(vlv)", "V(vrv)", "V(vla)", "V(vra)", "V(sa)", None, "V(per)", "V(sv)", "V(ev)"]
    names += ["V(pa)", None, "V(pp)", "V(pv)"]
    for name, x in zip(names, X0, strict=True):
        if name:
            # the first step is 10 µs in: the ventricles fill by ~2e-3 mL in it
            assert res[name][1] == pytest.approx(x, abs=5e-3), name


def test_waveforms_match_the_independent_reproduction():
    res, ref = run(), reference()
    grid = np.linspace(0.01, 7.5, 7500)
    worst = {}
    for sig, (nrmse_max, err_max) in {
        **dict.fromkeys(
            ["V(lv)", "V(rv)", "V(la)", "V(ra)", "V(sa)", "V(pa)", "V(sv)", "V(pv)"],
            (1e-3, 5e-3),
        ),
        **dict.fromkeys(["V(vlv)", "V(vrv)", "V(vla)", "V(vra)", "V(vspt)"], (1e-3, 5e-3)),
        # valve flows open in a fast mode (R.C ~ 5 ms); their peaks are judged on range
        **dict.fromkeys(["I(v_ao)", "I(v_mi)", "I(v_tr)", "I(v_pu)"], (2e-3, 5e-2)),
    }.items():
        a = np.interp(grid, res.time, res[sig])
        b = np.interp(grid, ref.time, ref[sig])
        span = np.ptp(b)
        nrmse = np.sqrt(np.mean((a - b) ** 2)) / span
        err = np.max(np.abs(a - b)) / span
        worst[sig] = (nrmse, err)
        assert nrmse < nrmse_max and err < err_max, (sig, nrmse, err)
    mc = analyze(res, roles()).metrics
    mr = analyze(ref, REF_ROLES).metrics
    for k in NORMAL:
        # end-diastolic pressures sit where the pressure moves fastest: 0.02 mmHg more
        assert mc[k] == pytest.approx(mr[k], rel=2e-3, abs=0.02 if "mmhg" in k else 0), k


def test_septum_solves_its_implicit_equation():
    # V(vspt) from the circuit satisfies P_spt(V_spt) = P_lvf - P_rvf (reproduction's Newton)
    res, p = run(), from_netlist(NETLIST)
    tc = 60.0 / p.hr
    for t in np.linspace(0.1, 2.9, 15):
        i = int(np.searchsorted(res.time, t))
        tm = res.time[i] % tc
        e = np.exp(-p.eb * (tm - p.ec) ** 2)
        vs = septum_volume(p, e, res["V(vlv)"][i], res["V(vrv)"][i])
        assert res["V(vspt)"][i] == pytest.approx(vs, abs=1e-6)


def test_blood_volume_is_about_five_litres_and_conserved():
    res, p = run(), from_netlist(NETLIST)
    vol = blood_volume(res, p)[1:]  # row 0 of a UIC run holds 0 for non-capacitor nodes
    assert 4700 <= vol[0] <= 5600  # 70 mL/kg
    stressed = vol[0] - unstressed_volume(p)  # the atrial V0 are unstressed too
    assert 1500 <= stressed <= 1900  # the reference's model range of stressed volume
    assert np.ptp(vol) < 1e-6 * vol[0]  # 10 beats


@pytest.mark.slow
def test_blood_volume_is_conserved_over_100_beats():
    p = from_netlist(NETLIST)
    res = api.simulate(NETLIST, TSTOP=100 * 60.0 / p.hr)
    vol = blood_volume(res, p)[1:]
    assert np.ptp(vol) < 1e-6 * vol[0]
    m = analyze(res, roles(), beats=5).metrics
    assert abs(m["cycle_to_cycle_change"]) < 1e-4  # still on its periodic steady state


def test_runs_from_the_readme_command_line(tmp_path):
    out = tmp_path / "circ.csv"
    env = dict(os.environ)  # as a user types it
    env["PYTHONPATH"] = str(ROOT)
    r = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "run", "netlists/circulation.cir", "-o", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    header = out.read_text().splitlines()[0].lower()
    assert "v(vlv)" in header and "i(v_pu)" in header


def test_smith2004_alone_matches_the_reference_reproduction():
    # The ventricular block in Smith's own loop (netlists/smith2004.cir) against the
    # reference's independent reproduction [R] (circulation-reference.md section 1); Smith's
    # valve inertances are left out here (ideal valves), hence 3 % rather than closer.
    path = ROOT / "netlists" / "smith2004.cir"
    res = api.simulate(path)
    m = analyze(res, roles_from_annotations(api.load(path).annotations, str(path))).metrics
    published = {
        "lv_peak_pressure_mmhg": 119.0,
        "rv_peak_pressure_mmhg": 26.0,
        "aortic_systolic_mmhg": 116.5,
        "aortic_diastolic_mmhg": 79.0,
        "aortic_mean_mmhg": 97.8,
        "pa_systolic_mmhg": 25.7,
        "pa_diastolic_mmhg": 7.8,
        "lv_edv_ml": 112.0,
        "lv_esv_ml": 46.0,
        "rv_edv_ml": 112.0,
        "rv_esv_ml": 46.0,
        "stroke_volume_ml": 66.0,
        "ejection_fraction": 0.59,
        "cardiac_output_l_min": 5.28,
    }
    for k, v in published.items():
        assert m[k] == pytest.approx(v, rel=0.03), k
    # "pulmonary vein ~ 2 and vena cava ~ 2 mmHg: the low filling pressures are intrinsic"
    assert m["pcwp_mmhg"] == pytest.approx(2.0, abs=0.5)
    assert m["ra_mean_mmhg"] == pytest.approx(2.0, abs=0.5)
    vol = (
        res["V(vlv)"]
        + res["V(vrv)"]
        + res["V(ao)"] / 0.6913
        + res["V(vc)"] / 0.0059
        + (res["V(pa)"] - res["V(th)"]) / 0.369
        + (res["V(pu)"] - res["V(th)"]) / 0.0073
    )[1:]
    assert vol[0] == pytest.approx(1500.0, abs=1e-6)
    assert np.ptp(vol) < 1e-6 * 1500.0
