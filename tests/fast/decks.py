"""The decks tests/fast runs the kernel on: one per device family and method, the shipped
netlists, and RLC ladders of any size (sparse from 14 unknowns)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CASES = {
    "sources": """sources: every source function into resistors and capacitors
V1 a 0 PULSE(0 5 1m 0.2m 0.3m 2m 5m)
R1 a b 1k
C1 b 0 1u
V2 c 0 SIN(1 2 300 0.5m 50 30)
R2 c d 500
C2 d 0 2u IC=0.5
V3 e 0 EXP(0 3 1m 1m 6m 2m)
R3 e f 200
L3 f 0 10m
V4 g 0 SFFM(0 1 500 2 60)
R4 g 0 1k
V5 h 0 PWL(0 0 1m 2 2m 2 3m -1) r=1m
R5 h i 100
C5 i 0 5u
I6 0 j PULSE(0 1m 0.5m 0.1m 0.1m 1m 3m)
R6 j 0 2k
C6 j 0 1u
.TRAN 10u 12m
.END
""",
    "shockley": """shockley: rectifier with RS, CJO, TT and a zener in breakdown
V1 in 0 SIN(0 10 1k)
D1 in out DMOD
R1 out 0 1k
C1 out 0 1u
D2 0 z DZ
R2 in z 200
.MODEL DMOD D(IS=1e-14 N=1.2 RS=5 CJO=2p VJ=0.7 M=0.4 TT=5n)
.MODEL DZ D(IS=1e-12 BV=4.7 IBV=1m)
.TRAN 10u 4m
.END
""",
    "behavioural": """behavioural: nonlinear B/E/G sources, time-affine E, expression R/C/L
V1 a 0 SIN(0 2 200)
Ra a 0 1k
B1 b 0 V={tanh(V(a))*2 + limit(V(a), -1, 1)}
Rb b 0 1k
G1 0 c VALUE={1m*pwr(V(a),2) + if(V(a) > 0.5, 1m, 0)}
Cc c 0 1u
Rc c 0 1k
E1 d 0 VALUE={(1 + 0.5*sin(2*pi*50*TIME))*V(a)}
Rd d 0 1k
Rt d e R={1k + 500*sin(2*pi*100*TIME)}
Ce e 0 C={1u*(1 + 0.5*cos(2*pi*80*TIME))}
Cq f 0 Q={1u*V(f) + 0.1u*V(f)**3}
Rf a f 1k
Cn g 0 C={1u*(1 + 0.1*V(g))}
Rg a g 1k
Ln h 0 L={1m*(1 + 0.2*abs(I(Ln)))}
Rh a h 100
Rnl a k R={1k*(1 + 0.1*V(a)**2)}
Ck k 0 1u
Lt k m L={1m + 0.5m*sin(2*pi*100*TIME)}
Rm m 0 10
.TRAN 20u 20m
.END
""",
    # (Rs: D1 with RON=0 straight onto C1 would move C1's voltage by a jump of its
    # switching tolerance when it opens, an impulse of current no step size resolves)
    "valves": """valves: ideal diodes with RON, ROFF and VFWD in a pumped loop
V1 a 0 SIN(0 10 50)
D1 a m DI
Rs m b 5
R1 b 0 100
C1 b 0 10u
D2 b c DI2
C2 c 0 20u
R2 c a 50
.MODEL DI D(RON=0)
.MODEL DI2 D(RON=1 ROFF=1meg VFWD=0.3)
.TRAN 50u 60m
.END
""",
    "switches": """switches: hysteretic SW and CSW, PSPICE VSWITCH and ISWITCH
V1 c 0 SIN(0 2 100)
Rc c 0 1k
V2 s 0 5
S1 s a c 0 SWH
Ra a 0 100
Vsense s b1 0
W1 b1 b Vsense CSWH
Rb b 0 200
S2 s d c 0 SMOOTH
Rd d 0 100
W2 s e V1 ISMOOTH
Re e 0 100
Cd d 0 1u
.MODEL SWH SW(VT=0.5 VH=0.2 RON=1 ROFF=1meg)
.MODEL CSWH CSW(IT=10m IH=2m RON=2 ROFF=1meg)
.MODEL SMOOTH VSWITCH(RON=1 ROFF=1meg VON=1 VOFF=-1)
.MODEL ISMOOTH ISWITCH(RON=5 ROFF=1meg ION=1m IOFF=-1m)
.TRAN 10u 30m
.END
""",
    "gear_tstart": """gear method with TSTART and no UIC
V1 a 0 PULSE(0 1 0 1m 1m 4m 10m)
R1 a b 1k
C1 b 0 1u
L1 b c 1m
R2 c 0 10
.OPTIONS METHOD=GEAR
.TRAN 20u 30m 5m
.END
""",
    "capmode_ngspice": """C(t) with CAPMODE=NGSPICE: i = C(t) dv/dt (the -dC/dt conductance)
V1 a 0 SIN(1 1 50)
R1 a b 100
Cv b 0 C={1m*(1 + 0.5*sin(2*pi*10*TIME))}
.OPTIONS CAPMODE=NGSPICE
.TRAN 50u 0.2
.END
""",
    "euler": """backward Euler
V1 a 0 SIN(0 1 100)
R1 a b 100
C1 b 0 10u
.OPTIONS METHOD=EULER
.TRAN 50u 20m
.END
""",
    "dynamic_table": """tables whose points move with time (their derivative: table_slope)
V1 a 0 SIN(0 1.5 100)
R1 a 0 1k
V2 c 0 SIN(0.5 0.4 37)
R5 c 0 1k
B1 b 0 V={table(V(a), -1, 0, 0.5 + 0.4*sin(6.283*100*TIME), 1 + 0.3*TIME, 3, -1)}
R2 b 0 1k
B2 d 0 I={1m*table(V(a)*V(c), -1, 2*TIME, 0.2 + TIME, 1, 2, -1)}
R3 d 0 1k
.TRAN 10u 30m
.END
""",
}

# the shipped transient models (netlists/windkessel_impedance.cir is an .AC example)
NETLISTS = [
    p
    for p in sorted((ROOT / "netlists").glob("*.cir"))
    if re.search(r"(?im)^\.tran\b", p.read_text())
] + [ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir"]


def ladder(segments: int) -> str:
    lines = ["RLC ladder (sparse matrix in the kernel)", "V1 n0 0 PULSE(0 100 0 1m 1m 20m 50m)"]
    for k in range(1, segments + 1):
        lines += [
            f"R{k} n{k - 1} m{k} 0.5",
            f"L{k} m{k} n{k} 1m",
            f"C{k} n{k} 0 10u",
        ]
    lines += [f"RL n{segments} 0 50", ".TRAN 0.1m 60m", ".END"]
    return "\n".join(lines) + "\n"
