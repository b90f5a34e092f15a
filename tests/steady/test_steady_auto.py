"""`steady --period auto`: the autonomous beat of a netlist whose heart rate its own reflex
sets (netlists/circulation_reflex.cir: Ursino's baroreflex pacing the cardiac phase). The
beat ends where the phase reaches its start + 1 (the phase condition); the period is an
unknown found with the states, the reflex's slow states among them. Checked against a
long plain run of the same netlist from the same start: the same period and hemodynamics,
for a fraction of the beats."""

from pathlib import Path

import numpy as np
import pytest

from circsim import api
from circsim.hemo import analyze, roles_from_annotations
from circsim.steady import steady_state

NETLIST = Path(__file__).resolve().parents[2] / "netlists" / "circulation_reflex.cir"
KEYS = ("heart_rate_bpm", "aortic_mean_mmhg", "cardiac_output_l_min", "lv_edv_ml")
# the reflex's start at rest for 80 mmHg (tests/cardio/test_reflex.py's moving start, its
# RFX_* values from reflex_ref.reflex_steady_state): the heart rate has minutes to settle
AT_80 = {
    "RFX_Y": -165.47206,
    "RFX_FES2": 7.3611284,
    "RFX_FES5": 7.3611284,
    "RFX_FEV": 3.7720983,
    "RFX_DE": 1.7406641,
    "RFX_DR": 1.7406641,
    "RFX_DV": 1.7406641,
    "RFX_DTS": 1.7406641,
    "RFX_DTV": 0.33948885,
}


def roles():
    return roles_from_annotations(api.load(NETLIST).annotations, str(NETLIST))


def _long_run(seconds: float, **params):
    res = api.simulate(NETLIST, TSTOP=seconds, **params)
    phi = np.asarray(res["V(phi)"])
    k = int(np.floor(phi[-1]))
    starts = [float(np.interp(j, phi, res.time)) for j in (k - 1, k)]  # phi rises
    return res, starts[1] - starts[0]


def test_autonomous_beat_from_the_netlists_start():
    s = steady_state(NETLIST, "auto")
    assert s.residual < 1e-6 and s.method == "anderson", s.note
    # issue 15's 10 is not met by this loop (docs/steady.md: twelve multipliers above 0.3);
    # 21 beats of work measured on 2026-12-18 (the shared body), locked with one of slack
    assert s.beats_of_work <= 22, s.history
    res, period = _long_run(60.0)
    assert s.period_s == pytest.approx(period, rel=1e-5)
    m = analyze(res, roles(), beats=1).metrics
    for k in KEYS:
        assert s.hemo.metrics[k] == pytest.approx(m[k], rel=1e-4), k
    assert s.hemo.metrics["heart_rate_bpm"] == pytest.approx(60.0 / s.period_s, rel=1e-3)


def test_autonomous_beat_while_the_reflex_moves_the_heart_rate():
    # from the reflex at rest for 80 mmHg the heart rate takes minutes to settle (the
    # venous tone's 20 s time constant): shooting (and plain beats from its best state, if
    # it needs them) against a 240 s run
    s = steady_state(NETLIST, "auto", **AT_80)
    assert s.residual < 1e-6
    res, period = _long_run(240.0, **AT_80)
    long_beats = float(np.asarray(res["V(phi)"])[-1])
    assert s.beats_of_work < 0.3 * long_beats, (s.beats_of_work, long_beats)
    assert s.period_s == pytest.approx(period, rel=1e-5)
    m = analyze(res, roles(), beats=1).metrics
    for k in KEYS:
        assert s.hemo.metrics[k] == pytest.approx(m[k], rel=1e-4), k
