"""Building blocks of netlists/lib/cardio.lib run by the engine against closed forms or an
independent integration: activation shapes, the charge-based C(t) ventricle, the Shockley
valve, the windkessels and the transmission-line segment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cardio_ref import double_hill

from circsim import api
from circsim.hemo import analyze

ROOT = Path(__file__).resolve().parents[2]
LIB = ROOT / "netlists" / "lib" / "cardio.lib"


def netlist(tmp_path: Path, body: str, name: str = "t.cir") -> Path:
    path = tmp_path / name
    path.write_text(f'library test\n.INCLUDE "{LIB}"\n{body}\n.END\n')
    return path


def beat_time(t: np.ndarray, tc: float) -> np.ndarray:
    """t mod tc, with the left limit tc on a beat's start: the point the step lands on at a
    corner holds the value before it (docs/design.md), here the end of the last beat."""
    tm = t % tc
    k = np.round(t / tc)
    return np.where((np.abs(t - k * tc) < 1e-9) & (k >= 1), tc, tm)


def test_activation_shapes_follow_their_closed_forms(tmp_path):
    # An LV with nothing attached keeps its volume, so P(t) = (a.Emax + (1 - a).Emin).(V - V0)
    # shows the activation a(t) directly.
    path = netlist(
        tmp_path,
        """.PARAM SHAPE=0
X_LV lv vol LV_VOL PARAMS: EMAX=2 EMIN=0.06 V0=10 HR=75 SHAPE={SHAPE} TS=0.4 VLV0=110
.STEP PARAM SHAPE LIST 0 1 2 3 4
.TRAN 1m 1.6 UIC""",
    )
    res = api.simulate(path)
    assert len(res.runs) == 5
    tc, ts = 0.8, 0.4
    for run in res.runs:
        shape = int(run.params["shape"])
        t = run.time[1:]
        a = (run["V(lv)"][1:] / 100.0 - 0.06) / (2 - 0.06)
        tm = beat_time(t, tc)
        expect = {
            0: double_hill(tm, tc),
            1: np.where(tm < ts, np.sin(np.pi * tm / ts), 0.0),
            2: np.where(tm < ts, np.sin(np.pi * tm / ts) ** 2, 0.0),
            3: np.where(tm < ts, 1 - np.abs(2 * tm / ts - 1), 0.0),
            4: np.where(tm < ts, 1.0, 0.0),
        }[shape]
        away = np.abs(tm - ts) > 2e-3  # the square pulse's edges
        assert np.max(np.abs(a - expect)[away]) < 1e-9, shape
        assert run["V(vol)"][1:] == pytest.approx(110.0, abs=1e-9)


def test_cpo_ventricle_is_charge_based(tmp_path):
    # No flow: the charge q = C(t).(P - Po) stays at VLV0, so P = E(t).VLV0 + Po follows
    # E(t); an i = C.dv/dt capacitor would hold P constant instead.
    path = netlist(
        tmp_path,
        """X_LV lv vol LV_CPO PARAMS: EMAX=2 EMIN=0.06 PO=-0.6 HR=75 VLV0=120
R_BIG lv 0 1e12
.TRAN 1m 1.6 UIC""",
    )
    res = api.simulate(path)
    t = res.time[1:]
    e = 0.06 + (2 - 0.06) * double_hill(beat_time(t, 0.8), 0.8)
    np.testing.assert_allclose(res["V(lv)"][1:], e * 120 - 0.6, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(res["V(vol)"][1:], 120.0, rtol=1e-6)


def test_shockley_valves_give_the_ideal_valve_hemodynamics(tmp_path):
    text = (ROOT / "netlists" / "heart_failure.cir").read_text()
    text = text.replace('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{LIB}"')
    ideal = tmp_path / "ideal.cir"
    ideal.write_text(text)
    shock = tmp_path / "shock.cir"
    shock.write_text(text.replace("VALVE_IDEAL", "VALVE_SHOCKLEY"))
    roles = {"lv_pressure": "V(lv)", "lv_volume": "V(vol)", "aortic_flow": "I(v_ao)"}
    m_i = analyze(api.simulate(ideal, TSTOP=4.0), roles).metrics
    m_s = analyze(api.simulate(shock, TSTOP=4.0), roles).metrics
    for k in ("stroke_volume_ml", "lv_edv_ml", "lv_esv_ml", "lv_peak_pressure_mmhg"):
        assert m_s[k] == pytest.approx(m_i[k], rel=5e-3), k


def test_wk3_step_response_closed_form(tmp_path):
    q, rc, c, r = 80.0, 0.04, 1.4, 1.0
    path = netlist(
        tmp_path,
        f"""I_Q 0 in {q}
X_W in 0 WK3 PARAMS: RC={rc} C={c} R={r} P0=0
.TRAN 1m 5 UIC""",
    )
    res = api.simulate(path)
    t = res.time[1:]
    p1 = q * r * (1 - np.exp(-t / (r * c)))
    np.testing.assert_allclose(res["V(x_w.n1)"][1:], p1, rtol=1e-3, atol=1e-3 * q * r)
    np.testing.assert_allclose(res["V(in)"][1:], p1 + q * rc, rtol=1e-3, atol=1e-3 * q * r)


def test_wk4_goldwyn_watt_matches_its_linear_ode(tmp_path):
    from scipy.linalg import expm

    q, c1, lval, c2, r = 80.0, 0.08, 0.0005, 1.33, 1.0
    path = netlist(
        tmp_path,
        f"""I_Q 0 in {q}
X_W in mid 0 WK4_GW PARAMS: C1={c1} L={lval} C2={c2} R={r} P1=0 P2=0 Q0=0
.TRAN 0.2m 0.5 UIC""",
    )
    res = api.simulate(path)
    # x = (P1, iL, P2), x' = A.x + b with the constant inflow q: exact via the augmented
    # matrix exponential, x(t) = expm([[A, b], [0, 0]].t)[:3, 3] from x(0) = 0
    aug = np.zeros((4, 4))
    aug[:3, :3] = [[0, -1 / c1, 0], [1 / lval, 0, -1 / lval], [0, 1 / c2, -1 / (r * c2)]]
    aug[0, 3] = q / c1
    t = res.time[1:]
    ref = np.array([expm(aug * ti)[:3, 3] for ti in t]).T
    for sig, row in (("V(in)", 0), ("V(mid)", 2)):
        err = res[sig][1:] - ref[row]
        assert np.sqrt(np.mean(err**2)) / np.ptp(ref[row]) < 2e-3, sig
    # the lossless L rings between C1 and C2 (the reason SIMAAN_ART adds Rc)
    assert np.ptp(res["V(in)"][1:][t > 0.3]) > 1.0


def test_transmission_line_delay_and_impedance(tmp_path):
    n, lseg, cseg = 20, 1.76e-3, 0.227
    z0 = np.sqrt(lseg / cseg)
    nodes = ["in"] + [f"n{i}" for i in range(1, n)] + ["out"]
    segs = "\n".join(
        f"X_S{i} {a} {b} TL_SEG PARAMS: P0=0"
        for i, (a, b) in enumerate(zip(nodes[:-1], nodes[1:], strict=True))
    )
    path = netlist(
        tmp_path,
        f"""I_Q 0 in PULSE(0 100 0.05 0.1 0.1 0.2 10)
{segs}
R_T out 0 {z0}
.TRAN 0.2m 1.2 UIC""",
    )
    res = api.simulate(path)
    t = res.time

    def half_rise(y):
        i = np.flatnonzero(y >= 0.5 * y.max())[0]
        return t[i]

    delay = half_rise(res["V(out)"]) - half_rise(res["V(in)"])
    assert delay == pytest.approx(n * np.sqrt(lseg * cseg), rel=0.05)  # 0.4 s: c = 5 m/s
    # matched line: before the echo returns the inlet sees Z0 plus the line's own loss
    assert res["V(in)"].max() == pytest.approx(100 * (z0 + n * 3.7e-4), rel=0.05)


def test_controlled_resistance_follows_ohms_law(tmp_path):
    path = netlist(
        tmp_path,
        """V_A a 0 100
V_S s 0 PWL(0 0 1 1)
V_M a m 0
X_R m 0 s RES_CTL PARAMS: RMIN=0.5 RMAX=2.5
.TRAN 10m 1""",
    )
    res = api.simulate(path)
    s = res["V(s)"]
    np.testing.assert_allclose(res["I(v_m)"], 100 / (0.5 + 2.0 * s), rtol=1e-9)
