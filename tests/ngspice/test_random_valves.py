"""Random networks with ideal (event-located) diodes (fixed seeds), against ngspice with
the same diodes as XSPICE sidiode elements: the random linear networks of
test_random_linear plus three ideal valves between random nodes (RON 1 / ROFF 1e8 /
VFWD 0 and RON 10 / ROFF 1e7 / VFWD 0.2).

Purpose: event location on topologies nobody tuned (6-31 flips per run, several valves
in series or sharing nodes). Expected: the bar (nrms <= 3e-3, max <= 8e-2). Oracle:
ngspice 39, reltol=1e-6, TMAX 1 us. Of seeds 1-30 explored, 29 pass; seed 10 gives nrms
4.3e-3 on V(n5) where ngspice's defaults give 2.9e-3: after the PULSE edge a ~22 kHz
mode rings with ~9 TMAX steps per period, and both simulators' trapezoidal phase errors
there (±3.7 % and ±2.5 % of the range) dominate.
"""

from __future__ import annotations

import harness as h
import numpy as np
import pytest
from test_random_linear import random_deck

SEEDS = [1, 2, 3, 4, 5, 6]


def valve_deck(seed: int, n: int = 8) -> tuple[str, list[str]]:
    rng = np.random.default_rng(2000 + seed)
    base, signals = random_deck(seed, n)
    lines = base.splitlines()[:-2]  # drop .TRAN and .END
    for m in range(3):
        a, b = rng.choice(np.arange(2, n + 1), size=2, replace=False)
        lines.append(f"D{m} n{a} n{b} DV{m % 2}")
    lines += [
        ".MODEL DV0 D(Ron=1 Roff=1e8 Vfwd=0)",
        ".MODEL DV1 D(Ron=10 Roff=1e7 Vfwd=0.2)",
        ".TRAN 5u 5m",
        ".END",
    ]
    return "\n".join(lines) + "\n", signals


@pytest.mark.parametrize("seed", SEEDS)
def test_random_valve_network_matches_ngspice(seed: int, tmp_path) -> None:
    h.require_ngspice()
    deck, signals = valve_deck(seed)
    tol = {s: (h.DEFAULT_NRMS, h.DEFAULT_MAX) for s in signals}
    ref = h.run_ngspice(h.ngspice_deck(deck, signals, ("ideal-diode",), 1e-6), tmp_path)
    cand = h.run_circsim(deck)
    assert cand.stats["valve_flips"] >= 5
    h.assert_scores(h.score(ref, cand, tol), f"random valve network {seed} vs ngspice")
