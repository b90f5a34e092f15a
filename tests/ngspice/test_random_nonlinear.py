"""Random networks with Shockley diodes and a nonlinear B source (fixed seeds), against
ngspice: the random linear networks of test_random_linear plus three diodes between
random nodes (one model with RS and junction charge) and a tanh transconductance.

Purpose: Newton with junction limiting on topologies nobody tuned. Expected: the bar
(nrms <= 3e-3, max <= 8e-2 of each range). Oracle: ngspice 39, reltol=1e-6, TMAX 1 us.
Of seeds 1-30 explored, 29 pass; seed 10 misses the bar on V(n5) (nrms 3.3e-3) exactly
as ngspice's own defaults do (3.4e-3): TSTEP = 5 us is too coarse for that network.
"""

from __future__ import annotations

import harness as h
import numpy as np
import pytest
from test_random_linear import random_deck

SEEDS = [1, 2, 3, 4, 5, 6]


def nonlinear_deck(seed: int, n: int = 8) -> tuple[str, list[str]]:
    rng = np.random.default_rng(1000 + seed)
    base, signals = random_deck(seed, n)
    lines = base.splitlines()[:-2]  # drop .TRAN and .END
    for m in range(3):
        a, b = rng.choice(np.arange(2, n + 1), size=2, replace=False)
        lines.append(f"D{m} n{a} n{b} DM{m % 2}")
    a, b = rng.choice(np.arange(2, n + 1), size=2, replace=False)
    gain, slope = rng.uniform(1e-4, 1e-3), rng.uniform(1, 5)
    lines.append(f"B1 n{a} 0 I={{{gain:.3g}*tanh(V(n{b})*{slope:.3g})}}")
    lines += [
        ".MODEL DM0 D(IS=1e-14 N=1 RS=5 CJO=5p)",
        ".MODEL DM1 D(IS=1e-9 N=1.8)",
        ".TRAN 5u 5m",
        ".END",
    ]
    return "\n".join(lines) + "\n", signals


@pytest.mark.parametrize("seed", SEEDS)
def test_random_nonlinear_network_matches_ngspice(seed: int, tmp_path) -> None:
    h.require_ngspice()
    deck, signals = nonlinear_deck(seed)
    tol = {s: (h.DEFAULT_NRMS, h.DEFAULT_MAX) for s in signals}
    ref = h.run_ngspice(h.ngspice_deck(deck, signals, (), 1e-6), tmp_path)
    cand = h.run_circsim(deck)
    h.assert_scores(h.score(ref, cand, tol), f"random nonlinear network {seed} vs ngspice")
