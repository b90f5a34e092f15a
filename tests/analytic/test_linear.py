"""Closed forms of linear circuits: RC and RL steps, underdamped RLC ringing, and the
sinusoidal steady state of an RC low-pass (amplitude and phase once transients decay).

Each runs circsim at its default tolerances (RELTOL 1e-3, trapezoidal) and checks the
error against the formula and the work done (steps, rejections: bounds ~1.5x the counts
of the engine when the tests were written).
"""

from __future__ import annotations

import numpy as np
from closed_form import assert_close, assert_work, run


def test_rc_step() -> None:
    # tau = 1 ms; UIC starts from V(out) = 0 with the 1 V source on.
    r = run(
        """RC step
V1 in 0 DC 1
R1 in out 1k
C1 out 0 1u IC=0
.TRAN 10u 5m UIC
.END"""
    )
    assert_close(r, "V(out)", lambda t: 1 - np.exp(-t / 1e-3), 5e-5, 1e-4)
    assert_close(r, "I(V1)", lambda t: -1e-3 * np.exp(-t / 1e-3), 5e-5, 1e-4)
    assert_work(r, 760, 3)


def test_rl_step() -> None:
    # tau = L/R = 1 ms, final current 0.1 A.
    r = run(
        """RL step
V1 in 0 DC 1
R1 in a 10
L1 a 0 10m IC=0
.TRAN 10u 5m UIC
.END"""
    )
    assert_close(r, "I(L1)", lambda t: 0.1 * (1 - np.exp(-t / 1e-3)), 5e-5, 1e-4)
    assert_close(r, "V(a)", lambda t: np.exp(-t / 1e-3), 5e-5, 1e-4)
    assert_work(r, 760, 3)


def test_rlc_underdamped_ringing() -> None:
    R, L, Cap = 10.0, 10e-3, 10e-6
    a = R / (2 * L)
    wd = np.sqrt(1 / (L * Cap) - a * a)  # Q = 3.2: about five visible rings

    def vc(t):
        return 1 - np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t))

    def il(t):
        return Cap * np.exp(-a * t) * (a * a / wd + wd) * np.sin(wd * t)

    r = run(
        f"""series RLC step
V1 in 0 DC 1
R1 in m {R}
L1 m c {L} IC=0
C1 c 0 {Cap} IC=0
.TRAN 20u 20m UIC
.END"""
    )
    assert_close(r, "V(c)", vc, 5e-4, 2e-3)
    assert_close(r, "I(L1)", il, 5e-4, 2e-3)
    assert_work(r, 1520, 3)


def test_rc_sinusoidal_steady_state() -> None:
    R, Cap, f = 1e3, 0.3e-6, 1e3
    wrc = 2 * np.pi * f * R * Cap
    r = run(
        f"""RC low-pass, 1 kHz sine
V1 in 0 SIN(0 1 {f:g})
R1 in out {R:g}
C1 out 0 {Cap:g}
.TRAN 5u 10m
.END"""
    )
    t, v = np.asarray(r.time), np.asarray(r["V(out)"])
    late = t >= 5e-3  # 16 time constants after the start
    w = 2 * np.pi * f
    basis = np.column_stack([np.sin(w * t[late]), np.cos(w * t[late]), np.ones(late.sum())])
    (s, c, dc), *_ = np.linalg.lstsq(basis, v[late], rcond=None)
    amp, phase = np.hypot(s, c), np.arctan2(c, s)
    print(f"amplitude {amp:.6f} vs {1 / np.hypot(1, wrc):.6f}")
    print(f"phase {phase:.6f} vs {-np.arctan(wrc):.6f}")
    assert abs(amp * np.hypot(1, wrc) - 1) < 3e-4
    assert abs(phase + np.arctan(wrc)) < 3e-4
    assert abs(dc) < 1e-4
    exact_ss = lambda tt: np.sin(w * tt - np.arctan(wrc)) / np.hypot(1, wrc)  # noqa: E731
    assert_close(r, "V(out)", exact_ss, 5e-4, 2e-3, t_from=5e-3)
    assert_work(r, 3100, 3)


def test_current_controlled_sources_read_any_named_current() -> None:
    # F and H take I(control) as a signal: a constant resistor's current (1 mA through
    # R1) and an inductor's (its DC current, 2 mA) control them like a source's would.
    r = run(
        """F and H controlled by R and L
V1 a 0 DC 1
R1 a 0 1k
F1 0 b R1 2
R2 b 0 1k
V2 c 0 DC 2
L1 c d 1m
R3 d 0 1k
H1 e 0 L1 500
R4 e 0 1k
.TRAN 1u 10u
.END"""
    )
    assert_close(r, "V(b)", lambda t: 2.0 + 0 * t, 1e-9, 1e-9)  # 2·1 mA into 1 kΩ
    assert_close(r, "V(e)", lambda t: 1.0 + 0 * t, 1e-9, 1e-9)  # 500 Ω · 2 mA
