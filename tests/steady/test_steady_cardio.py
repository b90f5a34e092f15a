"""Shooting on closed-loop cardiovascular netlists against a long plain run of the same
netlist from the same start: the cycle is reached in at most 10 beats where plain beats
need more than 40, and the hemodynamics of the steady beat are the long run's.

The long run's own beats are the reference: a metric read at an instant (the EDP, at the
valve closure) moves from beat to beat of a converged run by up to ~1 % when the period is
not a multiple of the time grid (HR 90: consecutive beats take different steps), so the
steady value must lie within the spread of the long run's last beats, widened by 1e-4."""

from pathlib import Path

import numpy as np
import pytest

from circsim import api
from circsim.hemo import analyze, roles_from_annotations
from circsim.steady import BeatMap, steady_state

NETLISTS = Path(__file__).resolve().parents[2] / "netlists"
CASES = [("cardiovascular.cir", {"hr": 90.0}, 130), ("smith2004.cir", {}, 90)]


@pytest.mark.parametrize("name,params,long_beats", CASES)
def test_steady_matches_long_plain_run(name, params, long_beats):
    path = str(NETLISTS / name)
    s = steady_state(path, **params)
    assert s.residual < 1e-6
    assert s.beats_to_converge <= 10, s.history

    c = api.load(path, params or None)
    beat = BeatMap(c, s.period_s)
    r = api.run_circuit(beat._circuit(None, long_beats), outputs=None)
    # the states at the beat boundaries of the one continuous run
    t = np.asarray(r.time)
    ends = np.array(
        [[np.interp(k * s.period_s, t, r[sig]) for sig in beat.signals] for k in range(41)]
    )
    scale = np.max(np.abs(ends), axis=0)
    change_40 = np.max(np.abs(ends[40] - ends[39]) / scale)
    assert change_40 > 1e-6, "plain beats got there in 40: not the case this test is for"

    report = analyze(r, roles_from_annotations(c.annotations, path), beats=4)
    checked = 0
    for key in report.beats[0].metrics:
        values = [b.metrics[key] for b in report.beats]
        mine = s.hemo.metrics.get(key)
        if key == "cycle_to_cycle_change" or mine is None or None in values:
            continue
        if max(abs(v) for v in values) < 1e-6:  # a closed valve's numerical dribble
            continue
        lo, hi = min(values), max(values)
        slack = 1e-4 * max(abs(lo), abs(hi))
        assert lo - slack <= mine <= hi + slack, (key, mine, values)
        checked += 1
    assert checked >= 10
    # the steady state's own start against the long run's last beat boundary
    last = np.array([np.interp((long_beats - 1) * s.period_s, t, r[q]) for q in beat.signals])
    assert np.max(np.abs(s.x0 - last) / scale) < 1e-4


def test_newton_in_parallel_is_the_serial_result(monkeypatch):
    """The finite-difference monodromy over two forked workers: the same beats, so the
    same state (to 1e-9: across processes a sparse plan may pivot otherwise, design.md)
    and the same count of beats (the workers' are added)."""
    path = str(NETLISTS / "cardiovascular.cir")
    monkeypatch.setenv("CIRCSIM_WORKERS", "1")
    serial = steady_state(path, method="newton")
    monkeypatch.setenv("CIRCSIM_WORKERS", "2")
    parallel = steady_state(path, method="newton")
    assert serial.residual < 1e-6
    assert serial.beats_of_work == parallel.beats_of_work
    assert serial.beats_of_work > 8 + 1  # at least one monodromy of 8 states
    np.testing.assert_allclose(serial.x0, parallel.x0, rtol=1e-9)


def test_time_varying_capacitor_keeps_its_charge_across_the_restart():
    """seed_model.cir's ventricle is a C(t) = 1/E(t) whose double-Hill activation is not 0
    at the end of the beat, so C jumps at the wrap of MOD(TIME, T). A long run keeps the
    charge (the blood volume) across the jump; a beat restarted from the end voltage did
    not (+3e-4 mL a beat: the beat map had no fixed point at 1e-6 and steady failed after
    230 beats). The steady beat must be the long run's, the volume included."""
    path = str(NETLISTS / "seed_model.cir")
    s = steady_state(path)
    assert s.residual < 1e-6 and s.method == "anderson", s.note
    c = api.load(path)
    r = api.run_circuit(BeatMap(c, s.period_s)._circuit(None, 150), outputs=None)
    report = analyze(r, roles_from_annotations(c.annotations, path), beats=4)
    for key in ("lv_edv_ml", "lv_esv_ml", "aortic_mean_mmhg", "cardiac_output_l_min"):
        values = [b.metrics[key] for b in report.beats]
        assert s.hemo.metrics[key] == pytest.approx(np.mean(values), rel=1e-4), key


# the closed loops that reach the cycle within 10 beats of work from their own start
# (docs/steady.md's table; circulation_reflex.cir, hemorrhage.cir and seed_model.cir do not)
WITHIN_10 = [
    "aortic_stenosis.cir",
    "cardiovascular.cir",
    "circulation.cir",
    "diastolic_dysfunction.cir",
    "heart_failure.cir",
    "hypertension.cir",
    "lvad.cir",
    "lvad_speed_ramp.cir",
    "mitral_regurgitation.cir",
    "simaan2009.cir",
    "smith2004.cir",
    "ventricle_bench.cir",
]


@pytest.mark.parametrize("name", WITHIN_10)
def test_closed_loop_reaches_the_cycle_within_10_beats_of_work(name):
    # beats_of_work is a count of simulated beats (the first, the iterates, the output
    # beats), deterministic for a netlist: issue 15's target
    s = steady_state(str(NETLISTS / name))
    assert s.residual < 1e-6 and s.method == "anderson", s.note
    assert s.beats_of_work <= 10, s.history
