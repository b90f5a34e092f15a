"""An independent scipy reproduction of the scenarios built on netlists/lib/circulation.inc.

The four-chamber circulation's flows come from circulation_ref.py (written by hand from the
equations); this adds, from docs/cardio-models.md ("Scenarios on the full circulation"),
what a scenario puts on it: an LVAD branch from the LV to the systemic arteries (its head
from pump_ref.py, the cannula inertance and the suction law on the transmural LV
pressure), a bleeding current out of the systemic arteries, and Ursino's baroreflex closed
on the systemic arterial pressure (reflex_ref.py's equations, the 8-lag delay chains)
acting on the peripheral resistances (K_RFX.theta) and the venous unstressed volumes (a
vein's pressure is its stressed volume over C minus (Vu(t) - VU)/C). Integrated with
solve_ivp between the model's corners (beat starts, pump-speed and bleeding corners).
With the reflex pacing the heart (REFLEX=1 and RFX_HEART=1, circulation.inc's default),
the run is reflex_ref.py's closed loop (the cardiac phase, the reflex's heart rate and
Emax) with the bleeding added; this module only maps the netlist's start onto it.
Nothing reads the netlists' topology: `scenario_params` lifts only the resolved .PARAM
numbers (circulation.inc's, overridden by the scenario netlist's, as the netlist reads).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import pieces
import pump_ref
import reflex_ref
import ursino_ref
from circulation_ref import Params, flows

from circsim.results.waveforms import Result

IC_NAMES = "VLV0 VRV0 VLA0 VRA0 PSA0 QSA0 PPER0 PSV0 PEV0 PPA0 QPA0 PPP0 PPV0".split()


def scenario_params(path: str | Path, **overrides: float) -> dict[str, float]:
    """The netlist's resolved top-level .PARAM values (circulation.inc's, the netlist's
    overrides, then `overrides`), lower-case: numbers only, no topology."""
    from circsim import api

    return {k.lower(): float(v) for k, v in api.load(path, overrides or None).params.items()}


def circulation_params(q: dict[str, float]) -> Params:
    """circulation_ref's parameters with the body's scale hooks applied (K_ELV ...)."""
    p = replace(Params(), **{f.name: q[f.name] for f in fields(Params) if f.name in q})
    return replace(
        p,
        e_lvf=p.e_lvf * q["k_elv"],
        e_rvf=p.e_rvf * q["k_erv"],
        p0_lvf=p.p0_lvf * q["k_edp"],
        r_sp=p.r_sp * q["k_rs"],
        r_ep=p.r_ep * q["k_rs"],
        c_sa=p.c_sa * q["k_csa"],
    )


@dataclass
class Scenario:
    p: Params
    x0: tuple[float, ...]
    head: Callable[[float, float], float] | None = None  # pump head H(Q, w), or no pump
    speed: Callable[[float], float] = lambda t: 0.0
    q0: float = 0.0
    bleed: Callable[[float], float] | None = None  # mL/s out of the systemic arteries
    reflex: ursino_ref.Params | None = None
    k_rfx: float = 0.75
    k_rs: float = 1.0
    p_rfx: float = 92.0
    corners: tuple[float, ...] = ()  # times where a source has a corner
    paced: bool = False  # the reflex sets the heart rate and Emax (RFX_HEART)
    reflex_x0: np.ndarray | None = None  # the reflex's 30 start states (None: at p_rfx)
    phi0: float = 0.0


def from_netlist(path: str | Path, **overrides: float) -> Scenario:
    q = scenario_params(path, **overrides)
    return Scenario(
        p=circulation_params(q),
        x0=tuple(q[n.lower()] for n in IC_NAMES),
        q0=q.get("qp0", 0.0),
        k_rfx=q["k_rfx"],
        k_rs=q["k_rs"],
        p_rfx=q["p_rfx"],
        reflex=ursino_ref.Params() if q["reflex"] > 0 else None,
        paced=q["reflex"] > 0 and q["rfx_heart"] > 0,
        reflex_x0=_reflex_start(q) if q["rfx_state"] > 0 else None,
        phi0=q["phi0"],
    )


def _reflex_start(q: dict[str, float]) -> np.ndarray:
    """URSINO_REFLEX's start from circulation.inc's RFX_* values (each chain uniform)."""
    v = [q[f"rfx_{k}"] for k in "y fes2 fes5 fev de dr dv dts dtv".split()]
    return np.concatenate([[v[0]], np.full(8, v[1]), np.full(8, v[2]), np.full(8, v[3]), v[4:]])


def hm3_pulse(wset: Callable[[float], float], t0: float = 0.0) -> Callable[[float], float]:
    """HM3_PULSE's programme: -2000 rpm for 0.15 s, +2000 for 0.2 s, every 2 s."""

    def w(t: float) -> float:
        ws = wset(t)
        if ws < 4000 or t < t0:
            return ws
        ph = (t - t0) % 2.0
        return ws - 2000 if ph < 0.15 else ws + 2000 if ph < 0.35 else ws

    return w


def pulse_corners(t_end: float, t0: float = 0.0) -> tuple[float, ...]:
    k = np.arange(0, int(t_end / 2.0) + 1) * 2.0 + t0
    return tuple(float(x) for x in np.concatenate([k, k + 0.15, k + 0.35]) if x < t_end)


def _reflex_x0(sc: Scenario) -> np.ndarray:
    """The reflex's 30 start states: the netlist's RFX_*, else at rest for P_RFX."""
    if sc.reflex_x0 is not None:
        return sc.reflex_x0
    return reflex_ref.reflex_steady_state(sc.reflex, sc.p_rfx)


def _effective(sc: Scenario, x: np.ndarray) -> tuple[Params, np.ndarray, dict]:
    """The circulation's parameters and pressures with the reflex's effectors applied."""
    p, xb = sc.p, x[:13].copy()
    if sc.reflex is None:
        return p, xb, {}
    r = x[13 + (sc.head is not None) :]
    out = {k: float(v) for k, v in ursino_ref.outputs(sc.reflex, *r[25:30]).items()}
    k = sc.k_rfx * sc.k_rs
    p = replace(p, r_sp=k * out["rsp"], r_ep=k * out["rep"])
    xb[7] -= (out["vusv"] - sc.p.vu_sv) / sc.p.c_sv
    xb[8] -= (out["vuev"] - sc.p.vu_ev) / sc.p.c_ev
    return p, xb, out


def rhs(t: float, x: np.ndarray, sc: Scenario) -> np.ndarray:
    p, xb, _ = _effective(sc, x)
    _, _, _, _, p_sa, q_sa, p_per, p_sv, p_ev, p_pa, q_pa, p_pp, p_pv = xb
    f = flows(p, t, xb)
    q_p = x[13] if sc.head is not None else 0.0
    bleed = sc.bleed(t) if sc.bleed is not None else 0.0
    d = [
        f["q_mv"] - f["q_av"] - q_p,
        f["q_tv"] - f["q_pv"],
        f["q_pvn"] - f["q_mv"],
        f["q_sv"] + f["q_ev"] - f["q_tv"],
        (f["q_av"] + q_p - q_sa - bleed) / p.c_sa,
        (p_sa - p_per - p.r_sa * q_sa) / p.l_sa,
        (q_sa - f["q_sp"] - f["q_ep"]) / (p.c_sp + p.c_ep),
        (f["q_sp"] - f["q_sv"]) / p.c_sv,
        (f["q_ep"] - f["q_ev"]) / p.c_ev,
        (f["q_pv"] - q_pa) / p.c_pa,
        (p_pa - p_pp - p.r_pa * q_pa) / p.l_pa,
        (q_pa - f["q_pp"]) / p.c_pp,
        (f["q_pp"] - f["q_pvn"]) / p.c_pv,
    ]
    if sc.head is not None:
        p_lv, w = f["lv"], sc.speed(t)
        rk = pump_ref.suction_r(p_lv - p.pth)
        head = sc.head(q_p, w)
        d.append((p_lv - p_sa + head - (pump_ref.R_CANNULA + rk) * q_p) / pump_ref.L_CANNULA)
    if sc.reflex is not None:
        d.extend(reflex_ref.reflex_rhs(sc.reflex, p_sa, x[13 + (sc.head is not None) :]))
    return np.asarray(d)


def _simulate_paced(sc: Scenario, t_end: float, dt_out: float, rtol: float) -> Result:
    """The reflex pacing the heart: reflex_ref's loop, from the netlist's start (a vein's
    PSV0 is its pressure at the basal unstressed volume: the actual one is lower by
    (Vu(0) - VU)/C)."""
    if sc.head is not None:
        raise NotImplementedError("the reproduction has no pump with the paced reflex")
    rx = _reflex_x0(sc)
    out = ursino_ref.outputs(sc.reflex, *rx[25:30])
    x = np.array(sc.x0, dtype=float)
    x[7] -= (out["vusv"] - sc.p.vu_sv) / sc.p.c_sv
    x[8] -= (out["vuev"] - sc.p.vu_ev) / sc.p.c_ev
    rp = reflex_ref.Params(
        plant=sc.p,
        reflex=sc.reflex,
        k_r=sc.k_rfx * sc.k_rs,
        bleed=sc.bleed,
        corners=tuple(sorted(sc.corners)),
    )
    return reflex_ref.simulate(rp, t_end, np.concatenate([x, rx, [sc.phi0]]), dt_out, rtol)


def simulate(sc: Scenario, t_end: float, dt_out: float = 1e-3, rtol: float = 1e-8) -> Result:
    """Integrate between corners (beat starts and the sources' corners)."""
    if sc.reflex is not None and sc.paced:
        return _simulate_paced(sc, t_end, dt_out, rtol)

    tc = 60.0 / sc.p.hr
    x = np.array(sc.x0, dtype=float)
    if sc.head is not None:
        x = np.append(x, sc.q0)
    if sc.reflex is not None:
        rx = _reflex_x0(sc)
        x = np.concatenate([x, rx])
    c = pieces.cuts(t_end, tc, sc.corners)
    spans = [(a, b, (sc,)) for a, b in zip(c[:-1], c[1:], strict=True)]
    t, X, _ = pieces.integrate(rhs, x, spans, dt_out, rtol, max_step=2e-3)
    sig: dict[str, list[float]] = {}
    for ti, xi in zip(t, X, strict=True):
        p, xb, eff = _effective(sc, xi)
        f = flows(p, ti, xb)
        row = {
            "V(lv)": f["lv"], "V(rv)": f["rv"], "V(la)": f["la"], "V(ra)": f["ra"],
            "V(vlv)": xb[0], "V(vrv)": xb[1], "V(vla)": xb[2], "V(vra)": xb[3],
            "V(vspt)": f["spt"], "V(sa)": xb[4], "V(per)": xb[6], "V(sv)": xb[7],
            "V(ev)": xb[8], "V(pa)": xb[9], "V(pp)": xb[11], "V(pv)": xb[12],
            "I(v_mi)": f["q_mv"], "I(v_ao)": f["q_av"], "I(v_tr)": f["q_tv"],
            "I(v_pu)": f["q_pv"],
        }  # fmt: skip
        if sc.head is not None:
            row["I(v_qp)"] = xi[13]
            row["V(w)"] = sc.speed(ti)
        for k in ("rsp", "rep", "vusv", "vuev"):
            if k in eff:
                row[f"V({k})"] = eff[k]
        for k, v in row.items():
            sig.setdefault(k, []).append(float(v))
    res = Result(time=t, signals={k: np.array(v) for k, v in sig.items()}, title="scenario_ref")
    res.meta["state"] = X
    return res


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
PUMP_ROLES = {**ROLES, "pump_flow": "I(v_qp)"}
