"""Source functions against their closed forms, on the kernel.

A source's value is an expression tree of time (circsim.devices.waveforms) that the kernel
translates to C (and the reference compiles to Python); its corners are declared beside it. Each
case drives a resistor with the source and checks V(a) at every accepted point against the
formula of the SPICE manuals written out here with numpy, that every corner inside the run
is an accepted time point, and, for PULSE's LTspice Ncycles and PWL's jumps and repeats,
the values around the points where the rules bite.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_form import run

from circsim import circuit as C
from circsim.devices.waveforms import PiecewiseLinear, compile_waveform
from circsim.errors import CircsimError
from circsim.expr import compile_expr

TOL = 1e-12  # of the range: the values are the formula's, up to rounding


def _pulse(t, v1, v2, td, tr, tf, pw, per, n=0):
    t = np.asarray(t, float)
    tau = np.where(t < td, -1.0, np.mod(t - td, per) if per else t - td)
    shape = np.interp(tau, [0, tr, tr + pw, tr + pw + tf], [v1, v2, v2, v1])
    out = np.where(tau < 0, v1, shape)
    if n:
        out = np.where(t >= td + n * per, v1, out)
    return out


def _pwl(t, ts, vs, r0=None):
    """Right-continuous interpolation (equal times are a jump); past the last time with a
    repeat from r0: the section [r0, t_end] again, a period's first instant holding the
    value the period before ended with."""
    out = []
    t_end = ts[-1]
    for x in np.asarray(t, float):
        if r0 is not None and x > t_end:
            u = math.fmod(x - t_end, t_end - r0)
            if u == 0.0:
                out.append(vs[-1])
                continue
            x = r0 + u
        if x <= ts[0]:
            out.append(vs[0])
        elif x >= ts[-1]:
            out.append(vs[-1])
        else:
            i = max(k for k in range(len(ts)) if ts[k] <= x)
            out.append(vs[i] + (vs[i + 1] - vs[i]) * (x - ts[i]) / (ts[i + 1] - ts[i]))
    return np.asarray(out)


def _check(wave: str, exact, corners, tstep="10u", tstop="12m"):
    r = run(f"waveform\nV1 a 0 {wave}\nR1 a 0 1k\n.TRAN {tstep} {tstop}\n.END")
    t = np.asarray(r.time)
    want = exact(t)
    scale = float(np.ptp(want)) or 1.0
    err = np.abs(np.asarray(r["V(a)"]) - want) / scale
    assert err.max() <= TOL, f"{wave}: {err.max():.3g} at t={t[err.argmax()]:.9g}"
    for c in corners:
        assert np.min(np.abs(t - c)) <= 1e-12 * max(c, 1e-3), f"{wave}: no point at {c:g}"
    return r


def test_pulse_periodic() -> None:
    args = (0.5, 2.0, 1e-3, 0.2e-3, 0.3e-3, 1e-3, 3e-3)
    td, tr, tf, pw, per = args[2:]
    corners = [td + k * per + c for k in range(4) for c in (0, tr, tr + pw, tr + pw + tf)]
    _check("PULSE(0.5 2 1m 0.2m 0.3m 1m 3m)", lambda t: _pulse(t, *args), corners[:-2])


def test_pulse_ncycles_stays_at_v1() -> None:
    """LTspice's 8th argument: two cycles, then v1 for good (no corners, no pulses)."""
    args = (-1.0, 3.0, 0.5e-3, 0.1e-3, 0.2e-3, 0.7e-3, 2e-3)
    td, tr, tf, pw, per = args[2:]
    corners = [td + k * per + c for k in range(2) for c in (0, tr, tr + pw, tr + pw + tf)]
    r = _check(
        "PULSE(-1 3 0.5m 0.1m 0.2m 0.7m 2m 2)", lambda t: _pulse(t, *args, n=2), corners, "5u"
    )
    t, v = np.asarray(r.time), np.asarray(r["V(a)"])
    assert np.all(v[t >= td + 2 * per] == -1.0)
    assert v[(t > td + per + tr) & (t < td + per + tr + pw)].min() == 3.0  # the 2nd pulse
    # no breakpoints after the last cycle: the steps there are the TMAX ones
    late = np.diff(t[t > td + 2 * per + tr])
    assert late.min() > 0.5 * 5e-6


def test_pulse_ncycles_must_be_whole() -> None:
    with pytest.raises(CircsimError, match="ncycles"):
        run("bad\nV1 a 0 PULSE(0 1 0 1u 1u 1m 2m 1.5)\nR1 a 0 1k\n.TRAN 1u 5m\n.END")


def test_pulse_defaults() -> None:
    """tr = tf = TSTEP, pw = TSTOP, no period: one edge up, held."""
    _check(
        "PULSE(0 1 1m)",
        lambda t: _pulse(t, 0.0, 1.0, 1e-3, 10e-6, 10e-6, 12e-3, 0.0),
        [1e-3, 1.01e-3],
    )


def test_sin_exp_sffm() -> None:
    def sin(t):
        w = np.where(t < 1e-3, 0.0, t - 1e-3)
        v = 0.2 + 1.5 * np.exp(-100 * w) * np.sin(2 * np.pi * 700 * w + np.radians(30))
        return np.where(t < 1e-3, 0.2 + 1.5 * np.sin(np.radians(30)), v)

    _check("SIN(0.2 1.5 700 1m 100 30)", sin, [1e-3])

    def exp(t):
        up = np.where(t > 1e-3, (3 - 1) * (1 - np.exp(-(t - 1e-3) / 1e-3)), 0.0)
        down = np.where(t > 6e-3, (1 - 3) * (1 - np.exp(-(t - 6e-3) / 2e-3)), 0.0)
        return 1 + up + down

    _check("EXP(1 3 1m 1m 6m 2m)", exp, [1e-3, 6e-3])

    def sffm(t):
        return 0.1 + 2 * np.sin(2 * np.pi * 500 * t + 2 * np.sin(2 * np.pi * 60 * t))

    _check("SFFM(0.1 2 500 2 60)", sffm, [])


def test_pwl_jumps_and_repeat() -> None:
    ts, vs = [0, 1e-3, 1e-3, 2e-3, 3e-3, 3e-3, 4e-3], [0, 1, -2, -2, 0.5, 1.5, 0]
    pts = " ".join(f"{t!r} {v!r}" for t, v in zip(ts, vs, strict=True))
    r = _check(f"PWL({pts})", lambda t: _pwl(t, ts, vs), sorted(set(ts[1:])))
    t, v = np.asarray(r.time), np.asarray(r["V(a)"])
    assert v[t == 1e-3][0] == -2.0  # at a jump, the later point holds
    assert v[t == 3e-3][0] == 1.5
    ts, vs = [0, 1e-3, 2e-3, 3e-3], [0, 2, 2, -1]
    corners = [1e-3, 2e-3, 3e-3] + [3e-3 + 2e-3 * k + d for k in range(4) for d in (1e-3, 2e-3)]
    r = _check("PWL(0 0 1m 2 2m 2 3m -1) r=1m", lambda t: _pwl(t, ts, vs, 1e-3), corners)
    t, v = np.asarray(r.time), np.asarray(r["V(a)"])
    assert v[np.isclose(t, 5e-3, rtol=0, atol=1e-15)][0] == -1.0  # where a period starts


def test_pwl_delay_and_finite_repeat() -> None:
    """td= shifts the whole function; a finite repeat (PSPICE REPEAT FOR n, kept folded when
    given through the API) runs n more periods, then holds the last value."""
    pts = ((0.0, 0.0), (1e-3, 1.0), (2e-3, 0.0))
    fn = PiecewiseLinear(C.Waveform("pwl", (), pts, 2, 0.0, 0.5e-3))
    value = compile_expr(fn.expr(), [])
    t = np.linspace(0, 9e-3, 9001)
    got = np.array([value.value(x, ()) for x in t])

    def exact(x):  # the 2 ms section three times from 0.5 ms (once, then 2 repeats), then 0
        u = x - 0.5e-3
        return float(np.interp(math.fmod(u, 2e-3), [0, 1e-3, 2e-3], [0, 1, 0])) if u < 6e-3 else 0

    want = np.array([exact(x) for x in t])
    assert np.abs(got - want).max() <= 1e-12
    bps, b = [], 0.0
    while (b := fn.next_breakpoint(b)) < 1.0:
        bps.append(b)
    assert bps == pytest.approx([0.5e-3 + k * 1e-3 for k in range(7)], rel=1e-12)


def test_waveforms_are_trees_of_time_only() -> None:
    """Every number is a constant of the tree, so a .STEP variant shares the kernel: the
    trees of two PULSEs differing in every value differ only in their constants."""
    from circsim.expr.compile import _template

    a = compile_waveform(C.Waveform("pulse", (0.5, 1.7, 1e-3, 1e-4, 2e-4, 3e-3, 7e-3)), 0, 1e-5, 1)
    b = compile_waveform(C.Waveform("pulse", (1, 5, 2e-3, 2.5e-4, 3e-4, 2.2e-3, 6e-3)), 0, 1e-5, 1)
    assert _template((a.expr(),))[0][0] == _template((b.expr(),))[0][0]
