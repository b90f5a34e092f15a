"""A Cockcroft-Walton voltage multiplier, generated here, against ngspice: many Shockley
diodes (with RS, so each adds an internal node) and capacitors in one system large enough
for the sparse LU path, i.e. the nonlinear devices on the sparse code path.

Purpose: Newton with dozens of junctions switching every cycle, pnjlim, the sparse solver.
Expected: the hold column charges stage by stage, cycle by cycle; with a 10 k load on a
30-stage ladder (output impedance ~ n^3/(12 f C) = 2 Mohm) the top stays at a few volts
while the lower stages climb (~20 V after the 5 cycles run here, ~25 V after 10).
Oracle: ngspice 39 on the same deck, reltol=1e-6, TMAX 2 us. Tolerances: the issue's bar
for every 5th stage node and the source current. The source resistance is 10 ohm: with
1 ohm the conduction spikes in I(V1) are so sharp that ngspice's own defaults miss the bar
(nrms 3.8e-3; circsim 5.5e-3), and with TSTEP 5 us the tight ngspice reference stops with
"timestep too small". Measured with 10 ohm over 10 ms: I(V1) nrms 1.9e-3 for ngspice's
defaults, 2.3e-3 for circsim. The test runs 5 ms (5 cycles: every junction switches in
each; the Python engine took 2.5 min of the suite for 10): I(V1) nrms 1.9e-4, the stages
under 7.1e-5, both engines (2026-12-18).
"""

from __future__ import annotations

import harness as h

STAGES = 30


def multiplier_deck(stages: int = STAGES) -> str:
    lines = [
        f"{stages}-stage Cockcroft-Walton multiplier",
        "V1 in 0 SIN(0 10 1k)",
        "Rsrc in a0 10",
    ]
    # ladder: push column a_k (capacitively coupled to the source), hold column b_k
    prev_a, prev_b = "a0", "0"
    for k in range(1, stages + 1):
        a, b = f"a{k}", f"b{k}"
        lines += [
            f"D{2 * k - 1} {prev_b} {a}x DMOD",
            f"Ca{k} {prev_a} {a}x 1u",
            f"Rx{k} {a}x {a} 1m",
            f"D{2 * k} {a} {b} DMOD",
            f"Cb{k} {prev_b} {b} 1u",
        ]
        prev_a, prev_b = a, b
    lines += [
        f"RL {prev_b} 0 10k",
        ".MODEL DMOD D(IS=1n N=1.5 RS=0.5 CJO=10p)",
        ".TRAN 10u 5m",
        ".END",
    ]
    return "\n".join(lines) + "\n"


def signals(stages: int = STAGES) -> list[str]:
    return [f"V(b{k})" for k in range(5, stages + 1, 5)] + ["I(V1)"]


def test_multiplier_matches_ngspice(tmp_path) -> None:
    h.require_ngspice()
    deck = multiplier_deck()
    sig = signals()
    tol = {s: (h.DEFAULT_NRMS, h.DEFAULT_MAX) for s in sig}
    ref = h.run_ngspice(h.ngspice_deck(deck, sig, (), 2e-6), tmp_path)
    cand = h.run_circsim(deck)
    assert cand.stats["unknowns"] >= 120, cand.stats["unknowns"]  # the sparse path
    h.assert_scores(h.score(ref, cand, tol), "Cockcroft-Walton multiplier vs ngspice")
