"""netlists/circulation_reflex.cir, the circulation with Ursino's baroreflex closing the loop
and a heart rate that varies during the run: circsim against the independent scipy
reproduction (reflex_ref.py) by waveform while the reflex moves the heart rate, the phase
blocks against circulation.cir at Smith's fixed rate, `hemo`'s per-beat heart rate against
the closed form of a heart-rate ramp, the settled state against the clinical ranges and
Ursino's closed loop, and blood-volume conservation (the unstressed volumes included)."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
import reflex_ref as R
import scenario_ref as S
from test_circulation import in_range
from test_scenarios import blood_volume

from circsim import api
from circsim.hemo import analyze, roles_from_annotations

ROOT = Path(__file__).resolve().parents[2]
NETLIST = ROOT / "netlists" / "circulation_reflex.cir"
CIRCULATION = ROOT / "netlists" / "circulation.cir"
BODY = ROOT / "netlists" / "lib" / "circulation.inc"

# circulation.inc's reflex start (RFX_STATE=1), in reflex_ref's order of the chains
REFLEX_START = tuple(f"RFX_{k}" for k in "Y FES2 FES5 FEV DE DR DV DTS DTV".split())


def at_rest(pressure: float) -> dict[str, float]:
    """The reflex's resting state at a constant pressure as RFX_* overrides: a start the
    loop is not settled on, so the reflex moves the heart rate."""
    s = R.reflex_steady_state(R.Params().reflex, pressure)
    chains = (s[0], s[1], s[9], s[17], *s[25:30])
    return dict(zip(REFLEX_START, (float(c) for c in chains), strict=True))


def roles() -> dict[str, str]:
    return roles_from_annotations(api.load(NETLIST).annotations, str(NETLIST))


def volume(res, **params) -> np.ndarray:
    return blood_volume(res, S.scenario_params(NETLIST, **params))


@functools.cache
def run(**params):
    return api.simulate(NETLIST, **params)


def test_moving_heart_rate_matches_the_reproduction():
    # the reflex starts at rest for 80 mmHg while the plant sits at 92: it slows the heart
    # and relaxes the vessels over the window, every beat a different length
    start = at_rest(80.0)
    span = 8.0
    res = run(TSTOP=span, **start)
    ref = S.simulate(S.from_netlist(NETLIST, **start), span)
    hr = np.asarray(ref["V(hr)"])
    assert np.ptp(hr) > 5.0, np.ptp(hr)  # the heart rate moves by several bpm
    grid = np.linspace(0.01, span, int(1000 * span))
    for sig, (nrmse_max, err_max) in {
        **dict.fromkeys(["V(lv)", "V(rv)", "V(la)", "V(ra)", "V(sa)", "V(pa)"], (1e-3, 5e-3)),
        **dict.fromkeys(["V(vlv)", "V(vrv)", "V(vspt)", "V(sv)", "V(ev)"], (1e-3, 5e-3)),
        **dict.fromkeys(["V(hr)", "V(emlv)", "V(rsp)", "V(vusv)", "V(phi)"], (1e-4, 5e-4)),
        **dict.fromkeys(["I(v_ao)", "I(v_mi)", "I(v_tr)", "I(v_pu)"], (2e-3, 5e-2)),
    }.items():
        a = np.interp(grid, res.time, res[sig])
        b = np.interp(grid, ref.time, ref[sig])
        scale = np.ptp(b) or 1.0
        nrmse = np.sqrt(np.mean((a - b) ** 2)) / scale
        err = np.max(np.abs(a - b)) / scale
        assert nrmse < nrmse_max and err < err_max, (sig, nrmse, err)
    # every beat starts where the phase crosses an integer: a located time point
    phi = np.asarray(res["V(phi)"])
    for k in range(1, int(phi[-1]) + 1):
        assert np.min(np.abs(phi - k)) < 1e-6, k


def test_settled_state_is_normal_and_near_ursinos_closed_loop():
    res = run()
    m = analyze(res, roles(), beats=10).metrics
    assert in_range(m) == {}
    assert abs(m["cycle_to_cycle_change"]) < 1e-4  # settled from the first beat
    # Ursino's basal closed loop as reproduced in the reference [R] (its published values
    # were not verified): HR 70.9 bpm, mean SAP 100.4 mmHg; CO differs (docs: Smith's
    # ventricles eject more at clinical filling pressures, as in circulation.cir)
    assert m["heart_rate_bpm"] == pytest.approx(70.9, rel=0.05)
    assert m["aortic_mean_mmhg"] == pytest.approx(100.4, rel=0.05)
    # the reflex's effectors at its working point: near Ursino's basal table
    assert res["V(emlv)"][-1] == pytest.approx(2.95, rel=0.05)
    assert res["V(rsp)"][-1] == pytest.approx(3.307, rel=0.05)
    assert res["V(vusv)"][-1] == pytest.approx(1121, rel=0.05)


def test_blood_volume_is_conserved_with_moving_unstressed_volumes():
    start = at_rest(80.0)
    res = run(TSTOP=8.0, **start)
    vol = volume(res, **start)[1:]
    # circulation.cir's blood, whatever the reflex's start (its veins' PSV0, PEV0 are
    # pressures at the basal unstressed volumes)
    assert vol[0] == pytest.approx(5154.0, abs=1.0)
    assert np.ptp(res["V(vusv)"]) > 5.0  # the reflex moves blood into the splanchnic veins
    assert np.ptp(vol) < 1e-6 * vol[0]


@pytest.mark.slow
def test_blood_volume_is_conserved_over_100_beats():
    res = api.simulate(NETLIST, TSTOP=100 * 60.0 / 72.8)
    vol = volume(res)[1:]
    assert np.ptp(vol) < 1e-6 * vol[0]
    m = analyze(res, roles(), beats=5).metrics
    assert abs(m["cycle_to_cycle_change"]) < 1e-4


def _phase_driven(hr: str) -> str:
    """circulation.cir (its body, lib/circulation.inc) with its chambers on the phase blocks,
    the phase paced by `hr` (a source's value), the reflex's outputs fixed at their
    reference (Smith's) values."""
    text = (
        "phase-driven circulation\n"
        + BODY.read_text()
        + "\n.PARAM TSTOP=7.5\n.TRAN 1m {TSTOP} UIC\n.END\n"
    )
    text = text.replace(
        "V_TH th 0 {PTH}",
        f"V_TH th 0 {{PTH}}\nV_HR hr 0 {hr}\nE_HP hp 0 VALUE={{60/MAX(V(hr),1)}}\n"
        "X_PH hr phi CARDIAC_PHASE\nV_EL emlv 0 2.95\nV_ER emrv 0 1.75",
    )
    for atrium in ("X_RA ra vra th ATRIUM", "X_LA la vla th ATRIUM"):
        text = text.replace(atrium, atrium.replace("th ATRIUM", "th phi hp ATRIUM_PH"))
    text = text.replace(
        "X_VEN lv rv vlv vrv vspt th SMITH_VENTRICLES PARAMS: HR={HR} EB={EB} EC={EC}",
        "X_VEN lv rv vlv vrv vspt th phi hp emlv emrv SMITH_VENTRICLES_PH PARAMS: EB={EB} EC={EC}",
    )
    text = text.replace(" HR={HR} TA0={TA0}", " TA0={TA0}")
    return text.replace('.INCLUDE "cardio.lib"', f'.INCLUDE "{ROOT}/netlists/lib/cardio.lib"')


def test_phase_blocks_at_smiths_rate_are_circulation_cir():
    # at 80 bpm the phase's beat is Smith's 0.75 s and the time scale 1: the same circuit,
    # its corners located as events instead of breakpoints
    span = 7.5
    a = api.simulate(_phase_driven("80"), TSTOP=span)
    b = api.simulate(CIRCULATION, TSTOP=span)
    grid = np.linspace(0.01, span, 2000)
    for sig in ("V(lv)", "V(rv)", "V(la)", "V(ra)", "V(sa)", "V(pa)", "V(vlv)", "V(vrv)"):
        x = np.interp(grid, a.time, a[sig])
        y = np.interp(grid, b.time, b[sig])
        assert np.sqrt(np.mean((x - y) ** 2)) / np.ptp(y) < 2e-4, sig


def test_hemo_measures_a_heart_rate_ramp_beat_by_beat():
    # HR = 60 + 3t bpm: phi = t + t^2/40, beat k starts at t_k = 20(sqrt(1 + k/10) - 1)
    res = api.simulate(_phase_driven("PWL(0 60 20 120)"), TSTOP=20.0)
    path = CIRCULATION
    report = analyze(res, roles_from_annotations(api.load(path).annotations, str(path)), beats=30)
    starts = [20 * (math.sqrt(1 + k / 10) - 1) for k in range(40)]
    exact = {round(a, 6): 60 / (b - a) for a, b in zip(starts[:-1], starts[1:], strict=True)}
    checked = 0
    for beat in report.beats:
        # the LV upstroke comes a little after the phase's beat start: pair them up
        k = min(exact, key=lambda s: abs(s - beat.start + 0.15))
        assert beat.metrics["heart_rate_bpm"] == pytest.approx(exact[k], rel=0.01), beat.start
        checked += 1
    assert checked >= 20
    hrs = [b.metrics["heart_rate_bpm"] for b in report.beats]
    assert hrs[-1] - hrs[0] > 25  # it follows the ramp
