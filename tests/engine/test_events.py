"""Valve event location in awkward places: a switching function that jumps (rather than
crosses) at t=0 after a partial UIC, and valves that must not chatter.

engine-bugs.md #3: with UIC and a node missing from .IC, the mitral valve's switching
function is -4 at t=0 and +1e-4 just after; the secant estimate then shrank the step by
0.003 % per retry (180k retries, 15 s). The valve must flip within a few dozen retries.
"""

from __future__ import annotations

import numpy as np

from circsim.api import simulate

JUMP_AT_START = """valve whose switching function jumps at t=0 (UIC, partial .IC)
V1 p 0 75
Rs p la 1
Cr la 0 4.4
Rm la m 0.005
Dm m lv DV
Clv lv 0 16
.MODEL DV D(Ron=1m Roff=1e9 Vfwd=0)
.IC V(lv)=8 V(la)=8
.TRAN 1m 0.01 0 UIC
.END
"""


def test_switching_jump_at_start_is_located_quickly() -> None:
    r = simulate(JUMP_AT_START)
    s = r.stats
    assert s["event_retries"] < 60, s
    assert s["valve_flips"] == 1 and s["steps"] < 100, s
    # after the flip the valve conducts: the atrium drains into the ventricle, whose volume
    # rises by exactly what the atrium and the source gave (charge balance)
    q_in = -np.trapezoid(r["I(V1)"], r.time)
    dq = 4.4 * (r["V(la)"][-1] - 8) + 16 * (r["V(lv)"][-1] - 8)
    assert r["V(lv)"][-1] > 8.001
    assert abs(q_in - dq) < 1e-3 * q_in, (q_in, dq)


def test_valves_in_series_do_not_chatter() -> None:
    """Two ideal valves in series with a sine: they must switch together, once per
    crossing, not ping-pong between "one on, one off" states."""
    r = simulate(
        """two valves in series
V1 in 0 SIN(0 1 1 0 0 30)
D1 in m DV
D2 m out DV
R1 out 0 1
Rm m 0 1e6
.MODEL DV D(Ron=1m Roff=1e9 Vfwd=0)
.TRAN 1m 2
.END
"""
    )
    s = r.stats
    assert s["valve_flips"] <= 2 * 4 + 2, s  # 4 crossings in 2 s, two valves
    i = -np.asarray(r["I(V1)"])
    v = np.sin(2 * np.pi * np.asarray(r.time) + np.pi / 6)
    on = v > 1e-6
    assert np.max(np.abs(i[on] - v[on] / (1 + 2e-3))) < 1e-3


STATE_STAMPS = """ideal valve and hysteretic switch, stamped once per state
V1 a 0 1
D1 a b dv
R1 b 0 1k
S1 b 0 a 0 smod ON
.model dv d(ron=1 vfwd=0.5)
.model smod sw(vt=0.5 ron=10)
.TRAN 1u 1m
.END
"""


def test_a_second_assembler_of_the_system_gets_the_state_stamps() -> None:
    """A device's Python update writes a state's stamp only when the state changes; an Assembler
    made later for the same System (a second analysis, the reference integrator) has slots
    of its own and must get the stamps too."""
    from reference.assembler import Assembler
    from residual import system_of

    system = system_of(STATE_STAMPS)
    first, second = Assembler(system), Assembler(system)
    first.update_time(0.0)
    second.update_time(0.0)
    assert np.any(first.tv.g != 0.0)
    assert np.array_equal(first.tv.g, second.tv.g)
    assert np.array_equal(first.tv.b, second.tv.b)


# A square elastance between two ideal valves (the seed's square activation, reduced): C(t)
# = 1/E(t) with E = 2 for 0.3 s of each second, else 0.1. While E is high the chamber
# empties through DO into VB (q → VB/EH, tau RO/EH); at the fall of E its pressure E·q drops
# below VF, so DO shuts and DI opens at that instant; at the rise the reverse. Every flip is
# a jump of C(t), none a crossing, so the closed form below is exact.
SQUARE = """square elastance between two ideal valves
.MODEL DI D(RON=0 VFWD=0)
VF f 0 1
RI f a 1
D_I a lv DI
C_LV lv 0 C={1/IF(MOD(TIME,1) < 0.3, 2, 0.1)} IC=16
D_O lv b DI
RO b c 1
VB c 0 10
.TRAN 1m 3 UIC
.END
"""


def _square_volume(t: np.ndarray) -> np.ndarray:
    """q(t) of SQUARE in closed form, cycle by cycle from q(0) = 16/2 = 8 mL."""
    eh, el, t1, vb, vf = 2.0, 0.1, 0.3, 10.0, 1.0
    out = np.empty_like(t)
    q0 = 8.0
    for k in range(3):
        for a, b, q_inf, tau in ((k, k + t1, vb / eh, 1 / eh), (k + t1, k + 1, vf / el, 1 / el)):
            sel = (t >= a) & ((t < b) | ((t == b) & (b == 3)))
            out[sel] = q_inf + (q0 - q_inf) * np.exp(-(t[sel] - a) / tau)
            q0 = q_inf + (q0 - q_inf) * np.exp(-(b - a) / tau)
    return out


def test_a_jump_of_c_t_turns_the_valves_at_the_corner_without_chatter() -> None:
    """A jump of a time-varying capacitance at a breakpoint reverses one valve and opens
    the other there. The step landing on the corner is evaluated just before it (the valves
    still consistent), the next one after it, so the valves flip once each at the corner;
    evaluated at the corner itself, the landing step carried the jump and the valve it
    reverses was flipped before the jump, re-opened by the old pressure, and chattered."""
    r = simulate(SQUARE)
    t = np.asarray(r.time)
    p = np.asarray(r["V(lv)"])
    corners = np.array([k + c for k in range(4) for c in (0.0, 0.3)])
    on_corner = np.min(np.abs(t[:, None] - corners[None, :]), axis=1) < 1e-12
    e = np.where(np.mod(t, 1.0) < 0.3, 2.0, 0.1)
    q = p / e
    exact = _square_volume(t)
    assert r.stats["valve_flips"] <= 4 * 3 + 2, r.stats  # two valves, two corners a second
    err = np.abs(q - exact)[~on_corner]
    assert np.max(err) < 2e-3 * 8, np.max(err)
    # the point on the corner holds the left limit: still ejecting at EH
    for corner, e_left in ((0.3, 2.0), (1.0, 0.1), (1.3, 2.0), (2.0, 0.1)):
        k = int(np.argmin(np.abs(t - corner)))
        assert abs(t[k] - corner) < 1e-12
        assert abs(p[k] / e_left - _square_volume(np.array([corner - 1e-9]))[0]) < 2e-2
    # just after the fall of E the outflow valve is shut and the inflow valve carries
    after = (t > 0.3) & (t < 0.31)
    assert np.all(np.abs(r["I(VB)"][after]) < 1e-9)
    assert np.all(-r["I(VF)"][after] > 0.3)
