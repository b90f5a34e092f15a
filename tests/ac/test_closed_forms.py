"""`.AC` against closed forms: the small-signal solution is linear algebra, so each result
must equal its formula to rounding (judged at 1e-9 relative, the issue asks 1e-6).

- the parallel 4-element windkessel's input impedance Z(f) = V/I with an `I` source of
  AC 1 into the aortic node: Z = (ZC ∥ jωL) + (R ∥ 1/(jωC)), i.e.
  Z = jωL·ZC/(ZC + jωL) + R/(1 + jωRC), inline and as the shipped example netlist;
- an RC low-pass (V(out) and the source current), an RL high-pass (I(L1)), a series RLC
  at resonance with a phased source, superposed V and I sources with phases, E and G;
- a Shockley diode's small signal at its bias point: V(d)/V(a) = 1/(1 + R·(gd + jωCd))
  with gd = (Id + IS)/(N·Vt) + GMIN and Cd = Cj(Vd) + TT·(gd − GMIN), Cj continued
  linearly above FC·VJ as in SPICE;
- the frequency grids of DEC/OCT/LIN (ngspice 39's rules, where they make sense).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from circsim import api
from circsim.circuit import Ac
from circsim.devices.base import VT_300K
from circsim.solve.acsweep import frequencies

ROOT = Path(__file__).resolve().parents[2]
LIB = ROOT / "netlists" / "lib" / "cardio.lib"
RTOL = 1e-9


def w_of(r) -> np.ndarray:
    return 2 * np.pi * r.frequency


def windkessel_z(f, zc, lval, c, r):
    jw = 2j * np.pi * np.asarray(f)
    return jw * lval * zc / (zc + jw * lval) + r / (1 + jw * r * c)


def test_windkessel_input_impedance():
    zc, lval, c, r = 0.05, 0.008, 1.3, 1.1
    res = api.simulate(
        f"""wk4 input impedance
.INCLUDE "{LIB}"
I_IN 0 ao AC 1
X_WK ao 0 WK4_P PARAMS: ZC={zc} L={lval} C={c} R={r}
.AC DEC 40 0.001 1k
.END
"""
    )
    assert res.analysis == "ac" and len(res.frequency) == 240 + 1
    z = res["V(ao)"]
    assert np.iscomplexobj(z)
    np.testing.assert_allclose(z, windkessel_z(res.frequency, zc, lval, c, r), rtol=RTOL)
    # the limits: R at DC, ZC at high frequency
    assert abs(z[0]) == pytest.approx(r, rel=1e-4)
    assert abs(z[-1]) == pytest.approx(zc, rel=1e-3)


def test_the_shipped_impedance_example_is_the_closed_form():
    path = ROOT / "netlists" / "windkessel_impedance.cir"
    circuit = api.load(path)
    p = circuit.params
    res = api.simulate(path)
    want = windkessel_z(res.frequency, p["zc"], p["l"], p["c"], p["r"])
    np.testing.assert_allclose(res["V(ao)"], want, rtol=RTOL)
    # its .MEAS AC cards read the same Z
    assert res.measures["z_dc"] == pytest.approx(abs(want[0]), rel=1e-12)
    k = int(np.argmin(np.abs(want)))
    assert res.measures["z_min"] == pytest.approx(abs(want[k]), rel=1e-12)
    assert res.measures["f_min"] == pytest.approx(res.frequency[k], rel=1e-12)


def test_rc_low_pass_and_the_source_current():
    res = api.simulate(
        "rc\nV1 in 0 DC 5 AC 1\nR1 in out 1k\nC1 out 0 1u\n.AC DEC 20 1 100k\n.END\n"
    )
    jwrc = 1j * w_of(res) * 1e3 * 1e-6
    np.testing.assert_allclose(res["V(out)"], 1 / (1 + jwrc), rtol=RTOL)
    # I(V1) is the current into V1's + terminal: minus what it drives into R1 and C1
    i = (1 - 1 / (1 + jwrc)) / 1e3
    np.testing.assert_allclose(res["I(V1)"], -i, rtol=RTOL)
    np.testing.assert_allclose(res["VDB(out)"], 20 * np.log10(np.abs(1 / (1 + jwrc))), atol=1e-9)
    np.testing.assert_allclose(res["VP(out)"], -np.degrees(np.arctan(jwrc.imag)), atol=1e-9)


def test_rl_high_pass_inductor_current():
    res = api.simulate("rl\nV1 in 0 AC 1\nR1 in out 10\nL1 out 0 10m\n.AC OCT 8 1 100k\n.END\n")
    jwl = 1j * w_of(res) * 10e-3
    np.testing.assert_allclose(res["V(out)"], jwl / (10 + jwl), rtol=RTOL)
    np.testing.assert_allclose(res["I(L1)"], 1 / (10 + jwl), rtol=RTOL)


def test_series_rlc_at_resonance_with_a_phased_source():
    # L = 1/(4π²) H and C = 1 F resonate at exactly 1 Hz, which LIN 11 0.5 1.5 lands on
    lval = 1 / (4 * np.pi**2)
    res = api.simulate(
        f"""rlc
V1 in 0 SIN(0 1 50) AC 2 30
R1 in a 1
L1 a b {lval!r}
C1 b out 1
R2 out 0 1
.AC LIN 11 0.5 1.5
.MEAS AC peak MAX VM(out)
.MEAS AC fpeak MAX_AT VM(out)
.MEAS AC ph FIND VP(out) AT=1
.END
"""
    )
    jw = 1j * w_of(res)
    want = 2 * np.exp(1j * np.radians(30)) * 1 / (2 + jw * lval + 1 / (jw * 1))
    np.testing.assert_allclose(res["V(out)"], want, rtol=RTOL)
    assert res.measures["peak"] == pytest.approx(1.0, rel=1e-12)
    assert res.measures["fpeak"] == pytest.approx(1.0, rel=1e-12)
    assert res.measures["ph"] == pytest.approx(30.0, rel=1e-9)


def test_sources_superpose_with_their_phases_and_dc_sources_are_ac_grounds():
    res = api.simulate(
        """superposition
I1 0 n DC 3 AC 0.5 -30
I2 n 0 AC 0.25 90
R1 n 0 2
V2 m 0 DC 7
R2 n m 2
V3 x 0 PULSE(0 1 0 1u 1u 1m 2m) AC 1 45
E1 y 0 x 0 10
G1 0 z x 0 0.1
R3 z 0 5
.AC LIN 3 1 3
.END
"""
    )
    # n sees R1 ∥ R2 = 1 Ω (V2 is an AC ground); I1 injects 0.5∠−30°, I2 pulls 0.25∠90°
    v_n = 1.0 * (0.5 * np.exp(-1j * np.pi / 6) - 0.25j)
    np.testing.assert_allclose(res["V(n)"], np.full(3, v_n), rtol=RTOL)
    vx = np.exp(1j * np.pi / 4)
    np.testing.assert_allclose(res["V(y)"], np.full(3, 10 * vx), rtol=RTOL)
    np.testing.assert_allclose(res["V(z)"], np.full(3, 0.1 * vx * 5), rtol=RTOL)
    assert np.all(res["V(m)"] == 0)


def test_shockley_diode_small_signal_at_its_bias_point():
    IS, N, CJO, VJ, M, TT = 1e-14, 1.5, 5e-12, 0.7, 0.4, 20e-9
    deck = f"""diode
V1 a 0 DC 0.8 AC 1
R1 a d 1k
D1 d 0 DM
.MODEL DM D(IS={IS} N={N} CJO={CJO} VJ={VJ} M={M} TT={TT})
.OP
.AC DEC 10 1k 1G
.END
"""
    res = api.simulate(deck)
    op, ac = res.analyses["op"], res.analyses["ac"]
    vd = float(op["V(d)"][0])
    nvt = N * VT_300K
    idiode = IS * np.expm1(vd / nvt)
    assert idiode == pytest.approx((0.8 - vd) / 1e3, rel=1e-6)  # the bias point itself
    gmin = 1e-12
    gj = (idiode + IS) / nvt
    fc = 0.5  # SPICE's FC: above FC·VJ the depletion charge continues linearly
    assert vd > fc * VJ
    cj = CJO / (1 - fc) ** (1 + M) * (1 - fc * (1 + M) + M * vd / VJ)
    cd = cj + TT * gj
    want = 1 / (1 + 1e3 * (gj + gmin + 1j * w_of(ac) * cd))
    np.testing.assert_allclose(ac["V(d)"], want, rtol=1e-7)  # gj from the OP's rounding
    assert abs(want[-1]) < 0.5 * abs(want[0])  # the charge matters over this span


@pytest.mark.parametrize(
    "sweep, n, f0, f1, want",
    [
        ("dec", 10, 1.0, 100e3, 10.0 ** (np.arange(51) / 10)),
        ("dec", 3, 1.0, 1e3, 10.0 ** (np.arange(10) / 3)),
        # ngspice 39: floor(log10(7700/3)·10) = 34 equal steps ending on 7700 exactly
        ("dec", 10, 3.0, 7.7e3, 3.0 * (7.7e3 / 3.0) ** (np.arange(35) / 34)),
        ("dec", 1, 1.0, 5.0, [1.0, 5.0]),  # less than a step apart: both ends
        ("dec", 10, 2.0, 2.0, [2.0]),
        ("oct", 2, 1.0, 10.0, 2.0 ** (np.arange(7) / 2)),  # OCT need not end on fstop
        ("lin", 5, 1.0, 10.0, [1.0, 3.25, 5.5, 7.75, 10.0]),
        ("lin", 2, 1.0, 10.0, [1.0, 10.0]),  # ngspice 39 makes one point here
        ("lin", 1, 1.0, 10.0, [1.0]),
        ("lin", 3, 0.0, 10.0, [0.0, 5.0, 10.0]),
    ],
)
def test_frequency_grids(sweep, n, f0, f1, want):
    got = frequencies(Ac(sweep, n, f0, f1))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert got[0] == f0
    if sweep != "oct" and not (sweep == "lin" and n == 1):
        assert got[-1] == f1


@pytest.mark.parametrize("n", [10, 70])
def test_transmission_line_arterial_model_input_impedance(n):
    """n TL_SEG sections of aorta ending in a WK3 against the chain of the sections' ABCD
    matrices: 10 sections are a sparse layout solved densely (32 unknowns), 70 go to
    SuperLU per frequency (212 unknowns, above acsweep.DENSE_MAX)."""
    from circsim.solve.acsweep import DENSE_MAX

    rs, ls, cs = 3.7e-4, 1.76e-3, 0.227
    rc, c, r = 0.04, 1.4, 1.0
    cards = [f"X{k} s{k} s{k + 1} TL_SEG PARAMS: R={rs} L={ls} C={cs}" for k in range(n)]
    res = api.simulate(
        "\n".join(
            [
                "aorta as a line",
                f'.INCLUDE "{LIB}"',
                "I_IN 0 s0 AC 1",
                *cards,
                f"X_WK s{n} 0 WK3 PARAMS: RC={rc} C={c} R={r}",
                ".PROBE V(s0)",
                ".AC DEC 20 0.1 100",
                ".END",
            ]
        )
    )
    assert (res.stats["unknowns"] > DENSE_MAX) == (n == 70)
    assert res.stats["unknowns"] > 14  # a sparse layout either way (SPARSE_THRESHOLD)
    jw = 1j * w_of(res)
    z = rc + r / (1 + jw * r * c)
    for _ in range(n):  # from the load back to the inlet: Zin = Zseries + (Zout ∥ 1/Yshunt)
        z = rs + jw * ls + z / (1 + jw * cs * z)
    np.testing.assert_allclose(res["V(s0)"], z, rtol=RTOL)


@pytest.mark.parametrize("bias, rvalve", [(1.0, 0.1), (-1.0, 1e6)])
def test_an_ideal_valve_is_linearised_in_the_state_of_the_bias_point(bias, rvalve):
    """Forward-biased the valve is RON, reverse-biased ROFF: H = 1/(1 + Rvalve·(1/R + jωC))."""
    res = api.simulate(
        f"""valve
V1 a 0 DC {bias} AC 1
D1 a b DV
R1 b 0 1
C1 b 0 1m
.MODEL DV D(RON=0.1 ROFF=1e6 VFWD=0.2)
.AC DEC 5 0.1 1k
.END
"""
    )
    want = 1 / (1 + rvalve * (1 + 1j * w_of(res) * 1e-3))
    np.testing.assert_allclose(res["V(b)"], want, rtol=RTOL)
