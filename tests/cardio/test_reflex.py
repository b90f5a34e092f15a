"""netlists/circulation_reflex.cir, the circulation with Ursino's baroreflex closing the loop
and a heart rate that varies during the run: circsim against the independent scipy
reproduction (reflex_ref.py) by waveform while the reflex moves the heart rate, the phase
blocks against circulation.cir at Smith's fixed rate, `hemo`'s per-beat heart rate against
the closed form of a heart-rate ramp, the settled state against the clinical ranges and
Ursino's closed loop, and blood-volume conservation (the unstressed volumes included)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import reflex_ref as R
from cardio_ref import netlist_params
from test_circulation import in_range

from circsim import api
from circsim.hemo import analyze, roles_from_annotations

ROOT = Path(__file__).resolve().parents[2]
NETLIST = ROOT / "netlists" / "circulation_reflex.cir"
CIRCULATION = ROOT / "netlists" / "circulation.cir"
BODY = ROOT / "netlists" / "lib" / "circulation.inc"

# The netlist's plant initial state (its ICs, in reflex_ref's order: transmural pressures of
# the intrathoracic vessels given back as pressures); the reflex's comes from its .PARAMs.
PLANT_X0 = (
    129.17041, 117.82188, 69.143681, 58.9943, 93.151886, 30.865971, 91.302113,
    6.4219146, 6.2730358, 13.937945, 33.560173, 13.173155, 6.4768577,
)  # fmt: skip
REFLEX_START = ("ref_y", "ref_fes2", "ref_fes5", "ref_fev", "ref_de", "ref_dr", "ref_dv")
REFLEX_START += ("ref_dts", "ref_dtv")


def reflex_x0(values: dict[str, float]) -> np.ndarray:
    """The reflex's 30 states from the netlist's REF_* values (each chain uniform)."""
    v = [values[k] for k in REFLEX_START]
    return np.concatenate([[v[0]], np.full(8, v[1]), np.full(8, v[2]), np.full(8, v[3]), v[4:]])


def start_values(pressure: float | None = None) -> dict[str, float]:
    """The netlist's REF_* start, or the reflex's resting state at a constant pressure (a
    start the loop is not settled on: the reflex then moves the heart rate)."""
    q = netlist_params(NETLIST)
    if pressure is None:
        return {k: q[k] for k in REFLEX_START}
    s = R.reflex_steady_state(R.from_netlist(NETLIST), pressure)
    chains = (s[0], s[1], s[9], s[17], *s[25:30])
    return dict(zip(REFLEX_START, (float(c) for c in chains), strict=True))


def roles() -> dict[str, str]:
    return roles_from_annotations(api.load(NETLIST).annotations, str(NETLIST))


def blood_volume(res, p: R.Params) -> np.ndarray:
    """Chambers + stressed volumes + unstressed ones, the veins' being the reflex's V(vu)."""
    pl = p.plant
    th = res["V(th)"]
    return (
        res["V(vlv)"]
        + res["V(vrv)"]
        + res["V(vla)"]
        + res["V(vra)"]
        + pl.c_sa * res["V(sa)"]
        + (pl.c_sp + pl.c_ep) * res["V(per)"]
        + pl.c_sv * res["V(sv)"]
        + pl.c_ev * res["V(ev)"]
        + pl.c_pa * (res["V(pa)"] - th)
        + pl.c_pp * (res["V(pp)"] - th)
        + pl.c_pv * (res["V(pv)"] - th)
        + pl.vu_sa + pl.vu_sp + pl.vu_ep + pl.vu_pa + pl.vu_pp + pl.vu_pv + pl.v0_la + pl.v0_ra
        + res["V(vusv)"]
        + res["V(vuev)"]
    )  # fmt: skip


_cache: dict = {}


def run(**params):
    key = tuple(sorted(params.items()))
    if key not in _cache:
        _cache[key] = api.simulate(NETLIST, **params)
    return _cache[key]


def test_moving_heart_rate_matches_the_reproduction():
    # the reflex starts at rest for 80 mmHg while the plant sits at 93: it slows the heart
    # and relaxes the vessels over the window, every beat a different length
    start = start_values(80.0)
    span = 8.0
    res = run(TSTOP=span, **{k.upper(): v for k, v in start.items()})
    p = R.from_netlist(NETLIST)
    x0 = np.concatenate([PLANT_X0, reflex_x0(start), [0.0]])
    ref = R.simulate(p, span, x0)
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
    start = start_values(80.0)
    res = run(TSTOP=8.0, **{k.upper(): v for k, v in start.items()})
    vol = blood_volume(res, R.from_netlist(NETLIST))[1:]
    assert 4700 <= vol[0] <= 5600
    assert np.ptp(res["V(vusv)"]) > 5.0  # the reflex moves blood into the splanchnic veins
    assert np.ptp(vol) < 1e-6 * vol[0]


@pytest.mark.slow
def test_blood_volume_is_conserved_over_100_beats():
    res = api.simulate(NETLIST, TSTOP=100 * 60.0 / 72.3)
    vol = blood_volume(res, R.from_netlist(NETLIST))[1:]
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
