"""An independent scipy reproduction of netlists/circulation_reflex.cir, for validation.

The four-chamber circulation of circulation_ref.py with Ursino 1998's baroreflex of
ursino_ref.py closing the loop (docs/cardio-models.md, "Reflex control"): the sensed
pressure is the systemic arterial pressure; the reflex sets the heart period, both
ventricles' end-systolic elastances, the splanchnic and extrasplanchnic peripheral
resistances and both venous unstressed volumes; the beat is driven by the cardiac phase φ
(dφ/dt = 1/T(t)), the time in the beat is tm = frac(φ)·T on the time scale of Ursino's
systole duration. Written by hand from the equations; integrated with `solve_ivp` between
the phase's wraps (a terminal event where φ reaches the next integer). Nothing here reads
the netlist: scenario_ref.py maps the body's resolved `.PARAM` numbers and start onto it
(the netlist is lib/circulation.inc with REFLEX=1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import pieces
import ursino_ref as U
from circulation_ref import Params as Plant
from circulation_ref import _wall, body_signals, chambers_and_stressed, septum_volume

from circsim.results.waveforms import Result


@dataclass
class Params:
    plant: Plant = field(default_factory=Plant)
    reflex: U.Params = field(default_factory=U.Params)
    # Ursino's systole duration Tsys = tsys0 - ksys/T, relative to its value at tref
    tsys0: float = 0.5
    ksys: float = 0.075
    tref: float = 0.75
    # the reflex's basal Emax (Ursino) at which the ventricles are Smith's
    emlv_ref: float = 2.95
    emrv_ref: float = 1.75
    # peripheral resistances: the reflex's R_sp, R_ep times k_r
    k_r: float = 0.75
    # a constant heart period instead of the reflex's (None: the reflex sets it)
    fixed_period: float | None = None
    # a bleeding current out of the systemic arteries (mL/s; scenario_ref's haemorrhage)
    # and the times of its corners, where the integration restarts
    bleed: Callable[[float], float] | None = None
    corners: tuple[float, ...] = ()


N_PLANT = 13
N_REFLEX = 30
STATE_NAMES = (
    "v_lv v_rv v_la v_ra p_sa q_sa p_per p_sv p_ev p_pa q_pa p_pp p_pv".split()
    + ["y"]
    + [f"c2_{k}" for k in range(8)]
    + [f"c5_{k}" for k in range(8)]
    + [f"cv_{k}" for k in range(8)]
    + "de dr dv dts dtv phi".split()
)


def reflex_outputs(p: Params, x: np.ndarray) -> dict[str, float]:
    r = p.reflex
    de, dr, dv, dts, dtv = x[N_PLANT + 25 : N_PLANT + 30]
    out = {k: float(v) for k, v in U.outputs(r, de, dr, dv, dts, dtv).items()}
    if p.fixed_period is not None:
        out["hp"] = p.fixed_period
        out["hr"] = 60.0 / p.fixed_period
    return out


def activations(p: Params, x: np.ndarray, k: float) -> tuple[float, float]:
    """Ventricular drive e and atrial activation at the state x, with floor(φ) = k."""
    pl = p.plant
    hp = reflex_outputs(p, x)["hp"]
    s = (p.tsys0 - p.ksys / hp) / (p.tsys0 - p.ksys / p.tref)
    tm = (x[-1] - k) * hp / s
    e = math.exp(-pl.eb * (tm - pl.ec) ** 2)
    ta0 = pl.ec - math.sqrt(math.log(20.0) / pl.eb) - pl.avd
    ta = tm - ta0
    ea = 0.5 * (1.0 - math.cos(2.0 * math.pi * ta / pl.taw)) if 0.0 < ta < pl.taw else 0.0
    return e, ea


def plant_values(p: Params, x: np.ndarray, k: float) -> dict[str, float]:
    pl = p.plant
    out = reflex_outputs(p, x)
    v_lv, v_rv, v_la, v_ra, p_sa, q_sa, p_per, p_sv, p_ev, p_pa, q_pa, p_pp, p_pv = x[:N_PLANT]
    e, ea = activations(p, x, k)
    e_lvf = pl.e_lvf * out["emlv"] / p.emlv_ref
    e_rvf = pl.e_rvf * out["emrv"] / p.emrv_ref
    wall = replace(pl, e_lvf=e_lvf, e_rvf=e_rvf)
    vs = septum_volume(wall, e, v_lv, v_rv)
    p_lvf = _wall(e, e_lvf, pl.vd_lvf, pl.p0_lvf, pl.lam_lvf, pl.v0_lvf, v_lv - vs)
    p_rvf = _wall(e, e_rvf, pl.vd_rvf, pl.p0_rvf, pl.lam_rvf, pl.v0_rvf, v_rv + vs)
    p_peri = pl.p0_pcd * (math.exp(pl.lam_pcd * (v_lv + v_rv - pl.v0_pcd)) - 1.0) + pl.pth
    p_la = (pl.emin_la + (pl.emax_la - pl.emin_la) * ea) * (v_la - pl.v0_la) + pl.pth
    p_ra = (pl.emin_ra + (pl.emax_ra - pl.emin_ra) * ea) * (v_ra - pl.v0_ra) + pl.pth
    lv, rv = p_lvf + p_peri, p_rvf + p_peri
    r_sp, r_ep = p.k_r * out["rsp"], p.k_r * out["rep"]
    return {
        **out,
        "lv": lv,
        "rv": rv,
        "la": p_la,
        "ra": p_ra,
        "spt": vs,
        "e": e,
        "ea": ea,
        "q_mv": max(p_la - lv, 0.0) / pl.r_mv,
        "q_av": max(lv - p_sa, 0.0) / pl.r_av,
        "q_tv": max(p_ra - rv, 0.0) / pl.r_tv,
        "q_pv": max(rv - p_pa, 0.0) / pl.r_pv,
        "q_sp": (p_per - p_sv) / r_sp,
        "q_ep": (p_per - p_ev) / r_ep,
        "q_sv": (p_sv - p_ra) / pl.r_sv,
        "q_ev": (p_ev - p_ra) / pl.r_ev,
        "q_pp": (p_pp - p_pv) / pl.r_pp,
        "q_pvn": (p_pv - p_la) / pl.r_pv_v,
    }


def reflex_rhs(r: U.Params, psa: float, xr: np.ndarray) -> np.ndarray:
    """d/dt of the reflex's 30 states (ursino_ref's equations with URSINO_REFLEX's 8-lag
    delay chains), driven by the sensed arterial pressure psa."""
    a = r.tz / r.tp
    y, c2, c5, cv = xr[0], xr[1:9], xr[9:17], xr[17:25]
    de, dr, dv, dts, dtv = xr[25:30]
    fcs = U.fcs(r, y + a * psa)
    d = np.empty_like(xr)
    d[0] = ((1 - a) * psa - y) / r.tp
    for chain, src, td, off in (
        (c2, U.fes(fcs), r.d_e, 1),
        (c5, c2[-1], r.d_v - r.d_e, 9),
        (cv, U.fev(fcs), r.dtv, 17),
    ):
        prev = np.concatenate([[src], chain[:-1]])
        d[off : off + 8] = (prev - chain) * 8.0 / td
    s2, s5 = float(U.sigma(c2[-1])), float(U.sigma(c5[-1]))
    d[25] = (s2 - de) / r.tau_e
    d[26] = (s2 - dr) / r.tau_r
    d[27] = (s5 - dv) / r.tau_v
    d[28] = (s2 - dts) / r.tau_ts
    d[29] = (r.gtv * cv[-1] - dtv) / r.tau_tv
    return d


def rhs(t: float, x: np.ndarray, p: Params, k: float) -> np.ndarray:
    pl, r = p.plant, p.reflex
    f = plant_values(p, x, k)
    _, _, _, _, p_sa, q_sa, p_per, p_sv, p_ev, p_pa, q_pa, p_pp, p_pv = x[:N_PLANT]
    d = np.empty_like(x)
    d[N_PLANT : N_PLANT + N_REFLEX] = reflex_rhs(r, p_sa, x[N_PLANT : N_PLANT + N_REFLEX])
    # the venous unstressed volumes move: dV_u/dt leaves the compliances (Ursino)
    dvu_sv = r.g_vsv * d[N_PLANT + 27]
    dvu_ev = r.g_vev * d[N_PLANT + 27]
    d[:N_PLANT] = [
        f["q_mv"] - f["q_av"],
        f["q_tv"] - f["q_pv"],
        f["q_pvn"] - f["q_mv"],
        f["q_sv"] + f["q_ev"] - f["q_tv"],
        (f["q_av"] - q_sa - (p.bleed(t) if p.bleed is not None else 0.0)) / pl.c_sa,
        (p_sa - p_per - pl.r_sa * q_sa) / pl.l_sa,
        (q_sa - f["q_sp"] - f["q_ep"]) / (pl.c_sp + pl.c_ep),
        (f["q_sp"] - f["q_sv"] - dvu_sv) / pl.c_sv,
        (f["q_ep"] - f["q_ev"] - dvu_ev) / pl.c_ev,
        (f["q_pv"] - q_pa) / pl.c_pa,
        (p_pa - p_pp - pl.r_pa * q_pa) / pl.l_pa,
        (q_pa - f["q_pp"]) / pl.c_pp,
        (f["q_pp"] - f["q_pvn"]) / pl.c_pv,
    ]
    d[-1] = 1.0 / f["hp"]
    return d


def reflex_steady_state(r: U.Params, pressure: float) -> np.ndarray:
    """The reflex's 30 states at rest under a constant sensed pressure (URSINO_REFLEX's P0
    start): the afferent at (1 − τz/τp)·P, every chain stage at its input, the effectors
    on their static map."""
    a = r.tz / r.tp
    f = U.fcs(r, pressure)
    s = float(U.sigma(U.fes(f)))
    return np.concatenate(
        [[(1 - a) * pressure], np.full(8, U.fes(f)), np.full(8, U.fes(f)), np.full(8, U.fev(f))]
        + [np.full(4, s), [r.gtv * float(U.fev(f))]]
    )


def blood_volume(p: Params, X: np.ndarray) -> np.ndarray:
    """Chambers + stressed + unstressed volumes (the venous ones the reflex's), mL."""
    pl, r = p.plant, p.reflex
    dv = X[:, N_PLANT + 27]
    unstressed = (
        (pl.vu_sa + pl.vu_sp + pl.vu_ep + pl.vu_pa + pl.vu_pp + pl.vu_pv + pl.v0_la + pl.v0_ra)
        + (r.vusv0 + r.g_vsv * dv)
        + (r.vuev0 + r.g_vev * dv)
    )
    return chambers_and_stressed(pl, X[:, :N_PLANT]) + unstressed


def simulate(p: Params, t_end: float, x0, dt_out: float = 1e-3, rtol: float = 1e-8) -> Result:
    """Integrate from x0 (STATE_NAMES order), restarting at every wrap of the phase and
    at every corner of the bleeding."""
    x = np.array(x0, dtype=float)
    t0 = 0.0
    ts, xs, ks = [np.array([0.0])], [x[None, :]], [np.array([math.floor(x[-1])])]
    while t0 < t_end - 1e-12:
        k = math.floor(x[-1] + 1e-12)

        def wrap(t, x, p, k):
            return x[-1] - (k + 1)

        wrap.terminal = True
        wrap.direction = 1
        t1 = min([c for c in p.corners if c > t0 + 1e-12] + [t_end])
        sol = pieces.solve_piece(rhs, t0, t1, x, (p, float(k)), dt_out, rtol, 2e-3, wrap)
        ts.append(sol.t)
        xs.append(sol.y.T)
        ks.append(np.full(sol.t.size, float(k)))
        if sol.status == 1:  # the wrap: a point there (its left limit), then go on
            te, xe = sol.t_events[0][0], sol.y_events[0][0]
            ts.append(np.array([te]))
            xs.append(xe[None, :])
            ks.append(np.array([float(k)]))
            x, t0 = xe.copy(), te
            x[-1] = k + 1.0  # exactly on the integer: the next piece starts its beat
        elif t1 < t_end:  # a corner of the bleeding: go on from there
            x, t0 = sol.y[:, -1].copy(), t1
        else:
            break
    t = np.concatenate(ts)
    X = np.vstack(xs)
    K = np.concatenate(ks)
    order = np.argsort(t, kind="stable")
    t, X, K = t[order], X[order], K[order]
    F = [plant_values(p, xi, ki) for xi, ki in zip(X, K, strict=True)]
    col = {key: np.array([d[key] for d in F]) for key in F[0]}
    sig = {
        **body_signals(X, col),
        "V(phi)": X[:, -1],
        **{f"V({k})": col[k] for k in ("hp", "hr", "emlv", "emrv", "rsp", "rep", "vusv", "vuev")},
    }
    res = Result(time=t, signals=sig, title="reflex_ref")
    res.meta["blood_volume"] = blood_volume(p, X)
    res.meta["state"] = X
    return res
