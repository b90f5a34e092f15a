"""`.AC` against ngspice 39's `.ac` on the same decks (ngspice run in the test, tight
options, its binary rawfile read by `circsim.read`), and ngspice loading the complex raw
files circsim writes.

The small-signal solution is linear algebra at the bias point, so linear decks must agree
to rounding (1e-9 relative of the complex values); a nonlinear deck agrees as far as the
two bias points do (1e-5: the thermal voltages differ, see the diode deck).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from harness import ngspice_deck, require_ngspice, run_ngspice

from circsim import api
from circsim.results.readers import read

ROOT = Path(__file__).resolve().parents[2]
LIB = ROOT / "netlists" / "lib" / "cardio.lib"

DECKS = {
    "windkessel": (
        f"""4-element windkessel input impedance
.INCLUDE "{LIB}"
I_IN 0 ao AC 1
X_WK ao 0 WK4_P PARAMS: ZC=0.05 L=0.008 C=1.3 R=1.1
.ac dec 40 0.001 1k
.end
""",
        ["v(ao)"],
        1e-9,
    ),
    "rlc": (
        """series RLC with a phased source and a controlled stage
V1 in 0 DC 1 AC 2 30
R1 in a 10
L1 a b 1m
C1 b out 10u
R2 out 0 5
E1 e 0 out 0 -3
G1 0 g b 0 2m
R3 g 0 1k
.ac oct 20 10 100k
.end
""",
        ["v(out)", "v(b)", "v(e)", "v(g)", "i(v1)", "i(l1)"],
        1e-9,
    ),
    "diode": (
        """a Shockley diode with series resistance and charge, and a B source
V1 a 0 DC 0.9 AC 1
R1 a d 100
D1 d 0 DM
C1 d 0 1n
B1 0 x I={1m*tanh(2*V(d))}
R2 x 0 1k
.model DM D(IS=1e-14 N=1.3 RS=2 CJO=5p VJ=0.7 M=0.4 TT=10n)
.ac dec 10 1k 10G
.end
""",
        ["v(d)", "v(x)", "i(v1)"],
        # ngspice 39's k and q (CODATA 2014) give a thermal voltage 3.4e-7 above circsim's
        # (SI 2019): the bias point's diode current is 3e-6 apart, and so is gd
        1e-5,
    ),
    "transformer": (
        """coupled coils (K), an F and an H stage, values written with units
V1 in 0 AC 1V
R1 in p 50ohm
L1 p 0 1mH
L2 s 0 4mH
K1 L1 L2 0.95
R2 s 0 1kohm
C2 s 0 100nF
F1 0 f V1 2
R3 f 0 10
H1 h 0 V1 100
R4 h 0 1k
.ac dec 20 10Hz 1MegHz
.end
""",
        ["v(s)", "v(f)", "v(h)", "i(v1)", "i(l2)"],
        1e-9,
    ),
    "opamp_subckt": (
        """an inverting amplifier around a one-pole op-amp subcircuit, AC magnitude a parameter
.param gain=1e5 rin=10k
.subckt opamp inp inn out
E1 x 0 inp inn {gain}
R1 x y 1k
C1 y 0 1.59u
E2 out 0 y 0 1
.ends
V1 in 0 DC 0 AC {1/2} 0
R1 in n {rin}
R2 n out 100k
C2 n out 10p
X1 0 n out opamp
.ac oct 10 1 10Meg
.end
""",
        ["v(out)", "v(n)", "v(x1.y)"],
        1e-9,
    ),
    "tline": (
        """lossless lines in cascade into an RC load (T: Z0/TD and F/NL forms)
I1 0 a AC 1
R0 a 0 1k
T1 a 0 b 0 Z0=50 TD=1u
Rb b 0 500
T2 b 0 c 0 Z0=75 F=100k NL=0.3
RL c 0 100
CL c 0 1n
.ac dec 50 1k 10meg
.end
""",
        ["v(a)", "v(b)", "v(c)"],
        1e-9,
    ),
    "coupling_signs": (
        """a negative and a zero coupling coefficient (ngspice's inductive-systems example)
V1 in 0 dc=0 ac=1
R1 in p 10
L1 p 0 10u
L2 s 0 11u
L3 t 0 10u
R2 s 0 1k
R3 t 0 1k
K12 L1 L2 -0.9
K13 L1 L3 0
.ac dec 5 1k 10Meg
.end
""",
        ["v(s)", "v(t)", "v(p)", "i(l1)"],
        1e-9,
    ),
    "resistor_ac": (
        """ngspice's resistor ac= (the .AC resistance), scale= on R, C and L, with m=
* the resistances of ngspice's tests/resistance/res_partition.cir and res_array.cir
V1 in 0 DC 1 AC 1
R1 in a 1k ac=3k
R2 a 0 2k ac=500 m=2
R3 a b 10 ac=5 scale=1k
C3 b 0 100n scale=10
R4 in c 10 scale=100 m=4
L4 c 0 1m scale=20
.ac dec 5 10 100k
.end
""",
        ["v(a)", "v(b)", "v(c)", "i(v1)"],
        1e-9,
    ),
    "source_forms": (
        """every way of writing AC on a source, PSPICE's and ngspice's (dc= ac=, DISTOF ignored, M=)
V1 n1 0 AC 1 0
V2 n2 0 DC 0 AC 1
V3 n3 0 SIN(0 1 1k) AC 2 45
V4 n4 0 AC 0.5 -60 SIN(0 1 1k)
V5 n5 0 3 AC 1.5
V6 n6 0 AC
V7 n7 0 AC 2 DC 1
V8 n8 0 DC 1 PULSE(0 1 1m 1u 1u 1m 2m) AC 0.25 10
I1 0 n9 AC 0.5 -30
I2 0 n10 DC 1m AC 3m 120
V11 n11 0 dc=1 ac=2 30
I3 0 n12 dc=0 ac=1
V13 n13 0 DC 0 AC 1 SIN 0 1 1K 0 0 DISTOF1 0 DISTOF2 0
I4 0 n14 AC 1 30 M=3
R1 n1 0 1
R2 n2 0 1
R3 n3 0 1
R4 n4 0 1
R5 n5 0 1
R6 n6 0 1
R7 n7 0 1
R8 n8 0 1
R9 n9 0 2
R10 n10 0 1k
R11 n11 0 1
R12 n12 0 3
R13 n13 0 1
R14 n14 0 2
.ac lin 3 1 3
.end
""",
        [f"v(n{k})" for k in range(1, 15)],
        1e-12,
    ),
}


@pytest.mark.parametrize("name", sorted(DECKS))
def test_ac_matches_ngspice(name, tmp_path):
    require_ngspice()
    text, signals, rtol = DECKS[name]
    ref = run_ngspice(ngspice_deck(text, signals), tmp_path)
    ours = api.simulate(text)
    assert ref.analysis == ours.analysis == "ac"
    np.testing.assert_allclose(ours.frequency, ref.frequency, rtol=1e-12)
    for s in signals:
        assert np.iscomplexobj(ref[s])
        np.testing.assert_allclose(ours[s], ref[s], rtol=rtol, atol=0, err_msg=s)


@pytest.mark.parametrize("binary", [False, True])
def test_ngspice_loads_the_raw_files_circsim_writes(tmp_path, binary):
    exe = require_ngspice()
    text, _, _ = DECKS["rlc"]
    ours = api.simulate(text)
    mine = tmp_path / "ours.raw"
    ours.to_raw(mine, binary=binary)
    back = tmp_path / "back.raw"
    (tmp_path / "load.cir").write_text(
        "load circsim's raw file\n.control\n"
        f"load {mine}\nset filetype=binary\nwrite {back} v(out) v1#branch\n.endc\n.end\n"
    )
    proc = subprocess.run(
        [exe, "-b", str(tmp_path / "load.cir")], capture_output=True, text=True, timeout=120
    )
    assert back.exists(), proc.stdout + proc.stderr
    again = read(back)
    assert again.analysis == "ac"
    digits = 0 if binary else 1e-15  # ASCII holds ngspice's 16 digits
    np.testing.assert_allclose(again.frequency, ours.frequency, rtol=digits)
    np.testing.assert_allclose(again["v(out)"], ours["V(out)"], rtol=digits)
    np.testing.assert_allclose(again["v1#branch"], ours["I(V1)"], rtol=digits)
