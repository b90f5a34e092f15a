"""The clinical LVAD blocks of netlists/lib/cardio.lib (LVAD_HM2, LVAD_HM3, LVAD_HVAD,
HM3_PULSE): each pump's H-Q curve against its published points, the same curves and the
branch dynamics (cannula inertance, suction) against the independent reproduction
(pump_ref.py), the artificial pulse's speed programme, and the HVAD's loud refusal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pump_ref import (
    LIB,
    cvbtk_flow_l_min,
    hm2_head,
    hm3_head,
    simulate_branch,
    steady_flow,
)

from circsim import api
from circsim.errors import CircsimError

# HeartMate 3 IFU H-Q curves as digitised in matthiaszeller/VAD-0D-DNN notebook N1
# (commit b1f479e), circulation-reference.md section 4: rpm -> (flow L/min, head mmHg).
HM3_IFU = {
    3000: ([0.0, 1.0, 2.0, 2.9], [32, 29, 23, 14]),
    4000: ([0.0, 2.0, 3.0, 4.5], [58, 49, 41, 16]),
    5000: ([0.0, 2.0, 4.0, 6.0], [90, 80, 63, 19]),
    6000: ([0.0, 2.0, 4.0, 6.0, 7.0, 7.4], [131, 120, 105, 70, 36, 22]),
    7000: ([0.0, 2.0, 4.0, 5.0, 8.0], [177, 168, 150, 140, 63]),
    8000: ([0.0, 2.0, 3.0, 5.0, 6.0, 8.0, 10.0], [232, 220, 211, 191, 178, 126, 43]),
    9000: ([0.0, 2.0, 4.0, 6.0, 9.0, 10.0, 11.0], [290, 278, 263, 240, 164, 125, 72]),
}
# HeartMate II as Mathcard's `VAD` model has it (circulation-reference.md section 4):
# Q[mL/s] = a + b.dP + c.dP^2, capped.
HM2_MATHCARD = {
    10000: (306.65, -4.03, 0.0127, 133.0),
    9000: (245.16, -3.6, 0.0119, 116.667),
    8000: (195.85, -3.506, 0.0136, 100.0),
}

_cache: dict = {}


def bench(tmp_path: Path, pump: str, points, extra: str = "", tstop: float = 1.5):
    """One pump instance per (dP, rpm, P_in) point between two pressure sources; returns
    the flows at the end of a transient (the branch settles in well under 0.2 s)."""
    lines = [f"{pump} H-Q bench", f'.INCLUDE "{LIB}"']
    for i, (dp, rpm, pin) in enumerate(points):
        lines += [
            f"V_I{i} i{i} 0 {pin}",
            f"V_O{i} o{i} 0 {pin + dp}",
            f"V_W{i} w{i} 0 {rpm}",
            f"V_Q{i} i{i} p{i} 0",
            f"X_P{i} p{i} o{i} w{i} 0 {pump} PARAMS: RI=1e-9 RO=0 {extra}",
        ]
    lines += [f".TRAN 5m {tstop} UIC", ".END"]
    path = tmp_path / f"{pump.lower()}_bench.cir"
    path.write_text("\n".join(lines) + "\n")
    res = api.simulate(path)
    return np.array([res[f"I(V_Q{i})"][-1] for i in range(len(points))])


def test_hm3_block_is_its_reproduction(tmp_path):
    # one operating point per fitted speed (and one beyond each end): circsim's steady
    # flow solves the reproduction's head equation
    pts = [(80.0, 6000, 10.0), (20.0, 3000, 10.0), (40.0, 4000, 10.0), (60.0, 5000, 10.0),
           (120.0, 7000, 10.0), (150.0, 8000, 10.0), (200.0, 9000, 10.0),
           (10.0, 2400, 10.0), (230.0, 9800, 10.0)]  # fmt: skip
    flows = bench(tmp_path, "LVAD_HM3", pts)
    for (dp, rpm, _), q in zip(pts, flows, strict=True):
        assert q == pytest.approx(steady_flow(hm3_head, dp, rpm, r=1e-9), rel=1e-5), rpm


def test_hm3_curve_meets_the_ifu_points():
    misses = []
    for rpm, (qs, ps) in HM3_IFU.items():
        for q_l, p in zip(qs, ps, strict=True):
            q_ifu = q_l / 0.06
            # within 5 % along one axis at least: the head at the point's flow or the flow
            # at its head (a digitised curve errs in both; the shut-off points by head)
            e_head = abs(hm3_head(q_ifu, rpm) - p) / p
            e_flow = abs(steady_flow(hm3_head, p, rpm) - q_ifu) / q_ifu if q_ifu else np.inf
            if min(e_head, e_flow) > 0.05:
                misses.append((rpm, q_l, p, e_head, e_flow))
    assert misses == []
    # the shut-off head the reference quotes: ~3.6 n^2 (131 mmHg at 6 krpm)
    assert hm3_head(0.0, 6000) == pytest.approx(131.0, rel=0.03)
    # "6 krpm: 4 L/min at 105 and 6 L/min at 70; 5 krpm: 4 L/min at 63" [V/S]
    for rpm, q_l, p in ((6000, 4.0, 105.0), (6000, 6.0, 70.0), (5000, 4.0, 63.0)):
        assert steady_flow(hm3_head, p, rpm) * 0.06 == pytest.approx(q_l, rel=0.05)


def test_hm3_speed_is_continuous_and_follows_the_affinity_laws_outside_the_fits():
    # between the fitted speeds the curve moves monotonically with speed
    heads = [hm3_head(60.0, w) for w in range(3000, 9001, 250)]
    assert np.all(np.diff(heads) > 0)
    # outside 3..9 krpm: the end curve scaled, so H(k.Q, k.w) = k^2.H(Q, w) there
    for w, k in ((3000, 0.8), (9000, 1.1)):
        assert hm3_head(40.0 * k, w * k) == pytest.approx(k * k * hm3_head(40.0, w), rel=1e-12)


def test_hm2_curve_is_the_published_relation_and_near_the_second_fit(tmp_path):
    pts = [(dp, rpm, 10.0) for rpm in (8000, 9000, 10000) for dp in (40.0, 60.0, 80.0)]
    flows = bench(tmp_path, "LVAD_HM2", pts)
    for (dp, rpm, _), q in zip(pts, flows, strict=True):
        # exactly cvbtk's Q(dP, n): the block solves it for the head
        assert q * 0.06 == pytest.approx(cvbtk_flow_l_min(dp, rpm), rel=1e-5, abs=1e-5)
        assert q == pytest.approx(steady_flow(hm2_head, dp, rpm, r=1e-9), rel=1e-5)
        a, b, c, cap = HM2_MATHCARD[rpm]
        q_mathcard = min(a + b * dp + c * dp * dp, cap)
        if q_mathcard * 0.06 > 1.0:  # the two published fits part below 1 L/min
            # two independent HM II fits (different data) agree to 10 % in this band
            # (documented in docs/cardio-models.md, "Clinical LVADs")
            assert q == pytest.approx(q_mathcard, rel=0.10), (rpm, dp)
    # the reference's cross-check: 10 krpm, dP 80 -> 4.2 L/min for the cvbtk form
    assert flows[pts.index((80.0, 10000, 10.0))] * 0.06 == pytest.approx(4.2, abs=0.03)


def test_suction_throttles_the_flow_as_its_law_says(tmp_path):
    # LV pressure below PSUC = 1 mmHg: Rk = -3.5 (P - 1) in series with the cannulae
    pts = [(80.0, 5400, p_in) for p_in in (5.0, 1.0, 0.0, -2.0, -6.0)]
    flows = bench(tmp_path, "LVAD_HM3", pts)
    for (dp, rpm, p_in), q in zip(pts, flows, strict=True):
        assert q == pytest.approx(steady_flow(hm3_head, dp, rpm, r=1e-9, p_in=p_in), rel=1e-5)
    assert flows[1] == pytest.approx(flows[0], rel=1e-6)  # no suction down to PSUC
    assert np.all(np.diff(flows[1:]) < 0)  # then the flow falls with the LV pressure
    assert flows[-1] < 0.3 * flows[0]


def test_branch_dynamics_match_the_reproduction(tmp_path):
    # the pump between a beating LV-like pressure and an aortic-like one, with the HM3's
    # artificial pulse on its speed: cannula inertance, head and suction all move
    path = tmp_path / "hm3_dyn.cir"
    path.write_text(
        f"""HM3 branch dynamics
.INCLUDE "{LIB}"
V_LV lv 0 SIN(20 25 1.25)
V_AO ao 0 SIN(85 8 1.25 0.1)
V_SET wset 0 5400
X_AP wset w HM3_PULSE PARAMS: T0=0.5
V_Q lv p 0
X_P p ao w 0 LVAD_HM3 PARAMS: Q0=40
.TRAN 1m 3 UIC
.END
"""
    )
    res = api.simulate(path)

    def p_lv(t):
        return 20 + 25 * np.sin(2 * np.pi * 1.25 * t)

    def p_ao(t):
        return 85 + (8 * np.sin(2 * np.pi * 1.25 * (t - 0.1)) if t >= 0.1 else 0.0)

    def w(t):
        ph = (t - 0.5) % 2.0
        return 5400 + (0 if t < 0.5 else -2000 if ph < 0.15 else 2000 if ph < 0.35 else 0)

    t, q = simulate_branch(hm3_head, p_lv, p_ao, w, 3.0, 40.0)
    a = np.interp(t, res.time, res["I(V_Q)"])
    span = np.ptp(q)
    assert np.sqrt(np.mean((a - q) ** 2)) / span < 2e-3
    assert np.max(np.abs(a - q)) / span < 2e-2
    # the pulse is in the speed: 3400 rpm inside the low phase, 7400 in the high one
    for tt, rpm in ((2.55, 3400.0), (2.7, 7400.0), (2.95, 5400.0)):
        assert np.interp(tt, res.time, res["V(w)"]) == pytest.approx(rpm)
    assert min(p_lv(tt) for tt in t) < 1.0  # the LV dips below PSUC: suction is exercised


def test_artificial_pulse_is_off_below_4000_rpm(tmp_path):
    path = tmp_path / "pulse.cir"
    path.write_text(
        f"""HM3 pulse programme
.INCLUDE "{LIB}"
V_SET wset 0 PWL(0 3800 4.5 3800 4.501 5000)
X_AP wset w HM3_PULSE
R_W w 0 1
.TRAN 1m 7 UIC
.END
"""
    )
    res = api.simulate(path)
    w = lambda t: float(np.interp(t, res.time, res["V(w)"]))  # noqa: E731
    assert w(0.05) == pytest.approx(3800.0) and w(2.25) == pytest.approx(3800.0)
    assert w(6.05) == pytest.approx(3000.0) and w(6.25) == pytest.approx(7000.0)
    assert w(6.5) == pytest.approx(5000.0)


def test_hvad_without_coefficients_fails_naming_why(tmp_path):
    path = tmp_path / "hvad.cir"
    body = f"""HVAD
.INCLUDE "{LIB}"
V_I i 0 10
V_O o 0 90
V_W w 0 2800
V_Q i p 0
X_P p o w 0 LVAD_HVAD{{}}
.TRAN 1m 0.5 UIC
.END
"""
    path.write_text(body.format(""))
    with pytest.raises(CircsimError, match="not_supported_yet_no_published_hvad_fit"):
        api.simulate(path)
    # with a fit of the user's own, the affinity form runs (numbers here only exercise it)
    path.write_text(body.format(" PARAMS: A=20 B=0 C=-0.005 RI=1e-9 RO=0"))
    q = api.simulate(path)["I(V_Q)"][-1]
    n = 2.8
    assert 20 * n * n - 0.005 * q * abs(q) == pytest.approx(80.0, abs=1e-3)
