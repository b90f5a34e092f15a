"""Flux-based behavioural inductors on closed forms: v = d(L*i)/dt.

A constant 1 A through L(t) = L0*(1 + t) gives v = L0 (the flux grows linearly); a
current ramp i = k*t through the saturating L(i) = L0/(1 + (i/Isat)^2) gives
v = k*dphi/di = k*L0*(1 - (i/Isat)^2)/(1 + (i/Isat)^2)^2, negative once i > Isat
(the flux L(i)*i falls). t = 0 is the bias point (an inductor is a short there).
"""

from __future__ import annotations

import numpy as np
from closed_form import assert_close, assert_work, run


def test_time_varying_inductor_draws_dl_dt_times_i() -> None:
    r = run(
        """1 A through L(t) = 10m*(1 + t)
I1 0 a 1
L1 a 0 L={10m*(1 + TIME)}
.TRAN 1m 1
.END"""
    )
    assert_close(r, "V(a)", lambda t: np.full_like(t, 10e-3), 1e-6, 1e-6)
    assert_work(r, 1520, 3)


def test_saturating_inductor_under_a_current_ramp() -> None:
    k, l0, isat = 2.0, 10e-3, 1.0
    r = run(
        f"""current ramp through a saturating inductor
I1 0 a PWL(0 0 2 {2 * k:g})
L1 a 0 L={{{l0:g}/(1 + (I(L1)/{isat:g})**2)}}
.TRAN 1m 2
.END"""
    )

    def v(t):
        u = k * t / isat
        return k * l0 * (1 - u**2) / (1 + u**2) ** 2

    assert_close(r, "V(a)", v, 2e-4, 1e-3)
    assert_close(r, "I(L1)", lambda t: k * t, 1e-9, 1e-9)
    assert_work(r, 3050, 5)
