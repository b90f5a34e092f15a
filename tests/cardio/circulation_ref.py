"""An independent scipy reproduction of netlists/circulation.cir, for validation.

The four-chamber closed loop written by hand from its equations (docs/cardio-models.md,
"The full circulation"): Smith et al. 2004 ventricles with the septum (an implicit volume,
solved here by a scalar root find at every right-hand-side call) and the pericardium,
Korakianitis & Shi 2006 atria with a raised-cosine contraction ahead of the ventricles,
ideal valves with their open resistances, and Ursino 1998's systemic and pulmonary vessels
(compliances with unstressed volumes, resistances, inertances). Integrated with
`solve_ivp` beat by beat (pieces.py). Nothing here reads the netlist's topology;
`from_netlist` lifts only its `.PARAM` numbers, so both sides use the same values.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import pieces

from circsim.results.waveforms import Result


@dataclass
class Params:
    hr: float = 80.0
    pth: float = -4.0
    # Smith 2004 driver: e = exp(-eb (tm - ec)^2)
    eb: float = 80.0
    ec: float = 0.375
    # free walls and septum: end-systolic elastance, dead volume, EDPVR P0, lambda, V0
    e_lvf: float = 2.8798
    vd_lvf: float = 0.0
    p0_lvf: float = 0.1203
    lam_lvf: float = 0.033
    v0_lvf: float = 0.0
    e_rvf: float = 0.585
    vd_rvf: float = 0.0
    p0_rvf: float = 0.2157
    lam_rvf: float = 0.023
    v0_rvf: float = 0.0
    e_spt: float = 48.754
    vd_spt: float = 2.0
    p0_spt: float = 1.1101
    lam_spt: float = 0.435
    v0_spt: float = 2.0
    p0_pcd: float = 0.5003
    lam_pcd: float = 0.03
    v0_pcd: float = 200.0
    # atria (Shi 2006): elastance EMIN..EMAX, V0; contraction of length taw, AV delay avd
    emin_la: float = 0.15
    emax_la: float = 0.25
    v0_la: float = 4.0
    emin_ra: float = 0.15
    emax_ra: float = 0.25
    v0_ra: float = 4.0
    taw: float = 0.09
    avd: float = 0.12
    # valves (open resistances)
    r_mv: float = 0.0158
    r_av: float = 0.018
    r_tv: float = 0.0237
    r_pv: float = 0.0055
    # pathologies (circulation.inc's AV_EOA, MV_RLEAK; 0: ideal valves): an orifice-law
    # aortic valve dP = R.Q + 4e-4/EOA^2.Q^2 (EOA cm^2), a mitral leak dP/RLEAK both ways
    av_eoa: float = 0.0
    mv_rleak: float = 0.0
    # systemic vessels (Ursino 1998)
    c_sa: float = 0.28
    r_sa: float = 0.06
    l_sa: float = 2.2e-4
    c_sp: float = 2.05
    c_ep: float = 1.67
    r_sp: float = 3.307
    r_ep: float = 1.407
    c_sv: float = 61.11
    r_sv: float = 0.038
    c_ev: float = 50.0
    r_ev: float = 0.016
    # pulmonary vessels (Ursino 1998), intrathoracic
    c_pa: float = 0.76
    r_pa: float = 0.023
    l_pa: float = 1.8e-4
    c_pp: float = 5.8
    r_pp: float = 0.0894
    c_pv: float = 25.37
    r_pv_v: float = 0.0056
    # unstressed volumes (mL): they hold blood but set no pressure
    vu_sa: float = 0.0
    vu_sp: float = 274.4
    vu_ep: float = 336.6
    vu_sv: float = 1121.0
    vu_ev: float = 1375.0
    vu_pa: float = 0.0
    vu_pp: float = 123.0
    vu_pv: float = 120.0


STATE = "v_lv v_rv v_la v_ra p_sa q_sa p_per p_sv p_ev p_pa q_pa p_pp p_pv".split()


def ventricular_onset(p: Params) -> float:
    """Time in the beat where the ventricular drive reaches 5 % (e = 0.05)."""
    return p.ec - np.sqrt(np.log(20.0) / p.eb)


def activations(p: Params, t: float) -> tuple[float, float]:
    tc = 60.0 / p.hr
    tm = t % tc
    e = np.exp(-p.eb * (tm - p.ec) ** 2)
    ta0 = ventricular_onset(p) - p.avd
    ta = (tm - ta0) % tc
    ea = 0.5 * (1.0 - np.cos(2.0 * np.pi * ta / p.taw)) if ta < p.taw else 0.0
    return float(e), float(ea)


def _wall(e, ees, vd, p0, lam, v0, v):
    return e * ees * (v - vd) + (1.0 - e) * p0 * (np.exp(lam * (v - v0)) - 1.0)


def septum_volume(p: Params, e: float, v_lv: float, v_rv: float, guess: float = 5.0) -> float:
    """V_spt with P_spt(V_spt) = P_lvf(V_lv - V_spt) - P_rvf(V_rv + V_spt) (Newton)."""
    x = guess
    for _ in range(60):
        f = (
            _wall(e, p.e_spt, p.vd_spt, p.p0_spt, p.lam_spt, p.v0_spt, x)
            - _wall(e, p.e_lvf, p.vd_lvf, p.p0_lvf, p.lam_lvf, p.v0_lvf, v_lv - x)
            + _wall(e, p.e_rvf, p.vd_rvf, p.p0_rvf, p.lam_rvf, p.v0_rvf, v_rv + x)
        )
        df = (
            e * p.e_spt
            + (1 - e) * p.p0_spt * p.lam_spt * np.exp(p.lam_spt * (x - p.v0_spt))
            + e * p.e_lvf
            + (1 - e) * p.p0_lvf * p.lam_lvf * np.exp(p.lam_lvf * (v_lv - x - p.v0_lvf))
            + e * p.e_rvf
            + (1 - e) * p.p0_rvf * p.lam_rvf * np.exp(p.lam_rvf * (v_rv + x - p.v0_rvf))
        )
        dx = f / df
        x -= dx
        if abs(dx) < 1e-12 * max(1.0, abs(x)):
            break
    return x


def pressures(p: Params, t: float, x: np.ndarray) -> dict[str, float]:
    v_lv, v_rv, v_la, v_ra = x[:4]
    e, ea = activations(p, t)
    vs = septum_volume(p, e, v_lv, v_rv)
    p_lvf = _wall(e, p.e_lvf, p.vd_lvf, p.p0_lvf, p.lam_lvf, p.v0_lvf, v_lv - vs)
    p_rvf = _wall(e, p.e_rvf, p.vd_rvf, p.p0_rvf, p.lam_rvf, p.v0_rvf, v_rv + vs)
    p_peri = p.p0_pcd * (np.exp(p.lam_pcd * (v_lv + v_rv - p.v0_pcd)) - 1.0) + p.pth
    p_la = (p.emin_la + (p.emax_la - p.emin_la) * ea) * (v_la - p.v0_la) + p.pth
    p_ra = (p.emin_ra + (p.emax_ra - p.emin_ra) * ea) * (v_ra - p.v0_ra) + p.pth
    return {
        "lv": p_lvf + p_peri,
        "rv": p_rvf + p_peri,
        "la": p_la,
        "ra": p_ra,
        "spt": vs,
        "peri": p_peri,
        "e": e,
        "ea": ea,
    }


def _mitral(p: Params, dp: float) -> float:
    leak = dp / p.mv_rleak if p.mv_rleak > 0 else 0.0
    return max(dp, 0.0) / p.r_mv + leak


def _aortic(p: Params, dp: float) -> float:
    if dp <= 0.0:
        return 0.0
    if p.av_eoa <= 0:
        return dp / p.r_av
    kb = 4e-4 / p.av_eoa**2  # R.Q + kb.Q^2 = dP, the positive root
    return 2.0 * dp / (p.r_av + np.sqrt(p.r_av**2 + 4.0 * kb * dp))


def flows(p: Params, t: float, x: np.ndarray) -> dict[str, float]:
    _, _, _, _, p_sa, q_sa, p_per, p_sv, p_ev, p_pa, q_pa, p_pp, p_pv = x
    P = pressures(p, t, x)
    return {
        **P,
        "q_mv": _mitral(p, P["la"] - P["lv"]),
        "q_av": _aortic(p, P["lv"] - p_sa),
        "q_tv": max(P["ra"] - P["rv"], 0.0) / p.r_tv,
        "q_pv": max(P["rv"] - p_pa, 0.0) / p.r_pv,
        "q_sp": (p_per - p_sv) / p.r_sp,
        "q_ep": (p_per - p_ev) / p.r_ep,
        "q_sv": (p_sv - P["ra"]) / p.r_sv,
        "q_ev": (p_ev - P["ra"]) / p.r_ev,
        "q_pp": (p_pp - p_pv) / p.r_pp,
        "q_pvn": (p_pv - P["la"]) / p.r_pv_v,
    }


def rhs(t: float, x: np.ndarray, p: Params) -> np.ndarray:
    _, _, _, _, p_sa, q_sa, p_per, p_sv, p_ev, p_pa, q_pa, p_pp, p_pv = x
    f = flows(p, t, x)
    return np.array(
        [
            f["q_mv"] - f["q_av"],
            f["q_tv"] - f["q_pv"],
            f["q_pvn"] - f["q_mv"],
            f["q_sv"] + f["q_ev"] - f["q_tv"],
            (f["q_av"] - q_sa) / p.c_sa,
            (p_sa - p_per - p.r_sa * q_sa) / p.l_sa,
            (q_sa - f["q_sp"] - f["q_ep"]) / (p.c_sp + p.c_ep),
            (f["q_sp"] - f["q_sv"]) / p.c_sv,
            (f["q_ep"] - f["q_ev"]) / p.c_ev,
            (f["q_pv"] - q_pa) / p.c_pa,
            (p_pa - p_pp - p.r_pa * q_pa) / p.l_pa,
            (q_pa - f["q_pp"]) / p.c_pp,
            (f["q_pp"] - f["q_pvn"]) / p.c_pv,
        ]
    )


def blood_volume(p: Params, X: np.ndarray) -> np.ndarray:
    """Total blood volume (mL) of each state row: chambers + stressed + unstressed."""
    return chambers_and_stressed(p, X) + unstressed_volume(p)


def chambers_and_stressed(p: Params, X: np.ndarray) -> np.ndarray:
    """The chambers' volumes and the vessels' stressed volumes (mL) of each state row
    (this module's first 13 columns, which reflex_ref's state starts with)."""
    v_lv, v_rv, v_la, v_ra, p_sa, _, p_per, p_sv, p_ev, p_pa, _, p_pp, p_pv = X.T
    stressed = (
        p.c_sa * p_sa
        + (p.c_sp + p.c_ep) * p_per
        + p.c_sv * p_sv
        + p.c_ev * p_ev
        + p.c_pa * (p_pa - p.pth)
        + p.c_pp * (p_pp - p.pth)
        + p.c_pv * (p_pv - p.pth)
    )
    return v_lv + v_rv + v_la + v_ra + stressed


def unstressed_volume(p: Params) -> float:
    return (
        p.vu_sa
        + p.vu_sp
        + p.vu_ep
        + p.vu_sv
        + p.vu_ev
        + p.vu_pa
        + p.vu_pp
        + p.vu_pv
        + p.v0_la
        + p.v0_ra
    )


def simulate(p: Params, t_end: float, x0, dt_out: float = 1e-3, rtol: float = 1e-8) -> Result:
    """Integrate beat by beat (restarting at each beat start)."""
    c = pieces.cuts(t_end, 60.0 / p.hr)
    spans = [(a, b, (p,)) for a, b in zip(c[:-1], c[1:], strict=True)]
    t, X, _ = pieces.integrate(rhs, x0, spans, dt_out, rtol, max_step=2e-3)
    F = [flows(p, ti, xi) for ti, xi in zip(t, X, strict=True)]
    col = {k: np.array([d[k] for d in F]) for k in F[0]}
    res = Result(time=t, signals=body_signals(X, col), title="circulation_ref")
    res.meta["blood_volume"] = blood_volume(p, X)
    res.meta["state"] = X
    return res


def body_signals(X: np.ndarray, col: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The body's signals under the netlist's names, from the state columns X (this
    module's layout, which reflex_ref extends) and the computed pressures and flows."""
    return {
        "V(lv)": col["lv"],
        "V(rv)": col["rv"],
        "V(la)": col["la"],
        "V(ra)": col["ra"],
        "V(vlv)": X[:, 0],
        "V(vrv)": X[:, 1],
        "V(vla)": X[:, 2],
        "V(vra)": X[:, 3],
        "V(vspt)": col["spt"],
        "V(sa)": X[:, 4],
        "V(per)": X[:, 6],
        "V(sv)": X[:, 7],
        "V(ev)": X[:, 8],
        "V(pa)": X[:, 9],
        "V(pp)": X[:, 11],
        "V(pv)": X[:, 12],
        "I(v_mi)": col["q_mv"],
        "I(v_ao)": col["q_av"],
        "I(v_tr)": col["q_tv"],
        "I(v_pu)": col["q_pv"],
    }


# netlist .PARAM name -> Params field (the same names, upper case, in the netlist; the
# values as the netlist resolves them, its include lib/circulation.inc's included)
def from_netlist(path: str | Path) -> Params:
    from circsim import api

    q = {k.lower(): float(v) for k, v in api.load(path).params.items()}
    kw = {f.name: q[f.name] for f in fields(Params) if f.name in q}
    return replace(Params(), **kw)


# the netlist's roles, on this module's signal names (the same names)
ROLES = {
    "lv_pressure": "V(lv)",
    "lv_volume": "V(vlv)",
    "aortic_pressure": "V(sa)",
    "aortic_flow": "I(v_ao)",
    "mitral_flow": "I(v_mi)",
    "atrial_pressure": "V(la)",
    "rv_pressure": "V(rv)",
    "rv_volume": "V(vrv)",
    "ra_pressure": "V(ra)",
    "pa_pressure": "V(pa)",
    "pulmonary_flow": "I(v_pu)",
}
