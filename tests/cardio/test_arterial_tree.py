"""The transmission-line arterial segment (lib/cardio.lib ART_TL) against its closed form,
and netlists/arterial_tree.cir, the closed loop with a seven-segment tree: physiological
hemodynamics, waves that take the tree's transit times, the pulse amplified towards the
periphery."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from circsim import api
from circsim.errors import NotSupportedError
from circsim.hemo import analyze

ROOT = Path(__file__).resolve().parents[2]
LIB = ROOT / "netlists" / "lib" / "cardio.lib"
TREE = ROOT / "netlists" / "arterial_tree.cir"


def run(source, **params):
    return api.simulate(source, **params)


def test_art_tl_is_a_matched_delay_of_rho_c_over_a(tmp_path):
    # 10 cm of aorta (the defaults): Z0 = rho.c/A, TD = L/c; a flow pulse into the segment
    # closed by R = Z0 gives P(in) = Z0.Q(t) and P(out) = Z0.Q(t - TD), exactly
    z0, td = 1.06 * 500 / 4.524 / 1333.22, 10 / 500
    path = tmp_path / "seg.cir"
    path.write_text(
        f'segment\n.INCLUDE "{LIB}"\nI_Q 0 in PULSE(0 400 0.05 0.1 0.1 0.1 10)\n'
        f"X_S in out ART_TL\nR_T out 0 {z0!r}\n.TRAN 1m 0.6\n.END\n"
    )
    res = run(path)
    t = res.time

    def q(s):
        return 400 * (np.clip((s - 0.05) / 0.1, 0, 1) - np.clip((s - 0.25) / 0.1, 0, 1))

    assert np.max(np.abs(res["V(in)"] - z0 * q(t))) <= 1e-9 * 400 * z0
    assert np.max(np.abs(res["V(out)"] - z0 * q(t - td))) <= 1e-9 * 400 * z0


@pytest.fixture(scope="module")
def tree():
    return run(TREE)


def test_tree_loop_is_physiological(tree):
    roles = {
        "lv_pressure": "V(lv)",
        "lv_volume": "V(vol)",
        "aortic_pressure": "V(ao)",
        "aortic_flow": "I(V_AO)",
    }
    m = analyze(tree, roles).metrics
    print({k: v for k, v in m.items() if isinstance(v, float)})
    assert 4.5 <= m["cardiac_output_l_min"] <= 6.5  # 5.38
    assert 110 <= m["aortic_systolic_mmhg"] <= 135  # 124
    assert 65 <= m["aortic_diastolic_mmhg"] <= 85  # 74.5
    assert 0.50 <= m["ejection_fraction"] <= 0.65  # 0.57
    assert abs(m["cycle_to_cycle_change"]) < 1e-3  # settled from the UIC start


def _mid_upstroke(t, p, t0, t1):
    """The time the pressure crosses halfway from its beat minimum to its maximum."""
    m = (t >= t0) & (t < t1)
    tt, v = t[m], p[m]
    i0 = int(np.argmin(v[: len(v) // 2]))
    half = 0.5 * (v[i0] + v[i0:].max())
    j = i0 + int(np.argmax(v[i0:] >= half))
    return float(np.interp(half, [v[j - 1], v[j]], [tt[j - 1], tt[j]]))


def test_the_wave_takes_the_transit_time_and_grows(tree):
    t = tree.time
    beat = (6.4, 7.2)  # the ninth beat (HR 75)
    ao = _mid_upstroke(t, tree["V(ao)"], *beat)
    # path transit times: the sum of L/c along each path from the aortic root
    td = {"asc": 4.0 / 500, "ar1": 2.0 / 500, "ar2": 3.9 / 500, "th": 15.6 / 550}
    paths = {
        "V(bc)": td["asc"] + 3.4 / 600,
        "V(lcc)": td["asc"] + td["ar1"] + 20.8 / 800,
        "V(th)": td["asc"] + td["ar1"] + td["ar2"] + td["th"],
    }
    for sig, transit in paths.items():
        delay = _mid_upstroke(t, tree[sig], *beat) - ao
        print(f"{sig}: {delay * 1e3:.1f} ms (transit {transit * 1e3:.1f} ms)")
        # the reflected waves shift the upstroke a little (measured: +3 to +9 %)
        assert delay == pytest.approx(transit, rel=0.15), sig
    m = (t >= beat[0]) & (t < beat[1])
    assert tree["V(th)"][m].max() > tree["V(ao)"][m].max() + 8  # 138 against 124 mmHg


def test_steady_state_shooting_refuses_lines():
    # shooting makes the capacitors and inductors periodic; a line's state is the history
    # of its waves, which that would leave out: refused, not silently wrong
    from circsim.steady import BeatMap

    with pytest.raises(NotSupportedError, match="transmission lines"):
        BeatMap(api.load(TREE), 0.8)
