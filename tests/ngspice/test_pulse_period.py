"""PULSE at the end of its first period, against ngspice 39: ngspice wraps the time into a
period only once it is past the first one (`time > PER` in its source load), so a pulse
longer than its period (tr + pw + tf > per: Xyce's RLC/rlc.cir and BUG_1152 write a step
as PULSE(0 10 0 0 0 10 10)) is still at v2 at t = per; past it, the pulse repeats."""

from __future__ import annotations

import numpy as np
from harness import ngspice_deck, run_ngspice, score

from circsim import api

DECK = """a pulse longer than its period
V1 in 0 PULSE(0 10 0 0 0 10 10)
R1 in a 3
L1 a b 1
C1 b 0 0.5
.TRAN 0.01 {stop}
.END
"""


def test_pulse_at_the_end_of_its_first_period_is_ngspices(tmp_path):
    for stop, last in ((10, 10.0), (10.005, 5.0)):
        text = DECK.format(stop=stop)
        ref = run_ngspice(ngspice_deck(text, ["v(in)", "v(b)"]), tmp_path)
        ours = api.simulate(text)
        assert ours.time[-1] == ref.time[-1] == stop
        # at t = 10 still v2; 5 ms into the next period halfway up its 10 ms rise again
        np.testing.assert_allclose(ours["V(in)"][-1], last, rtol=1e-9)
        np.testing.assert_allclose(ref["v(in)"][-1], last, rtol=1e-9)
        # V(in) jumps back to 0 just after t = 10: judged as a waveform before the jump only
        judged = {"V(in)": (1e-3, 1e-2), "V(b)": (3e-3, 8e-2)} if stop == 10 else {}
        judged["V(b)"] = (3e-3, 8e-2)
        for s in score(ref, ours, judged):
            assert s.ok, s
