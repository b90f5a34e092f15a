"""Held switches: jumps of behavioural expressions over signals are located events.

A cardiac phase is a state (a capacitor integrating HR/60): its fraction wraps where the
state crosses an integer, and an activation that compares the time within the beat with a
duration jumps where that comparison flips. Neither is a corner of time, so no breakpoint
finds it; circsim.devices.held holds each such sub-expression fixed within a step and the
step control locates its crossing like an ideal valve's. Checked against closed forms, in
both engines (tests/engines.py).
"""

from __future__ import annotations

import math

import numpy as np

from circsim.api import simulate

# phi integrates 1.25 beats/s (75 bpm), so it wraps at every 0.8 s; the square is on for
# the first 0.3 s of each beat and drives an RC of 1 s.
PHASE = """phase wrap
C_PHI phi 0 1 IC={PHI0}
G_PHI 0 phi VALUE={1.25}
E_U u 0 VALUE={V(phi) - FLOOR(V(phi))}
E_M m 0 VALUE={MOD(V(phi), 1)}
E_C c 0 VALUE={CEIL(V(phi))}
E_SQ sq 0 VALUE={IF((V(phi) - FLOOR(V(phi)))*0.8 < 0.3, 1, 0)}
R1 sq x 1
C1 x 0 1 IC=0
.PARAM PHI0=0
.TRAN 1m 3 UIC
.END
"""


def _rc_square(t: np.ndarray, t0: float = 0.0) -> np.ndarray:
    """x(t) of x' = sq(t) − x, x(0) = 0, sq = 1 for the first 0.3 s of every 0.8 s."""
    edges = sorted({0.0, *(k * 0.8 + c for k in range(5) for c in (0.0, 0.3))} - {0.0})
    out = np.empty_like(t)
    x0, a = 0.0, 0.0
    for b in [e for e in edges if e <= 3.0] + [3.0 + 1e-9]:
        level = 1.0 if (a + 1e-9) % 0.8 < 0.3 else 0.0
        sel = (t >= a) & (t < b)
        out[sel] = level + (x0 - level) * np.exp(-(t[sel] - a))
        x0 = level + (x0 - level) * math.exp(-(b - a))
        a = b
    return out


def test_a_phase_wraps_exactly_where_the_state_crosses_an_integer() -> None:
    r = simulate(PHASE)
    t = np.asarray(r.time)
    u, m, c = (np.asarray(r[s]) for s in ("V(u)", "V(m)", "V(c)"))
    for k in (1, 2, 3):
        i = int(np.argmin(np.abs(t - 0.8 * k)))
        assert abs(t[i] - 0.8 * k) < 1e-9  # a point on the crossing (located, not a corner)
        assert abs(u[i] - 1.0) < 1e-6 and u[i + 1] < 1e-3  # left limit there, then 0+
    exact = np.mod(1.25 * t, 1.0)
    away = np.abs(exact - np.round(exact)) > 1e-6  # off the wrap points themselves
    np.testing.assert_allclose(u[away], exact[away], atol=1e-9)
    np.testing.assert_allclose(m[away], exact[away], atol=1e-9)
    np.testing.assert_allclose(c[away], np.ceil(1.25 * t[away]), atol=0)
    # the square's corners too are located (and its RC follows the closed form)
    x = np.asarray(r["V(x)"])
    assert np.max(np.abs(x - _rc_square(t))) < 2e-3
    for corner in (0.3, 1.1, 1.9, 2.7):
        assert np.min(np.abs(t - corner)) < 1e-9
    s = r.stats
    # 3 wraps (E_U, E_M, E_C and E_SQ each hold the floor) and 7 square edges, few retries
    assert s["valve_flips"] <= 4 * 3 + 8 and s["event_retries"] < 40, s


def test_the_bias_point_sets_a_held_floor_from_the_state() -> None:
    r = simulate(PHASE.replace(".PARAM PHI0=0", ".PARAM PHI0=3.7"))
    assert abs(r["V(u)"][0] - 0.7) < 1e-9 and r["V(c)"][0] == 4.0
    t = np.asarray(r.time)
    i = int(np.argmin(np.abs(t - 0.24)))  # phi = 4 at t = 0.24
    assert abs(t[i] - 0.24) < 1e-9 and r["V(u)"][i + 1] < 1e-3


COMPARATOR = """comparator on a signal into an RC
V1 in 0 SIN(0 1 1)
B1 sq 0 V = V(in) > 0.5 ? 1 : 0
R1 sq x 1
C1 x 0 0.1 IC=0
.TRAN 1m 2 UIC
.END
"""


def test_a_comparison_on_a_signal_switches_where_the_signal_crosses() -> None:
    r = simulate(COMPARATOR)
    t = np.asarray(r.time)
    # sin(2π t) = 0.5 at t = 1/12 and 5/12 (+ k): the output jumps exactly there
    crossings = [k + c for k in range(2) for c in (1 / 12, 5 / 12)]
    for tc in crossings:
        assert np.min(np.abs(t - tc)) < 1e-6, tc
    tau = 0.1
    x_exact = np.zeros_like(t)
    x0, a = 0.0, 0.0
    for b in [*crossings, 2.0 + 1e-9]:
        level = 1.0 if math.sin(2 * math.pi * (a + 1e-9)) > 0.5 else 0.0
        sel = (t >= a) & (t < b)
        x_exact[sel] = level + (x0 - level) * np.exp(-(t[sel] - a) / tau)
        x0 = level + (x0 - level) * math.exp(-(b - a) / tau)
        a = b
    assert np.max(np.abs(np.asarray(r["V(x)"]) - x_exact)) < 5e-3


ON_THE_LEVEL = """a comparison whose argument starts on its level
V1 a 0 4000
B1 y 0 V = V(a) < 4000 ? 1 : 2
B2 z 0 V = V(a) > 4000 ? 1 : 2
B3 u 0 V = V(a) < 4000.5 ? 1 : 2
R1 y 0 1
R2 z 0 1
R3 u 0 1
.TRAN 1m 10m
.END
"""


def test_a_comparison_on_its_level_at_the_bias_point_takes_its_own_value() -> None:
    """4000 < 4000 is false: the held value is the comparison's at the solution, not the
    one x = 0 gave (0 < 4000, true), which the tolerance alone never revisits (the HM3's
    artificial pulse was off at a set speed equal to its threshold)."""
    r = simulate(ON_THE_LEVEL)
    assert np.all(np.asarray(r["V(y)"]) == 2.0)
    assert np.all(np.asarray(r["V(z)"]) == 2.0)
    assert np.all(np.asarray(r["V(u)"]) == 1.0)
