"""`.STEP TEMP` and `.TEMP` against ngspice: ngspice has no `.step`, so each variant of a
circsim `.STEP TEMP` run is compared with an ngspice `op` of the same deck at `.temp t`.
The temperature reaches the diode (IS(T) with EG and XTI, Vt) and resistors' TC1/TC2."""

from __future__ import annotations

import numpy as np
import pytest
from test_op import ngspice_op

from circsim import api

TEMPS = (-40.0, 0.0, 27.0, 60.0, 100.0)

DECKS = {
    "diode": (
        """diode at several temperatures
V1 in 0 DC 5
R1 in a 1k
D1 a 0 DM
D2 a b DX
R2 b 0 100
.MODEL DM D(IS=1e-14 N=1)
.MODEL DX D(IS=2.5n N=1.75 EG=0.69 XTI=2 TNOM=20)
.OP
.END
""",
        ["V(a)", "V(b)", "I(V1)"],
    ),
    "resistor_tc": (
        """divider with temperature coefficients
V1 in 0 DC 10
R1 in out 1k tc1=0.004 tc2=1e-5
R2 out 0 1k
.OP
.END
""",
        ["V(out)", "I(V1)"],
    ),
}


@pytest.mark.parametrize("name", sorted(DECKS))
def test_step_temp_variants_match_ngspice_at_each_temp(name: str, tmp_path) -> None:
    deck, signals = DECKS[name]
    listed = " ".join(f"{t:g}" for t in TEMPS)
    r = api.simulate(deck.replace(".OP\n", f".STEP TEMP LIST {listed}\n.OP\n"))
    assert [run.params["temp"] for run in r.runs] == list(TEMPS)
    rows = []
    for t, run in zip(TEMPS, r.runs, strict=True):
        at_t = deck.replace(".OP\n", f".TEMP {t:g}\n.OP\n")
        ref = ngspice_op(at_t, signals, tmp_path)
        alone = api.simulate(at_t)  # the variant is the deck at .TEMP t
        for s in signals:
            ours = float(np.asarray(run[s])[0])
            assert ours == float(np.asarray(alone[s])[0])
            ok = abs(ours - ref[s]) <= 1e-3 * abs(ref[s]) + 1e-5
            rows.append(
                f"{t:6g} {s:<7} circsim {ours:.9g} ngspice {ref[s]:.9g} {'ok' if ok else 'FAIL'}"
            )
    table = "\n".join(rows)
    print(f"\n[{name}]\n{table}")
    assert "FAIL" not in table, table
    first = float(np.asarray(r.runs[0][signals[0]])[0])
    assert first != float(np.asarray(r.runs[-1][signals[0]])[0])  # the temperature did reach it
