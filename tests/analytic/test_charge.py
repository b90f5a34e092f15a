"""Charge-based time-varying capacitors: the closed form of i = v*dC/dt and conservation of
total charge (blood volume) in closed loops of capacitors, resistors and ideal valves.

A constant 1 V across C(t) = 1 + 0.5*sin(2*pi*t) draws i = v*dC/dt = pi*cos(2*pi*t); the
source's I(V1), the current into its + terminal, is the negative of that. In a closed loop
with no path to ground other than the capacitors, sum(q) is constant: checked to 1e-4 (mL)
for a time-varying-C ventricle and for the PSPICE idiom of a volume integrator with an
elastance E source.
"""

from __future__ import annotations

import numpy as np
from closed_form import assert_close, assert_work, run


def test_time_varying_capacitor_draws_v_dc_dt() -> None:
    r = run(
        """1 V across C(t) = 1 + 0.5 sin(2 pi t)
V1 a 0 DC 1
C1 a 0 C={1 + 0.5*sin(2*pi*time)}
.TRAN 1m 2
.END"""
    )
    # t = 0 is the bias point (no current through a capacitor): skipped.
    assert_close(r, "I(V1)", lambda t: -np.pi * np.cos(2 * np.pi * t), 1e-5, 1e-5)
    assert_work(r, 3010, 3)


def test_time_varying_capacitor_ngspice_mode_draws_nothing() -> None:
    """CAPMODE=NGSPICE is i = C(t)*dv/dt: zero with a constant voltage (documented), and
    zero at the bias point too (engine-bugs.md #1: it drew -dC/dt there)."""
    r = run(
        """the same, ngspice's capacitor
.OPTIONS CAPMODE=NGSPICE
V1 a 0 DC 1
C1 a 0 C={1 + 0.5*sin(2*pi*time)}
.TRAN 1m 2
.END"""
    )
    assert abs(r["I(V1)"][0]) < 1e-12
    assert np.max(np.abs(r["I(V1)"])) < 1e-4


LOOP = """closed loop: C(t) ventricle, ideal valves, three compliances
.PARAM T=0.8 EMAX=2 EMIN=0.06
.MODEL DV D(Ron=1m Roff=1e9 Vfwd=0)
CLV lv 0 C={1/(EMIN + (EMAX - EMIN)*PWR(MAX(SIN(2*pi*TIME/T), 0), 2))}
Dm la lv DV
Rm la lv 1e6
Da lv ao DV
Ra ao ao2 0.02
Ca ao2 0 0.08
Rc ao2 as 0.04
Cs as 0 1.33
Rs as la 1.0
Cr la 0 4.4
.IC V(lv)=8 V(ao2)=80 V(as)=78 V(la)=8
.TRAN 1m 2.4 UIC
.END
"""


def _loop_charge(r) -> np.ndarray:
    t = np.asarray(r.time)
    a = np.maximum(np.sin(2 * np.pi * t / 0.8), 0) ** 2
    clv = 1 / (0.06 + (2 - 0.06) * a)
    return clv * r["V(lv)"] + 0.08 * r["V(ao2)"] + 1.33 * r["V(as)"] + 4.4 * r["V(la)"]


def test_closed_loop_conserves_charge_time_varying_c() -> None:
    r = run(LOOP)
    q = _loop_charge(r)
    vol = np.asarray(r.time)
    assert vol[-1] == 2.4
    ejected = np.max(r["V(lv)"]) > 60 and r.stats["valve_flips"] >= 8  # the heart beats
    assert ejected, (np.max(r["V(lv)"]), r.stats["valve_flips"])
    drift = float(np.max(np.abs(q - q[0])))
    print(f"total charge {q[0]:.6g} mL, largest drift {drift:.3g} mL")
    assert drift <= 1e-4
    assert_work(r, 4000, 10)


INTEGRATOR = """closed loop, PSPICE idiom: volume integrator, elastance E source, ideal valves
.PARAM T=0.8 EMAX=2 EMIN=0.06 V0=10
.MODEL DV D(Ron=1m Roff=1e9 Vfwd=0)
Cr la 0 4.4
Vmi la m1 0
Dm m1 lv DV
ELV lv 0 VALUE={(EMIN + (EMAX - EMIN)*PWR(MAX(SIN(2*pi*TIME/T), 0), 2))*(V(vol) - V0)}
Cvol vol 0 1
Gvol 0 vol VALUE={I(Vmi) - I(Vao)}
Vao lv a1 0
Da a1 ao DV
Ca ao 0 0.08
Rc ao as 0.04
Cs as 0 1.33
Rs as la 1.0
.IC V(la)=7.8 V(lv)=7.8 V(ao)=80 V(as)=75 V(vol)=140
.TRAN 1m 2.4 UIC
.END
"""


def test_closed_loop_conserves_volume_with_integrator() -> None:
    r = run(INTEGRATOR)
    total = r["V(vol)"] + 4.4 * r["V(la)"] + 0.08 * r["V(ao)"] + 1.33 * r["V(as)"]
    assert np.ptp(r["V(vol)"]) > 30 and r.stats["valve_flips"] >= 8  # the heart beats
    drift = float(np.max(np.abs(total - total[0])))
    print(f"total volume {total[0]:.6g} mL, largest drift {drift:.3g} mL")
    assert drift <= 1e-4
    assert_work(r, 4000, 10)


def test_cardiovascular_model_conserves_volume() -> None:
    """The project's closed-loop heart model (netlists/cardiovascular.cir: elastance LV
    with a volume integrator V(vol), ideal valves, reservoir C_V = 4.4 on la, the Simaan
    arterial load C_A = 0.08 on ao and C_S = 1.33 on art) keeps its stressed blood volume
    V(vol) + 4.4 V(la) + 0.08 V(ao) + 1.33 V(art) = 266.3 mL over two and a half beats."""
    from pathlib import Path

    from circsim.api import simulate

    path = Path(__file__).parents[2] / "netlists" / "cardiovascular.cir"
    r = simulate(path, TSTOP=2)
    total = r["V(vol)"] + 4.4 * r["V(la)"] + 0.08 * r["V(ao)"] + 1.33 * r["V(art)"]
    assert r.time[-1] == 2 and r.stats["valve_flips"] >= 8
    assert abs(total[0] - 266.3) < 0.5, total[0]
    drift = float(np.max(np.abs(total - total[0])))
    print(f"stressed volume {total[0]:.4f} mL, largest drift {drift:.3g} mL")
    assert drift <= 1e-4
