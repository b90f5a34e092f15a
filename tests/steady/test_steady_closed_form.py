"""Shooting on an RC driven by a periodic square wave: its periodic solution is known in
closed form, and plain beats need ~70 of them to get there (the decay per beat is
exp(-T/tau) = exp(-0.2)). Also the failure (the residual per state) and the recovery by
plain beats, the finite-difference Newton method, and the `.IC` file."""

import math

import numpy as np
import pytest

from circsim import simulate
from circsim.errors import SimulationError, UsageError
from circsim.steady import steady_state

T, TAU, TON, TR = 1e-3, 5e-3, 0.4e-3, 1e-9
NETLIST = f"""RC driven by a square wave
V1 in 0 PULSE(0 1 0 {TR} {TR} {TON} {T})
R1 in out 1k
C1 out 0 {TAU / 1e3}
.OPTIONS RELTOL=1e-7
.TRAN {T / 200} {T} UIC
.END
"""


def closed_form_start() -> float:
    """v(0) of the periodic solution: high for TON (+ half of each ramp), low the rest."""
    a = math.exp(-(TON + TR) / TAU)
    b = math.exp(-(T - TON - TR) / TAU)
    return (1 - a) * b / (1 - a * b)


@pytest.fixture
def rc(tmp_path):
    path = tmp_path / "rc.cir"
    path.write_text(NETLIST)
    return path


@pytest.mark.parametrize("method", ["anderson", "newton"])
def test_rc_converges_to_closed_form(rc, method):
    s = steady_state(rc, T, method=method)
    v0 = closed_form_start()
    assert s.residual < 1e-6
    assert s.x0[0] == pytest.approx(v0, rel=1e-5)
    assert s.result.time[-1] == pytest.approx(T)
    assert float(s.result["V(out)"][0]) == pytest.approx(v0, rel=1e-5)
    # one state: the first beat, a secant step (Anderson) or two Newton steps of two beats
    # each (the adaptive steps make the map not exactly linear), the steady beat
    assert s.beats_of_work <= {"anderson": 4, "newton": 6}[method], s.history


def test_plain_beats_need_many(rc):
    """The comparison the shooting is judged by: from zero, plain beats take ~70 beats."""
    r = simulate(NETLIST.replace(f"{T / 200} {T} UIC", f"{T / 200} {40 * T} UIC"))
    t = np.asarray(r.time)
    v = np.asarray(r["V(out)"])
    v40 = np.interp(39 * T, t, v)
    assert abs(v40 - closed_form_start()) / closed_form_start() > 1e-4


def test_failure_lists_residual_per_state(rc):
    with pytest.raises(SimulationError) as exc:
        steady_state(rc, T, max_beats=2, fallback_beats=0)
    text = str(exc.value)
    assert "not converged" in text
    assert "V(out)" in text and "residual per state" in text


def test_recovery_by_plain_beats(rc):
    s = steady_state(rc, T, max_beats=2, fallback_beats=200)
    assert s.method == "plain beats"
    assert "shooting did not converge" in s.note
    assert s.residual < 1e-6
    assert s.x0[0] == pytest.approx(closed_form_start(), rel=1e-5)
    assert s.beats_of_work > 40  # the plain beats are what it cost


def test_ic_file_starts_on_the_cycle(rc, tmp_path):
    s = steady_state(rc, T)
    ic = tmp_path / "rc.ic"
    ic.write_text(s.ic_lines())
    again = tmp_path / "again.cir"
    again.write_text(NETLIST.replace(".TRAN", f'.INCLUDE "{ic}"\n.TRAN'))
    r = simulate(again)
    v = np.asarray(r["V(out)"])
    assert abs(v[-1] - v[0]) / np.max(np.abs(v)) < 1e-6
    assert v[0] == pytest.approx(closed_form_start(), rel=1e-5)


def test_period_errors(rc):
    with pytest.raises(UsageError, match="needs a cardiac phase"):
        steady_state(rc, "auto")  # nothing ends an autonomous beat
    with pytest.raises(UsageError, match="give --period"):
        steady_state(rc)  # no .PARAM HR to take it from
    with pytest.raises(UsageError, match="positive"):
        steady_state(rc, -1.0)


def test_start_from_a_given_state(rc):
    s = steady_state(rc, T, x0={"C1": 0.95})
    assert s.x0[0] == pytest.approx(closed_form_start(), rel=1e-5)
    with pytest.raises(UsageError, match="no capacitor or inductor named"):
        steady_state(rc, T, x0={"R1": 1.0})
