"""ngspice's B-source ddt() against circsim's (circsim.elaborate.stateful), and both against
the closed form.

Purpose: ddt() of a nonlinear expression of node voltages (B V=) and of a node voltage as
a current (B I=) inside a loaded circuit. Oracle: ngspice 39 on the same deck at tight
tolerances (harness), judged from 0.1 ms on: ngspice's ddt divides the last step's change
by the step, so on its first steps (1e-12 s) and at breakpoints it spikes (here up to 56×
the signal's range at 49 µs; with a PULSE beside it, 90× at the corner) and stays first
order after (nrms 6.6e-3 against the closed form, where circsim's is 9.4e-5: its ddt is a
charge under the integrator's own error control). Tolerance: the issue's bar, nrms 1e-2.
"""

from __future__ import annotations

import harness as h
import numpy as np

DECK = """ngspice ddt() in B sources
V1 a 0 SIN(0 1 500)
R0 a 0 1k
B1 d 0 V=ddt(V(a)*V(a))
Rd d 0 10
V2 p 0 SIN(0 1 300)
Rx p x 100
Cx x 0 2u
B2 0 q I=1m*ddt(V(x))
Cq q 0 1u
Rq q 0 1k
.TRAN 5u 6m
.END
"""
SIGNALS = ["V(d)", "V(q)", "V(x)"]


def test_ddt_matches_ngspice_after_its_start(tmp_path) -> None:
    h.require_ngspice()
    ref = h.run_ngspice(h.ngspice_deck(DECK, SIGNALS, (), 2e-6), tmp_path)
    cand = h.run_circsim(DECK)
    tol = {s: (1e-2, 3e-2) for s in SIGNALS}
    h.assert_scores(h.score(ref, cand, tol, window=(1e-4, None)), "ddt vs ngspice")
    # and the closed form d(sin²)/dt = ω·sin(2ωt) sides with circsim
    w = 2 * np.pi * 500

    def off(r):
        t = np.asarray(r.time)
        keep = t > 1e-4
        err = np.asarray(r["V(d)"])[keep] - w * np.sin(2 * w * t[keep])
        return np.sqrt(np.mean(err**2)) / (2 * w)

    print(f"against the closed form: circsim {off(cand):.2e}, ngspice {off(ref):.2e}")
    assert off(cand) < 1e-3 < off(ref), (off(cand), off(ref))
