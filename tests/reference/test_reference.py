"""The product's transient against the independent reference integrator (integrator.py).

First the oracle itself is held to closed forms; then the product, at tight tolerances,
is compared with it by waveform (interpolated onto the reference's grid: normalised RMS
and largest error), never step for step, so the product's step control can change freely
while this test still says whether the answers are right.
"""

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from reference.integrator import errors, run_reference

import circsim

ROOT = Path(__file__).resolve().parents[2]

RC_STEP = """RC step from rest
V1 in 0 DC 1
R1 in out 1k
C1 out 0 1u IC=0
.TRAN 10u 5m UIC
.END
"""

RLC = """series RLC ringing
V1 in 0 DC 1
R1 in a 10
L1 a b 10m IC=0
C1 b 0 1u IC=0
.TRAN 10u 5m UIC
.END
"""


def test_the_oracle_matches_an_rc_step():
    ref = run_reference(RC_STEP, ["V(out)"], rtol=1e-8)
    exact = 1 - np.exp(-ref.time / 1e-3)
    assert np.max(np.abs(ref["V(out)"] - exact)) < 1e-6


def test_the_oracle_matches_rlc_ringing():
    ref = run_reference(RLC, ["V(b)"], rtol=1e-8)
    t = ref.time
    a, w0 = 10 / (2 * 10e-3), 1 / math.sqrt(10e-3 * 1e-6)
    wd = math.sqrt(w0**2 - a**2)
    exact = 1 - np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t))
    assert np.max(np.abs(ref["V(b)"] - exact)) < 1e-5


TIGHT = ".OPTIONS RELTOL=1e-6\n"

CASES = {
    "rc-pulse": (
        """RC low-pass, a pulse train
V1 in 0 PULSE(0 1 1m 0.1m 0.1m 2m 5m)
R1 in out 1k
C1 out 0 1u
.TRAN 10u 12m
.END
""",
        ["V(out)"],
        {},
    ),
    # TMAX 0.5 µs: SPICE's truncation error watches charges only, and this diode has none,
    # so at TMAX = TSTEP the product misses its conduction peaks by 1.3 % of the range
    # even at RELTOL 1e-6 (2e-3 nrms; 5e-5 at TMAX 0.2 µs): the oracle showed it
    "shockley-rectifier": (
        """half-wave rectifier into an RC
V1 a 0 SIN(0 5 1k)
D1 a b DX
R1 b 0 1k
C1 b 0 1u
.model DX D(IS=1e-14 N=1.5)
.TRAN 10u 3m 0 0.5u
.END
""",
        ["V(b)", "I(V1)"],
        {},
    ),
    "closed-loop-ventricle": (
        ROOT / "netlists" / "cardiovascular.cir",
        ["V(lv)", "V(ao)", "I(V_AO)", "I(V_MI)"],
        {"TSTOP": 1.6},
    ),
}


@functools.cache
def _reference(name: str):
    deck, signals, params = CASES[name]
    return run_reference(str(deck) if isinstance(deck, Path) else deck, signals, 1e-7, **params)


def _tight(deck) -> str:
    text = deck.read_text() if isinstance(deck, Path) else deck
    return text.replace(".TRAN", TIGHT + ".TRAN", 1)


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_product_at_tight_tolerances_matches_the_reference(name, tmp_path):
    deck, signals, params = CASES[name]
    ref = _reference(name)
    if isinstance(deck, Path):  # keep its .INCLUDE paths: a copy beside the original
        path = deck.parent / f".tight-{name}-{tmp_path.name}.cir"
        path.write_text(_tight(deck))
        try:
            r = circsim.simulate(str(path), **params)
        finally:
            path.unlink()
    else:
        r = circsim.simulate(_tight(deck), **params)
    for s in signals:
        nrms, worst = errors(ref, s, r.time, r[s])
        assert nrms < 1e-3 and worst < 1e-2, (s, nrms, worst)
