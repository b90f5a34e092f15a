"""The three integration methods (.OPTIONS METHOD=TRAP|GEAR|EULER) on closed forms: an RC
step and underdamped RLC ringing, at default tolerances, with error and work bounds.

Errors grow as expected from trapezoidal to Gear-2 to backward Euler (first order: the
ringing is damped numerically). For reference, ngspice 39 with `method=gear maxord=1`
(its backward Euler) on the same RLC deck gives nrms 1.15e-2 and max 4.1e-2 of the range,
the same as circsim's EULER here.
"""

from __future__ import annotations

import numpy as np
import pytest
from closed_form import assert_close, assert_work, run

R, L, CAP = 10.0, 10e-3, 10e-6
A = R / (2 * L)
WD = np.sqrt(1 / (L * CAP) - A * A)


def vc(t):
    return 1 - np.exp(-A * t) * (np.cos(WD * t) + A / WD * np.sin(WD * t))


# method: (rc nrms, rc max, rlc nrms, rlc max, rlc steps bound, rlc rejections bound)
BOUNDS = {
    "TRAP": (1e-5, 2e-5, 5e-4, 2e-3, 1520, 4),
    "GEAR": (3e-5, 5e-5, 1.5e-3, 5e-3, 1520, 5),
    "EULER": (3e-3, 5e-3, 2.5e-2, 8e-2, 1600, 50),
}


@pytest.mark.parametrize("method", sorted(BOUNDS))
def test_method_on_rc_and_rlc(method: str) -> None:
    rc_n, rc_m, rlc_n, rlc_m, steps, rej = BOUNDS[method]
    r = run(
        f"""RC step, METHOD={method}
.OPTIONS METHOD={method}
V1 in 0 DC 1
R1 in out 1k
C1 out 0 1u IC=0
.TRAN 10u 5m UIC
.END"""
    )
    assert_close(r, "V(out)", lambda t: 1 - np.exp(-t / 1e-3), rc_n, rc_m)
    assert_work(r, 760, 3)
    r = run(
        f"""series RLC step, METHOD={method}
.OPTIONS METHOD={method}
V1 in 0 DC 1
R1 in m {R}
L1 m c {L} IC=0
C1 c 0 {CAP} IC=0
.TRAN 20u 20m UIC
.END"""
    )
    assert_close(r, "V(c)", vc, rlc_n, rlc_m)
    assert_work(r, steps, rej)


def test_methods_differ() -> None:
    """The option is honoured: the three methods give three different waveforms."""
    deck = """RLC
.OPTIONS METHOD={m}
V1 in 0 DC 1
R1 in m 10
L1 m c 10m IC=0
C1 c 0 10u IC=0
.TRAN 20u 5m UIC
.END"""
    finals = {m: float(run(deck.format(m=m))["V(c)"][-1]) for m in BOUNDS}
    assert len({round(v, 9) for v in finals.values()}) == 3, finals
