"""Waveform targets: the beat alignment (circsim.inverse.align) on closed-form pulses, and
fitting EMAX, EMIN, RS and CA of the hypertensive netlist at its steady state to a
'measured' aortic pressure (the model at other values, settled, cut mid-beat, on its own
clock) plus the end-diastolic volume: recovered to 1 % without noise, within 3 SDs with
1 mmHg of noise."""

from __future__ import annotations

import numpy as np
import pytest
from fit_helpers import BOUNDS, HYPERTENSION, PATIENT, measured_pressure

import circsim
from circsim.errors import UsageError
from circsim.inverse import align
from circsim.inverse.model import Waveform

T = 0.8


def pulse(t):
    """A pressure-like beat: 80 mmHg, a raised-cosine systole of 0.3 s up to 120 mmHg."""
    ph = np.mod(t, T)
    return 80 + 40 * np.where(ph < 0.3, 0.5 * (1 - np.cos(2 * np.pi * ph / 0.3)), 0.0)


def onset_of_pulse() -> float:
    """Where the pulse rises through 30 % of its range, the range being the 2nd to 98th
    percentile (hemo's rule): 80 mmHg, and the level exceeded 2 % of the time, where the
    raised cosine s(φ) = 0.5(1 − cos(2πφ/0.3)) is above q for a share
    (0.3/0.8)(1 − arccos(1 − 2q)/π) of the beat."""
    q98 = (1 - np.cos(np.pi * (1 - 0.02 * T / 0.3))) / 2
    s = 0.3 * q98
    return 0.3 * np.arccos(1 - 2 * s) / (2 * np.pi)


def test_template_is_the_beat_from_its_upstroke():
    t = np.arange(0.37, 6.0, 1e-4)  # starts mid-beat, 7 beats
    tpl = align.template(t - t[0], pulse(t), points=80, where="pulse")
    assert tpl.period == pytest.approx(T, rel=1e-6) and tpl.beats == 6
    want = pulse(onset_of_pulse() + np.asarray(tpl.times))
    # 0.05 mmHg is 0.3 ms of the upstroke (~190 mmHg/s): one grid step off would be 2 mmHg
    assert np.max(np.abs(np.asarray(tpl.values) - want)) < 0.05


def test_template_averages_beats_of_different_length():
    # beats of 0.76 and 0.84 s alternating, each the same beat stretched to its length (from
    # upstroke to upstroke): every beat is resampled on its own length, so the template is
    # that beat on the mean length, undistorted
    L = np.array([0.76, 0.84] * 4)
    bounds = np.concatenate([[0.0], np.cumsum(L)])
    t = np.arange(0.0, bounds[-1], 1e-4)
    k = np.minimum(np.searchsorted(bounds, t, side="right") - 1, len(L) - 1)
    phase = (t - bounds[k]) / L[k]
    y = pulse(onset_of_pulse() + phase * T)
    tpl = align.template(t, y, points=50)
    # the record starts on an upstroke (not seen: no rise through it) and ends before one
    assert tpl.beats == 6 and tpl.period == pytest.approx(L[1:7].mean(), abs=1e-5)
    want = pulse(onset_of_pulse() + np.asarray(tpl.times) / tpl.period * T)
    assert np.max(np.abs(np.asarray(tpl.values) - want)) < 0.05


def test_model_beat_of_a_periodic_record_samples_the_template():
    t = np.linspace(0.0, T, 4001)  # one beat, as the steady beat is written
    onset, length = align.model_beat(t, pulse(t), period=T)
    assert onset == pytest.approx(onset_of_pulse(), abs=3e-4) and length == T
    tau = np.linspace(0, T, 40, endpoint=False)
    got = align.sample(t, pulse(t), onset, length, tau, periodic=True)
    assert np.max(np.abs(got - pulse(onset + tau))) < 1e-3  # read cyclically past T
    # a plain record: its last complete beat
    t2 = np.arange(0.0, 4.1, 1e-4)
    onset2, length2 = align.model_beat(t2, pulse(t2))
    assert onset2 == pytest.approx(4 * T + onset_of_pulse(), abs=3e-4)  # [3.25, 4.05) s
    assert length2 == pytest.approx(T, abs=1e-6)


def test_a_steady_beat_has_the_onset_of_the_same_beat_in_a_long_record():
    # the levels of the beat rule come from a record's second half: over three copies of a
    # steady beat that was one and a half beats, which moved its onset by 0.27 ms (0.07 mmHg
    # rms of a fit's residual on a 190 mmHg/s upstroke, and CA fitted 2 % off)
    t = np.linspace(0.0, T, 4001)
    steady, _ = align.model_beat(t, pulse(t), period=T)
    t_long = np.arange(0.0, 8 * T + 1e-9, 1e-4)
    plain, _ = align.model_beat(t_long, pulse(t_long))
    assert abs(steady - plain % T) < 5e-6


def test_no_beat_is_a_clear_error():
    t = np.linspace(0, 1, 100)
    with pytest.raises(UsageError, match="no complete beat"):
        align.template(t, 80 + t, where="flat.csv:p")


def _fit(path, steady=True):
    free = {k: BOUNDS[k] for k in ("EMAX", "EMIN", "RS", "CA")}
    edv = {"lv_edv_ml": 126.276}  # the patient's, to the 0.1 mL a monitor would give
    return circsim.fit(HYPERTENSION, free, edv, [Waveform(str(path), "V(ao)", "p_ao")],
                       steady=steady)  # fmt: skip


def test_waveform_fit_recovers_the_patient(tmp_path):
    f = _fit(measured_pressure(tmp_path / "p.csv"))
    for k in ("emax", "emin", "rs", "ca"):
        assert f.parameters[k] == pytest.approx(PATIENT[k], rel=0.01), k
    (w,) = f.waveforms.values()
    assert w["beats"] == 7 and w["period_s"] == pytest.approx(0.8, rel=1e-6)
    assert w["rms"] < 0.15  # mmHg: the 500 Hz record's corners, not a misfit
    assert not f.identifiability["not_identifiable"]


@pytest.mark.slow
def test_noisy_waveform_fit_within_its_sds(tmp_path):
    f = _fit(measured_pressure(tmp_path / "p.csv", noise=1.0, seed=1))
    assert f.residual_variance is not None  # estimated from the residuals
    for k in ("emax", "emin", "rs", "ca"):
        sd = f.standard_errors[k]
        assert sd < 0.1 * PATIENT[k], k
        assert abs(f.parameters[k] - PATIENT[k]) < 3 * sd, (k, f.parameters[k], sd)


def test_a_model_at_another_heart_rate_is_named(tmp_path):
    path = measured_pressure(tmp_path / "p.csv")  # 75 bpm
    f = circsim.fit(HYPERTENSION, {"RS": BOUNDS["RS"]},
                    waveforms=[Waveform(str(path), "V(ao)", "p_ao")], HR=90)  # fmt: skip
    assert any("set HR to the measured 75 bpm" in w for w in f.warnings), f.warnings
