"""Every nonlinear device's assembled Jacobian against a central finite difference of the
discretised residual, at several operating points (all regions of the Shockley diode,
both with and without the charge term alpha*dq/dx).

Devices: Shockley diode (IS, N, RS internal node, GMIN, reverse and breakdown regions,
CJO/VJ/M junction charge below and above FC*VJ, TT diffusion charge, ISR/NR and IKF);
behavioural R, C and L whose values depend on their own and on other signals; the charge
form Q={expr}; B V= and I= sources, E/G VALUE sources with nonlinear expressions of
voltages, currents and time, and E TABLE.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference.assembler import Assembler
from residual import assert_jacobian, index, system_of

DIODE = """Shockley diode with RS, junction and diffusion charge, breakdown
V1 a 0 DC 0
D1 a b DMOD
R1 b 0 1k
.MODEL DMOD D(IS=1e-14 N=1.3 RS=2 BV=5 CJO=10p VJ=0.7 M=0.4 FC=0.5 TT=1n)
.TRAN 1u 1m
.END"""

DIODE_NGSPICE = DIODE.replace("TT=1n)", "TT=1n ISR=1e-10 NR=2 IKF=5m)")

DIODE_GROUNDED = """Shockley diodes with a grounded terminal (cathode, then anode)
V1 a 0 DC 0
D1 a 0 DMOD
R1 a b 1k
D2 0 b DMOD2
.MODEL DMOD D(IS=1e-14 N=1.3 CJO=10p TT=1n)
.MODEL DMOD2 D(IS=1e-12 N=1 RS=1 CJO=5p)
.TRAN 1u 1m
.END"""

BEHAVIOURAL = """behavioural R, C, L and the charge form
V1 in 0 DC 1
R0 in a 100
R1 a b R={1k + 200*V(a,b)*V(a,b) + 100*V(c)}
C1 b 0 C={1u*(1 + 0.5*tanh(V(b))) + 0.1u*V(c)*V(c)}
C2 c 0 Q={1u*V(c) + 0.3u*V(c)**3 + 0.1u*V(c)*V(b)}
R2 b c 500
L1 c d L={1m*(1 + V(b)*V(b)) + 1m*TIME}
R3 d 0 10
.TRAN 1u 1m
.END"""

SOURCES = """nonlinear B, E and G sources
V1 in 0 DC 1
R0 in a 100
R1 a 0 1k
B1 b 0 V={V(a)*V(a) + exp(V(a)/2) + sin(TIME)*V(a)}
R2 b c 1k
B2 c 0 I={1m*V(b)*tanh(V(c)) + 1m*I(V1)*V(c)}
E1 e 0 VALUE={PWR(V(c), 1.5) + LIMIT(V(b), -1, 2)*V(a)}
R3 e c 1k
G1 c 0 VALUE={1m*V(e)*V(e)/(1 + V(a)*V(a))}
ETAB t 0 TABLE {V(c)*V(a)} = (-1, -2) (0, 0.5) (1, 1) (5, 4)
R4 t c 1k
.TRAN 1u 1m
.END"""


SWITCH = """PSPICE smooth switches (VSWITCH, ISWITCH) in their transition regions
V1 in 0 DC 1
R0 in a 100
S1 a b c 0 SMOD
Rb b 0 1k
Vc c 0 DC 0.5
W1 a 0 Vc WMOD
.MODEL SMOD VSWITCH(RON=2 ROFF=1e5 VON=1 VOFF=0.2)
.MODEL WMOD ISWITCH(RON=5 ROFF=1e4 ION=2m IOFF=0.5m)
.TRAN 1u 1m
.END"""


def check(deck: str, x_of, t: float, alpha: float) -> None:
    sys_ = system_of(deck)
    assert sys_.nl_devices, "the deck has no nonlinear device to test"
    assert_jacobian(sys_, Assembler(sys_), x_of(sys_), t, alpha)


@pytest.mark.parametrize("alpha", [0.0, 2e6])
@pytest.mark.parametrize(
    "vd", [-6.0, -4.0, -1.0, -0.01, 0.2, 0.45, 0.62, 0.75, 0.8], ids=lambda v: f"vd={v:g}"
)
@pytest.mark.parametrize("deck", [DIODE, DIODE_NGSPICE], ids=["spice", "isr_ikf"])
def test_shockley_diode(vd: float, alpha: float, deck: str) -> None:
    """Regions: breakdown (vd < -BV'), reverse (vd < -3 N Vt), forward below and above
    FC*VJ (the junction charge's two branches); with ngspice's recombination current and
    knee (ISR, IKF) in the forward ones."""

    def x_of(s):
        x = np.zeros(s.n)
        x[index(s, "V(a)")] = vd + 0.05
        x[index(s, "V(b)")] = 0.0  # R1 draws nothing: row b sees the diode's current alone
        x[s.ix.node_index["d1#internal"]] = vd
        x[index(s, "I(V1)")] = -1e-3
        return x

    check(deck, x_of, 1e-4, alpha)


@pytest.mark.parametrize("alpha", [0.0, 2e6])
@pytest.mark.parametrize("va", [-0.5, 0.3, 0.7])
def test_shockley_diode_grounded_terminal(va: float, alpha: float) -> None:
    """Ground is dropped from the stamps: the companion must still be right."""

    def x_of(s):
        x = np.zeros(s.n)
        x[index(s, "V(a)")] = va
        x[index(s, "V(b)")] = -va
        x[s.ix.node_index["d2#internal"]] = -0.9 * va
        x[index(s, "I(V1)")] = 1e-3
        return x

    check(DIODE_GROUNDED, x_of, 1e-4, alpha)


@pytest.mark.parametrize("alpha", [0.0, 1e4])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_behavioural_passives(seed: int, alpha: float) -> None:
    rng = np.random.default_rng(seed)
    check(BEHAVIOURAL, lambda s: rng.uniform(-1.5, 1.5, s.n), 0.37, alpha)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_nonlinear_sources(seed: int) -> None:
    rng = np.random.default_rng(seed)

    # V(c) > 0 keeps PWR away from its cusp at 0; V(b) inside LIMIT's linear range and
    # the TABLE argument away from its corners, where the derivative jumps.
    def x_of(s):
        x = rng.uniform(-1, 1, s.n)
        x[index(s, "V(c)")] = rng.uniform(0.3, 0.9)
        x[index(s, "V(b)")] = rng.uniform(-0.8, 1.8)
        x[index(s, "V(a)")] = rng.uniform(0.1, 0.9)
        return x

    check(SOURCES, x_of, 0.21, 0.0)


@pytest.mark.parametrize(("vc", "ic"), [(0.3, 0.7e-3), (0.6, 1.2e-3), (0.95, 1.9e-3)])
def test_smooth_switches(vc: float, ic: float) -> None:
    """The control voltage/current inside (VOFF, VON) / (IOFF, ION), where R(x) is the
    cubic-exponential law and depends on the control."""

    def x_of(s):
        x = np.zeros(s.n)
        x[index(s, "V(in)")] = 1.0
        x[index(s, "V(a)")] = 0.8
        x[index(s, "V(b)")] = 0.3
        x[index(s, "V(c)")] = vc
        x[index(s, "I(Vc)")] = ic
        x[index(s, "I(V1)")] = -2e-3
        return x

    check(SWITCH, x_of, 0.0, 0.0)
