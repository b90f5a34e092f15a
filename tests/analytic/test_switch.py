"""Hysteretic switches (ngspice SW/CSW semantics) on closed forms: a relaxation
oscillator's period and thresholds, and a current-controlled switch's on/off times.

C1 charges through R1 = 1k from 1 V; S1 (VT 0.5, VH 0.2: on above 0.7 V, off below
0.3 V, RON 10) discharges it. Period = R1*C1*ln(0.7/0.3) + Rth*C1*ln((0.7-Vth)/(0.3-Vth))
with the Thevenin Rth = 1k||10, Vth = 10/1010 V: 0.85588 ms. (ngspice 39 is not a good
oracle here: its switch is not event-located, so at TMAX 0.2 us it opens 0.3-2 % away
from the threshold and its period wanders by ~0.2 %.) W1 (IT 1.5 mA, IH 0.5 mA) turns
on when the sensed current rises through 2 mA and off when it falls through 1 mA.
"""

from __future__ import annotations

import numpy as np
from closed_form import assert_work, run

DECK = """hysteretic switches
V1 vdd 0 1
R1 vdd c 1k
C1 c 0 1u
S1 c 0 c 0 SMOD
.MODEL SMOD SW(VT=0.5 VH=0.2 RON=10 ROFF=1e8)
V2 i 0 SIN(1.5m 1.5m 500 0 0 -90)
Rin i s 1
Vsense s 0 0
W1 vdd l Vsense WMOD
RL l 0 1k
.MODEL WMOD CSW(IT=1.5m IH=0.5m RON=1 ROFF=1e8)
.IC V(c)=0
.TRAN 5u 6m UIC
.END"""


def test_relaxation_oscillator_period_and_thresholds() -> None:
    r = run(DECK)
    t, v = np.asarray(r.time), np.asarray(r["V(c)"])
    dv = np.diff(v)
    peaks = np.flatnonzero((dv[:-1] > 0) & (dv[1:] <= 0)) + 1
    troughs = np.flatnonzero((dv[:-1] < 0) & (dv[1:] >= 0)) + 1
    assert len(peaks) >= 6 and len(troughs) >= 6
    assert np.allclose(v[peaks], 0.7, atol=1e-6), v[peaks]
    assert np.allclose(v[troughs], 0.3, atol=1e-6), v[troughs]
    rth, vth = 1e3 * 10 / 1010, 10 / 1010
    period = 1e-3 * np.log(0.7 / 0.3) + rth * 1e-6 * np.log((0.7 - vth) / (0.3 - vth))
    measured = np.diff(t[peaks])
    print(f"period {measured.mean():.7g} s, closed form {period:.7g} s")
    assert np.max(np.abs(measured / period - 1)) < 1e-3
    first = 1e-3 * np.log(1 / 0.3)  # from 0 V to 0.7 V
    assert abs(t[peaks[0]] / first - 1) < 1e-3


def test_current_controlled_switch_times() -> None:
    r = run(DECK)
    t, vl = np.asarray(r.time), np.asarray(r["V(l)"])
    on = vl > 0.5
    changes = t[np.flatnonzero(np.diff(on.astype(int))) + 1]
    w = 2 * np.pi * 500
    # i(t) = 1.5m + 1.5m*sin(w t - pi/2): rises through 2 mA, falls through 1 mA
    t_on = (np.arcsin(1 / 3) + np.pi / 2) / w + np.arange(3) * 2e-3
    t_off = (np.pi - np.arcsin(-1 / 3) + np.pi / 2) / w + np.arange(3) * 2e-3
    expected = np.sort(np.concatenate([t_on, t_off]))
    expected = expected[expected < 6e-3]
    assert len(changes) == len(expected), (changes, expected)
    # the change shows at the first point after the event: within one step of it
    assert np.all(changes >= expected - 1e-9) and np.all(changes - expected < 6e-6), (
        changes - expected
    )
    assert_work(r, 2000, 12)


def test_pspice_vswitch_resistance_law() -> None:
    """PSPICE's VSWITCH: R = RON above VON, ROFF below VOFF, and in between (PSPICE
    reference manual) R = exp(Lm + 3*Lr*(x - xm)/(2*xd) - 2*Lr*(x - xm)^3/xd^3) with
    Lm = ln(sqrt(RON*ROFF)), Lr = ln(RON/ROFF), xm = (VON+VOFF)/2, xd = VON - VOFF."""
    r = run(
        """VSWITCH swept by a control ramp
Vc c 0 PWL(0 -0.5 1 1.5)
Vs s 0 1
S1 s 0 c 0 SMOD
.MODEL SMOD VSWITCH(RON=2 ROFF=1e5 VON=1 VOFF=0.2)
.TRAN 1m 1
.END"""
    )
    x = np.asarray(r["V(c)"])
    res = 1.0 / -np.asarray(r["I(Vs)"])
    ron, roff, von, voff = 2.0, 1e5, 1.0, 0.2
    lm, lr = np.log(np.sqrt(ron * roff)), np.log(ron / roff)
    xm, xd = (von + voff) / 2, von - voff
    mid = np.exp(lm + 3 * lr * (x - xm) / (2 * xd) - 2 * lr * (x - xm) ** 3 / xd**3)
    expected = np.where(x >= von, ron, np.where(x <= voff, roff, mid))
    rel = np.abs(res / expected - 1)
    k = int(np.argmax(rel))
    assert rel.max() < 1e-6, f"R({x[k]:.4f}) = {res[k]:.6g}, PSPICE's law {expected[k]:.6g}"
