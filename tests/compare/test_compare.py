"""The comparator: name matching, metrics, and the default verdicts the issue asks for — a
run agreeing to PSPICE's printed precision (4 significant digits) passes, a pressure 3 %
off fails and is named."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from circsim.compare import CompareError, compare, match_key
from circsim.errors import UsageError
from circsim.results.waveforms import Result

PERIOD = 0.8


def _bump(ph: np.ndarray, centre: float, width: float, power: int = 2) -> np.ndarray:
    d = np.mod(ph - centre + 0.5, 1.0) - 0.5  # periodic distance: smooth across beats
    return np.exp(-((d / width) ** power))


def _shape(ph: np.ndarray) -> np.ndarray:
    return _bump(ph, 0.22, 0.1) + 0.12 * _bump(ph, 0.45, 0.04) + 0.3 * _bump(ph, 0.4, 0.3)


_DENSE = _shape(np.linspace(0, 1, 20001))
_LO, _SPAN = _DENSE.min(), np.ptp(_DENSE)


def heart(t: np.ndarray) -> dict[str, np.ndarray]:
    """A smooth periodic heart-like set: aortic pressure 80–120 mmHg, LV pressure
    5–120 mmHg, and an aortic flow with a small backflow (it passes through zero)."""
    ph = np.mod(t, PERIOD) / PERIOD
    pao = 80 + 40 * (_shape(ph) - _LO) / _SPAN
    plv = 5 + 115 * _bump(ph, 0.22, 0.1, 4)
    q = 450 * _bump(ph, 0.2, 0.07) - 25 * _bump(ph, 0.36, 0.02)
    return {"V(ao)": pao, "V(lv)": plv, "I(Vao)": q}


def sim_times(n_beats: int = 3, seed: int = 1) -> np.ndarray:
    """Irregular steps like a variable-step engine's (denser in systole)."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.2e-3, 2e-3, size=int(n_beats * PERIOD / 0.6e-3))
    t = np.concatenate([[0.0], np.cumsum(steps)])
    return t[t <= n_beats * PERIOD]


def as_result(t: np.ndarray, sig: dict[str, np.ndarray]) -> Result:
    return Result(time=t, signals=dict(sig))


def round_sig(x: np.ndarray, digits: int = 4) -> np.ndarray:
    return np.array([float(f"{v:.{digits - 1}e}") for v in x])


def test_four_significant_digits_passes_on_the_same_grid():
    t = sim_times()
    ref = as_result(t, heart(t))
    cand = as_result(t, {k: round_sig(v) for k, v in heart(t).items()})
    rep = compare(ref, cand)
    assert rep.passed, rep.format()
    assert [s.name for s in rep.signals] == ["V(ao)", "V(lv)", "I(Vao)"]


def test_four_significant_digits_at_another_simulators_points_passes():
    t = sim_times(seed=1)
    tc = sim_times(seed=7)  # PSPICE's own internal points, printed at 4 digits
    ref = as_result(t, heart(t))
    cand = Result(
        time=round_sig(tc, 6), signals={k.lower(): round_sig(v) for k, v in heart(tc).items()}
    )
    rep = compare(ref, cand)
    assert rep.passed, rep.format()
    assert all(s.norm < 0.5 for s in rep.signals), rep.format()


def test_pressure_three_percent_off_fails_and_is_named():
    t = sim_times()
    ref = as_result(t, heart(t))
    off = {k: round_sig(v) for k, v in heart(t).items()}
    off["V(ao)"] = off["V(ao)"] * 1.03
    rep = compare(ref, as_result(t, off))
    assert not rep.passed
    assert [s.name for s in rep.failed] == ["V(ao)"]
    bad = rep.failed[0]
    assert bad.max_abs == pytest.approx(0.03 * 120, abs=0.06)
    assert "V(ao)" in rep.format() and "FAIL: V(ao)" in rep.format()


def test_metrics_are_the_documented_formulas():
    t = np.linspace(0, 1, 101)
    ref = as_result(t, {"V(a)": 10 + np.sin(2 * np.pi * t)})
    cand = as_result(t, {"v(a)": 10 + np.sin(2 * np.pi * t) + 0.01})
    s = compare(ref, cand, reltol=1e-3, abstol=0.002).signals[0]
    assert s.rms == pytest.approx(0.01)
    assert s.nrms == pytest.approx(0.01 / 2.0, rel=1e-3)  # range of the reference is 2
    want = np.sqrt(np.mean((0.01 / (1e-3 * np.abs(ref["V(a)"]) + 0.002)) ** 2))
    assert s.norm == pytest.approx(want)
    assert s.abstol == 0.002


def test_default_abstol_follows_each_signals_range():
    t = np.linspace(0, 1, 201)
    ref = as_result(t, {"V(p)": 100 + 20 * np.sin(6 * t), "I(V1)": 1e-3 * np.sin(6 * t)})
    rep = compare(ref, ref)
    p, i = rep.signals
    assert p.abstol == pytest.approx(1e-3 * np.ptp(ref["V(p)"]))
    assert i.abstol == pytest.approx(1e-3 * np.ptp(ref["I(V1)"]))
    assert p.norm == 0 and p.passed


@pytest.mark.parametrize("delay", [4e-3, -2.5e-3])
def test_lag_from_cross_correlation(delay):
    t = sim_times()
    ref = as_result(t, heart(t))
    cand = as_result(t, heart(t - delay))  # candidate late by `delay`
    rep = compare(ref, cand)
    for s in rep.signals:
        assert s.lag == pytest.approx(delay, abs=2e-4), s
    assert not rep.passed  # a few ms shift of a heart beat is not within tolerance
    assert abs(compare(ref, ref).signals[0].lag) < 1e-9


def test_lag_of_a_featureless_exponential_is_its_shift():
    t = np.linspace(0, 5e-3, 500)
    ref = as_result(t, {"V(out)": 1 - np.exp(-t / 1e-3)})
    cand = as_result(t, {"V(out)": 1 - np.exp(-np.maximum(t - 1e-4, 0) / 1e-3)})
    assert compare(ref, ref).signals[0].lag == 0
    assert compare(ref, cand).signals[0].lag == pytest.approx(1e-4, rel=0.1)


def test_lag_of_a_periodic_signal_within_max_lag():
    # a measurement 0.1 s behind a 1 s periodic signal, with a start-up transient in the
    # measurement's first two periods: shifting by whole periods hides the transient, so the
    # unbounded search lands a period or more away; within half a period it is the delay
    t = np.linspace(0, 10, 5001)
    ref = as_result(t, {"V(p)": np.sin(2 * np.pi * t)})
    meas = np.sin(2 * np.pi * (t - 0.1)) + np.where(t < 2, 0.8 * np.exp(-t), 0.0)
    cand = as_result(t, {"V(p)": meas})
    assert abs(compare(ref, cand).signals[0].lag - 0.1) > 0.5
    assert compare(ref, cand, max_lag=0.5).signals[0].lag == pytest.approx(0.1, abs=2e-3)


@pytest.mark.parametrize(
    "a,b",
    [
        ("V(N1)", "v(n1)"),
        ("I(V1)", "v1#branch"),
        ("I(V_V1)", "i(v1)"),
        ("I(R_R1)", "I(R1)"),
        ("V(alias(OUT))", "v(out)"),
        ("alias(V(OUT))", "V( out )"),
        ('"V(LV)"', "lv"),
        ("V(A,B)", "v(a, b)"),
    ],
)
def test_names_match_across_simulators(a, b):
    assert match_key(a) == match_key(b)


@pytest.mark.parametrize("a,b", [("I(R1)", "I(R2)"), ("V(E_ABM1)", "V(ABM1)"), ("V(a)", "I(a)")])
def test_different_names_stay_different(a, b):
    assert match_key(a) != match_key(b)


def test_user_map_and_unmatched_names():
    t = np.linspace(0, 1, 50)
    ref = as_result(t, {"V(ao)": t, "V(pa)": t})
    cand = as_result(t, {"AORTA": t, "V(other)": t})
    rep = compare(ref, cand, name_map={"V(ao)": "aorta"})
    assert [(s.name, s.candidate) for s in rep.signals] == [("V(ao)", "AORTA")]
    assert rep.unmatched_reference == ["V(pa)"]
    with pytest.raises(UsageError, match="no signal matching 'V\\(pa\\)' in the candidate"):
        compare(ref, cand, signals=["V(pa)"])
    with pytest.raises(UsageError, match="no signal 'V\\(xx\\)' in the reference"):
        compare(ref, cand, signals=["V(xx)"])
    assert not compare(ref, as_result(t, {"V(zz)": t})).passed  # nothing matched


def test_window_and_union_grid():
    t = np.linspace(0, 2, 201)
    tc = np.linspace(0.5, 3, 77)
    ref = as_result(t, {"V(a)": np.sin(t)})
    cand = as_result(tc, {"V(a)": np.sin(tc)})
    rep = compare(ref, cand)
    assert rep.window == (0.5, 2.0)
    rep = compare(ref, cand, window=(1.0, None))
    assert rep.window == (1.0, 2.0) and rep.signals[0].points == 101
    union = compare(ref, cand, window=(1.0, 1.5), grid="union")
    assert union.signals[0].points > compare(ref, cand, window=(1.0, 1.5)).signals[0].points
    with pytest.raises(CompareError, match="no common time span"):
        compare(ref, cand, window=(2.5, 3))


def test_stepped_runs_are_compared_pairwise():
    t = np.linspace(0, 1, 100)
    runs = [as_result(t, {"V(a)": k * np.sin(5 * t)}) for k in (1.0, 2.0)]
    ref = Result(time=t, signals=dict(runs[0].signals), runs=runs)
    bad = [as_result(t, {"V(a)": np.sin(5 * t)}), as_result(t, {"V(a)": 2.1 * np.sin(5 * t)})]
    rep = compare(ref, Result(time=t, signals=dict(bad[0].signals), runs=bad))
    assert [s.label for s in rep.failed] == ["V(a) [run 2]"]
    with pytest.raises(CompareError, match="2 run"):
        compare(ref, bad[0])


def test_non_finite_candidate_fails_with_reason():
    t = np.linspace(0, 1, 10)
    y = np.sin(t)
    y2 = y.copy()
    y2[6:] = np.nan
    rep = compare(as_result(t, {"V(a)": y}), as_result(t, {"V(a)": y2}))
    assert not rep.passed and "non-finite" in rep.failed[0].reason


def test_duplicate_and_unsorted_candidate_times():
    t = np.linspace(0, 1, 101)
    tc = np.concatenate([t[:50], [t[49]], t[50:]])[::-1]  # a repeated breakpoint, reversed
    rep = compare(as_result(t, {"V(a)": t**2}), as_result(tc, {"V(a)": tc**2}))
    assert rep.passed and rep.signals[0].max_abs < 1e-12


def test_hemo_hook_used_when_available(monkeypatch):
    seen = []

    def analyze(result, roles):
        seen.append(roles)
        p = result[roles["aortic_pressure"]]
        return {"systolic": float(p.max()), "diastolic": float(p.min()), "label": "x"}

    fake = types.ModuleType("circsim.hemo")
    fake.analyze = analyze
    monkeypatch.setitem(sys.modules, "circsim.hemo", fake)
    t = sim_times()
    ref = as_result(t, heart(t))
    cand_sig = heart(t)
    cand = Result(time=t, signals={"v(ao)": cand_sig["V(ao)"] + 1.0})
    rep = compare(ref, cand, roles={"aortic_pressure": "V(ao)"})
    assert seen == [{"aortic_pressure": "V(ao)"}, {"aortic_pressure": "v(ao)"}]
    assert rep.hemo["systolic"]["difference"] == pytest.approx(1.0)
    assert "label" not in rep.hemo
    assert "systolic" in rep.format()


def test_hemo_section_skipped_without_the_module(monkeypatch):
    monkeypatch.setitem(sys.modules, "circsim.hemo", None)  # import fails
    t = np.linspace(0, 1, 10)
    r = as_result(t, {"V(ao)": t})
    rep = compare(r, r, roles={"aortic_pressure": "V(ao)"})
    assert rep.hemo is None and rep.passed
    assert any("circsim.hemo" in n for n in rep.notes)


def test_bad_tolerances_are_usage_errors():
    t = np.linspace(0, 1, 10)
    r = as_result(t, {"V(a)": t})
    with pytest.raises(UsageError):
        compare(r, r, reltol=-1)
    with pytest.raises(UsageError):
        compare(r, r, grid="sometimes")


def test_real_hemo_module_reports_the_pressure_difference():
    hemo = pytest.importorskip("circsim.hemo", reason="circsim.hemo not available")
    if not hasattr(hemo, "analyze"):
        pytest.skip("circsim.hemo has no analyze()")
    t = sim_times(6)
    ref = as_result(t, heart(t))
    off = heart(t)
    off["V(ao)"] = off["V(ao)"] * 1.03
    roles = {"aortic_pressure": "v(ao)", "lv_pressure": "V(LV)", "aortic_flow": "i(vao)"}
    rep = compare(ref, as_result(t, off), roles=roles)
    assert rep.hemo, rep.notes
    systolic = [v for k, v in rep.hemo.items() if "systolic" in k]
    assert systolic and systolic[0]["difference"] == pytest.approx(0.03 * 120, abs=0.1)
    unchanged = [v for k, v in rep.hemo.items() if "lv_peak" in k]
    assert unchanged and unchanged[0]["difference"] == 0
