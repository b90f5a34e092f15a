"""Operating points (.OP) against ngspice's `op` on the same decks: nonlinear DC networks
where plain Newton needs junction limiting (diodes driven to ~100 A, the flows of
cardiovascular valves: engine-bugs.md #4), and behavioural sources.

ngspice writes its operating point with `write` (a one-point rawfile), read back with
circsim's reader. circsim runs at its default tolerances (RELTOL 1e-3, VNTOL 1e-6), so
each value must agree within 1e-3 relative plus 1e-5 absolute.
"""

from __future__ import annotations

import subprocess

import harness as h
import numpy as np
import pytest

from circsim.results.readers import read

DECKS = {
    "diode_bridge": (
        """diode bridge with a resistive load, DC
V1 p n 12
Rg n 0 1k
D1 p a DM
D2 b p DM
D3 n a DM
D4 b n DM
RL a b 100
.MODEL DM D(IS=2.5n N=1.75 RS=0.05)
.OP
.END
""",
        ["V(p)", "V(n)", "V(a)", "V(b)", "I(V1)"],
    ),
    "behavioural": (
        """nonlinear behavioural network, DC
V1 in 0 2
R1 in a 1k
B1 a 0 I={1m*tanh(V(a)) + 0.2m*V(a)*V(a)}
E1 e 0 VALUE={V(a)*V(a) - 0.5*V(a)}
R2 e b 2k
G1 b 0 VALUE={0.5m*V(b)*V(b)}
R3 b 0 10k
.OP
.END
""",
        ["V(a)", "V(e)", "V(b)", "I(V1)"],
    ),
    "diode_100A": (
        """one diode forward-driven to ~100 A (a valve's flow in mL/s)
V1 a 0 100
R1 a n0 1
D1 n0 0 DM
.MODEL DM D(IS=1e-14 N=1)
.OP
.END
""",
        ["V(n0)", "I(V1)"],
    ),
    "diode_string_100A": (
        """three diodes in series at ~100 A
V1 a 0 100
R1 a n0 1
D1 n0 n1 DM
D2 n1 n2 DM
D3 n2 0 DM
.MODEL DM D(IS=1e-14 N=1)
.OP
.END
""",
        ["V(n0)", "V(n1)", "V(n2)", "I(V1)"],
    ),
    "diode_clamp": (
        """diode clamp of a 5 V source at a few mA
V1 in 0 5
R1 in a 1k
D1 a 0 DM
D2 a k DM
Vk k 0 0.3
.MODEL DM D(IS=1e-14 N=1)
.OP
.END
""",
        ["V(a)", "I(V1)", "I(Vk)"],
    ),
}


def ngspice_op(deck: str, signals: list[str], tmp_path) -> dict[str, float]:
    exe = h.require_ngspice()
    out = tmp_path / "op.raw"
    body = deck.replace(".OP\n", "").replace(".END\n", "")
    vecs = " ".join(s.lower() for s in signals)
    text = body + f"{h.TIGHT_OPTIONS}\n.control\nop\nwrite {out} {vecs}\n.endc\n.end\n"
    cir = tmp_path / "op.cir"
    cir.write_text(text)
    proc = subprocess.run([exe, "-b", str(cir)], capture_output=True, text=True, timeout=60)
    assert out.exists(), proc.stdout + proc.stderr
    r = read(out)
    return {s: float(np.asarray(r[s])[0]) for s in signals}


@pytest.mark.parametrize("name", sorted(DECKS))
def test_operating_point_matches_ngspice(name: str, tmp_path) -> None:
    deck, signals = DECKS[name]
    ref = ngspice_op(deck, signals, tmp_path)
    r = h.run_circsim(deck)
    rows = []
    for s in signals:
        ours = float(np.asarray(r[s])[0])
        ok = abs(ours - ref[s]) <= 1e-3 * abs(ref[s]) + 1e-5
        rows.append(f"{s:<8} circsim {ours:.9g}  ngspice {ref[s]:.9g}  {'ok' if ok else 'FAIL'}")
    table = "\n".join(rows)
    print(f"\n[{name}] ({r.stats.get('op_method')})\n{table}")
    assert "FAIL" not in table, table
