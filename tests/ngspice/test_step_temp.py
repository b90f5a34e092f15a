"""`.STEP TEMP` and `.TEMP` against ngspice: ngspice has no `.step`, so each variant of a
circsim `.STEP TEMP` run is compared with an ngspice `op` of the same deck at `.temp t`.
The temperature reaches the diode (IS(T) with EG and XTI, Vt; ngspice's ISR, NR and IKF;
the breakdown knee) and resistors' TC1/TC2."""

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
    "diode_ngspice_terms": (
        """ngspice's recombination current and knee, and breakdown with N > 1
V1 in 0 DC 5
R1 in a 1Meg
D1 a 0 DR
R2 in b 20
D2 b 0 DK
V2 0 c DC 12
R3 c k 1k
D3 k 0 DB
.MODEL DR D(IS=1e-15 N=1.05 ISR=3e-11 NR=2 M=0.4 VJ=0.6)
.MODEL DK D(IS=1e-14 IKF=20m RS=0.5)
.MODEL DB D(IS=1e-14 N=1.6 BV=6.2 IBV=2m)
.OP
.END
""",
        ["V(a)", "V(b)", "V(k)", "I(V1)"],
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


def test_options_temp_is_the_circuit_temperature(tmp_path) -> None:
    """ngspice's `.OPTIONS TEMP=t` (Xyce's BUG_402 decks set it so) is `.TEMP t`: circsim
    warned and simulated 27 °C, 2.5 % off ngspice's diode currents."""
    deck, signals = DECKS["diode_ngspice_terms"]
    as_option = api.simulate(deck.replace(".OP\n", ".OPTIONS TEMP=60\n.OP\n"))
    as_card = api.simulate(deck.replace(".OP\n", ".TEMP 60\n.OP\n"))
    ref = ngspice_op(deck.replace(".OP\n", ".OPTIONS TEMP=60\n.OP\n"), signals, tmp_path)
    for s in signals:
        ours = float(np.asarray(as_option[s])[0])
        assert ours == float(np.asarray(as_card[s])[0]), s
        assert abs(ours - ref[s]) <= 1e-3 * abs(ref[s]) + 1e-5, (s, ours, ref[s])
    # beside a .TEMP card, the card's temperature is simulated, with a warning
    both = api.load(deck.replace(".OP\n", ".OPTIONS TEMP=60\n.TEMP 0\n.OP\n"))
    assert both.temp == 0.0
    assert any("TEMP=60 beside .TEMP" in w.message for w in both.warnings)
