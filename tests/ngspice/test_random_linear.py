"""Random linear RLC networks (fixed seeds) with PULSE and SIN sources and linear E/G
sources, each against ngspice on the same deck.

Purpose: circuits nobody hand-tuned, so the engine's stamps, topology handling and step
control meet the bar on arbitrary linear topologies, not only on the cases above. Every
node has a capacitor to ground (no floating or purely algebraic loops) and a resistive
path to ground through the tree of resistors; element values span three decades.
Expected: smooth responses; the bar is the issue's (nrms <= 3e-3, max <= 8e-2 of each
node voltage's range). Oracle: ngspice 39, reltol=1e-6, TMAX 1 us.
"""

from __future__ import annotations

import harness as h
import numpy as np
import pytest

SEEDS = [1, 2, 3, 4, 5, 6]


def random_deck(seed: int, n: int = 8) -> tuple[str, list[str]]:
    rng = np.random.default_rng(seed)
    nodes = [f"n{k}" for k in range(1, n + 1)]
    lines = [f"random linear network, seed {seed}"]
    lines.append("V1 n1 0 PULSE(0 1 0.2m 20u 50u 1m 3m)")
    lines.append(f"V2 s2 0 SIN(0 0.5 {rng.uniform(300, 900):.1f})")
    lines.append(f"Rs2 s2 n{n} {rng.uniform(10, 1000):.4g}")
    for k in range(2, n + 1):  # a random spanning tree of resistors
        j = int(rng.integers(1, k))
        lines.append(f"R{k} n{j} n{k} {10 ** rng.uniform(1, 4):.4g}")
    for k in range(2, n + 1):
        lines.append(f"C{k} n{k} 0 {10 ** rng.uniform(-8, -6):.4g}")
        lines.append(f"Rg{k} n{k} 0 {10 ** rng.uniform(3, 5):.4g}")
    for m in range(3):  # extra branches: series R-L and plain R between random nodes
        a, b = rng.choice(np.arange(2, n + 1), size=2, replace=False)
        lines.append(f"Rx{m} n{a} x{m} {10 ** rng.uniform(1, 3):.4g}")
        lines.append(f"Lx{m} x{m} n{b} {10 ** rng.uniform(-4, -2):.4g}")
    a, b, c = rng.choice(np.arange(2, n + 1), size=3, replace=False)
    lines.append(f"E1 e1 0 n{a} 0 {rng.uniform(-2, 2):.3f}")
    lines.append(f"Re1 e1 n{b} {10 ** rng.uniform(2, 4):.4g}")
    lines.append(f"G1 0 n{c} n{a} n{b} {rng.uniform(-1e-4, 1e-4):.3g}")
    lines += [".TRAN 5u 5m", ".END"]
    return "\n".join(lines) + "\n", [f"V({x})" for x in nodes[1:]] + ["I(V1)"]


@pytest.mark.parametrize("seed", SEEDS)
def test_random_linear_network_matches_ngspice(seed: int, tmp_path) -> None:
    h.require_ngspice()
    deck, signals = random_deck(seed)
    tol = {s: (h.DEFAULT_NRMS, h.DEFAULT_MAX) for s in signals}
    ref = h.run_ngspice(h.ngspice_deck(deck, signals, (), 1e-6), tmp_path)
    cand = h.run_circsim(deck)
    h.assert_scores(h.score(ref, cand, tol), f"random linear network {seed} vs ngspice")
