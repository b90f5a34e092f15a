"""netlists/seed_model.cir, the seed paper's model with each of its activation shapes:
circsim against the independent scipy reproduction (seed_ref.py) by waveform, shape by
shape (the square's jumps included: they chattered the valves before); the normal state
against Simaan 2009's published hemodynamics (the seed's published instance); the seed's
Frank-Starling mechanism; blood-volume conservation over 100 beats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import seed_ref as S

from circsim import api
from circsim.hemo import analyze, roles_from_annotations

ROOT = Path(__file__).resolve().parents[2]
NETLIST = ROOT / "netlists" / "seed_model.cir"

# the netlist's initial state, in seed_ref's order (q, LAP, P(C1), I(L), P(C2), P_lp, S, Sh,
# V_ed): copied from its ICs, held equal to them below
X0 = (127.41754, 7.3521402, 85.779705, -74.520235, 83.737344, 97.668245, 0.25636425,
      0.25636425, 127.29456)  # fmt: skip
SHAPES = (0, 1, 2, 3, 4)

_cache: dict = {}


def run(fine: bool = False, **params):
    key = (fine, *sorted(params.items()))
    if key not in _cache:
        source = globals()["fine"](params.pop("TSTOP")) if fine else NETLIST
        _cache[key] = api.simulate(source, **params)
    return _cache[key]


def reference(span: float, **over):
    key = ("ref", span, *sorted(over.items()))
    if key not in _cache:
        p = S.from_netlist(NETLIST, **over)
        _cache[key] = (p, S.simulate(p, span, X0, dt_out=2e-4))
    return _cache[key]


def roles() -> dict[str, str]:
    return roles_from_annotations(api.load(NETLIST).annotations, str(NETLIST))


def fine(span: float) -> str:
    """The netlist at TMAX = 0.1 ms: the seed's lossless C1 - L - C2 rings at 26 Hz, undamped
    while the aortic valve is shut, and at the default 1 ms step the trapezoidal rule's phase
    error, (omega.h)^2/12 a step, ~0.1 rad a period, drifts the ringing by ~1 mmHg within a
    beat, which no local error test sees (ngspice's would not either): the comparison of
    waveforms wants the equations' solution, not the ringing's phase."""
    text = NETLIST.read_text().replace(".TRAN 1m {TSTOP} UIC", f".TRAN 0.1m {span} UIC")
    return text.replace('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{ROOT}/netlists/lib/cardio.lib"')


def corners_mask(t: np.ndarray, p: S.Params, width: float) -> np.ndarray:
    """Points within `width` of an activation corner (a jump of the square's pressure:
    interpolation across it depends on where each side put its points)."""
    beats = np.arange(0.0, t[-1] + p.tc, p.tc)
    cs = np.array([b + c for b in beats for c in (*S.corners(p), p.ts)])
    return np.min(np.abs(t[:, None] - cs[None, :]), axis=1) < width


@pytest.mark.parametrize("shape", SHAPES)
def test_each_shape_matches_the_reproduction(shape):
    span = 8.0
    res = run(SHAPE=shape, TSTOP=span, fine=True)
    p, ref = reference(span, shape=shape)
    grid = np.linspace(0.005, span, int(2000 * span))
    away = ~corners_mask(grid, p, 1e-3)
    for sig, (nrmse_max, err_max) in {
        **dict.fromkeys(["V(lv)", "V(vol)", "V(la)", "V(ao)", "V(mid)"], (1e-3, 5e-3)),
        **dict.fromkeys(["V(emx)", "V(x_lv.ved)"], (2e-3, 5e-3)),
        # valve flows: a fast mode at each opening
        **dict.fromkeys(["I(v_ao)", "I(v_mi)"], (3e-3, 1e-1)),
    }.items():
        a = np.interp(grid, res.time, res[sig])[away]
        b = np.interp(grid, ref.time, ref[sig])[away]
        scale = max(np.ptp(b), 1e-2 * np.abs(b).mean())  # Emax barely moves when settled
        nrmse = np.sqrt(np.mean((a - b) ** 2)) / scale
        err = np.max(np.abs(a - b)) / scale
        assert nrmse < nrmse_max and err < err_max, (sig, nrmse, err)
    # the located valve events are the reproduction's openings and closings (the lossless
    # load's ringing reopens the aortic valve: flutter, in both), not chatter
    opened = sum(
        int(np.count_nonzero((ref[q][1:] > 0) & (ref[q][:-1] <= 0))) for q in ("I(v_ao)", "I(v_mi)")
    )
    assert res.stats["valve_flips"] <= 2.2 * opened + 4, (res.stats["valve_flips"], opened)
    # at the netlist's own 1 ms step the hemodynamics are the reproduction's within 1 %, the
    # aortic extremes (the ringing's phase at the step's end) within 2 %
    mc = analyze(run(SHAPE=shape, TSTOP=span), roles(), beats=5).metrics
    mr = analyze(ref, S.ROLES, beats=5).metrics
    loose = 3e-2 if shape == 4 else 0.0  # the square's jumps excite the ringing most
    for k, rel in {
        **dict.fromkeys(["cardiac_output_l_min", "lv_edv_ml", "lv_esv_ml"], 1e-2),
        **dict.fromkeys(["stroke_work_mmhg_ml", "aortic_mean_mmhg"], 1e-2),
        **dict.fromkeys(["aortic_systolic_mmhg", "aortic_diastolic_mmhg"], 2e-2),
    }.items():
        assert mc[k] == pytest.approx(mr[k], rel=max(rel, loose)), k


def test_reproduction_starts_from_the_netlists_initial_state():
    res = run(TSTOP=0.01)
    for name, x in zip(("V(vol)", "V(la)", "V(ao)", None, "V(mid)"), X0, strict=False):
        if name:
            assert res[name][1] == pytest.approx(x, abs=5e-3), name


def test_normal_state_is_simaans_published_heart():
    # Simaan 2009 Fig. 5 (the seed's fully published instance) [V]: CO 5.21 L/min, SV 69.5
    # mL, MAP 99 mmHg; 117/77 mmHg differ (docs: the lossless C1-L-C2 of the seed rings, a
    # wider pulse than Simaan's Rc-damped load)
    m = analyze(run(), roles(), beats=10).metrics
    assert m["cardiac_output_l_min"] == pytest.approx(5.21, rel=0.05)
    assert m["stroke_volume_ml"] == pytest.approx(69.5, rel=0.05)
    assert m["aortic_mean_mmhg"] == pytest.approx(99.0, rel=0.05)
    assert m["heart_rate_bpm"] == pytest.approx(75.0, rel=1e-6)
    assert abs(m["cycle_to_cycle_change"]) < 1e-4  # starts on its periodic steady state


def test_frank_starling_the_activation_grows_with_the_preload():
    # more blood in the venous reservoir: a larger EDV; with KFS the next systole is
    # stronger, so the stroke volume rises by more than the ESPVR alone gives (KFS = 0)

    def stroke(kfs: float, extra: float) -> tuple[float, float]:
        text = NETLIST.read_text().replace(
            "C_V la 0 {CV} IC=7.3521402", f"C_V la 0 {{CV}} IC={7.3521402 + extra / 4.4}"
        )
        lib = f'.INCLUDE "{ROOT}/netlists/lib/cardio.lib"'
        res = api.simulate(text.replace('.INCLUDE "lib/cardio.lib"', lib), KFS=kfs, TSTOP=4.0)
        m = analyze(res, roles(), beats=2).metrics
        return m["stroke_volume_ml"], m["lv_edv_ml"]

    gains = {}
    for kfs in (0.0, 0.5):
        sv0, edv0 = stroke(kfs, 0.0)
        sv1, edv1 = stroke(kfs, 40.0)
        assert edv1 > edv0 + 5.0
        gains[kfs] = (sv1 - sv0) / (edv1 - edv0)
    assert gains[0.5] > 1.1 * gains[0.0], gains


@pytest.mark.slow
def test_blood_volume_is_conserved_over_100_beats():
    p = S.from_netlist(NETLIST)
    for shape in (0, 4):
        res = api.simulate(NETLIST, SHAPE=shape, TSTOP=100 * 60.0 / p.hr)
        vol = res["V(vol)"] + p.cv * res["V(la)"] + p.c1 * res["V(ao)"] + p.c2 * res["V(mid)"]
        vol = vol[1:]
        assert vol[0] == pytest.approx(278.0, abs=0.01)
        assert np.ptp(vol) < 1e-6 * vol[0], shape
