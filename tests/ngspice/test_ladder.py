"""A 100-segment RLC ladder (a lossy transmission line), generated here, against ngspice.

Purpose: a system large enough for the sparse LU path (~300 unknowns), with a travelling
wave, reflections from a mismatched load and many interacting reactive states. Expected: a
pulse launched at n0 arrives at n100 after about 100*sqrt(L*C) = 3.2 us, partly reflects
from the 100 ohm load (Z0 = sqrt(L/C) = 31.6 ohm) and rings down. Oracle: ngspice 39 on the
same deck, reltol=1e-6, TMAX 2 ns. Tolerances: the issue's bar, nrms <= 3e-3 and max
<= 8e-2 of each signal's range, for every 10th node, a mid-line inductor current and the
source current. The edges (0.3 us) and TSTEP (5 ns, hence TMAX) are chosen so that
ngspice at its own defaults meets the bar (worst nrms 1.6e-3); with 0.1 us edges and
10 ns steps ngspice's defaults and circsim both miss it by the same amount (nrms 1.3e-2:
dispersion of the TMAX-limited trapezoidal steps, not a circsim fault).
"""

from __future__ import annotations

import harness as h

N = 100
SIGNALS = [f"V(n{k})" for k in range(10, N + 1, 10)] + ["I(L50)", "I(V1)"]


def ladder_deck(n: int = N) -> str:
    lines = [
        f"{n}-segment RLC ladder driven by a PULSE, mismatched load",
        "V1 n0 0 PULSE(0 1 0.2u 0.3u 0.3u 1u 20u)",
        "Rs n0 s 10",
    ]
    prev = "s"
    for k in range(1, n + 1):
        lines += [
            f"R{k} {prev} m{k} 0.5",
            f"L{k} m{k} n{k} 1u",
            f"C{k} n{k} 0 1n",
        ]
        prev = f"n{k}"
    lines += [f"RL n{n} 0 100", ".TRAN 5n 10u", ".END"]
    return "\n".join(lines) + "\n"


def test_ladder_matches_ngspice(tmp_path) -> None:
    h.require_ngspice()
    deck = ladder_deck()
    tol = {s: (h.DEFAULT_NRMS, h.DEFAULT_MAX) for s in SIGNALS}
    ref = h.run_ngspice(h.ngspice_deck(deck, SIGNALS, (), 2e-9), tmp_path)
    cand = h.run_circsim(deck)
    assert cand.stats["unknowns"] > 300
    h.assert_scores(h.score(ref, cand, tol), "100-segment RLC ladder vs ngspice")
